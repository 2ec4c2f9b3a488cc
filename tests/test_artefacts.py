"""Artefacts load without executing anything from them, and only for what they were made for.

Every directory is a copy of a tiny untrained artefact; each test breaks one thing and checks the
loader refuses it with a :class:`CheckpointError` naming the file (and both values, for a mismatch)
— or, for a file crafted to run code when unpickled, that nothing ran.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import os
import pickle
import shutil
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from stable_baselines3.common.env_util import make_vec_env

from ssmdp import artefacts
from ssmdp.artefacts import (
    CheckpointError,
    save_normalizer,
    victim_fingerprint,
    write_manifest,
)
from ssmdp.attacks import OptimalAttack, write_adversary_manifest
from ssmdp.config import PPOSettings
from ssmdp.gate_training import save_gate
from ssmdp.gates import LearnedGate
from ssmdp.io import atomic_save, read_json
from ssmdp.layout import MANIFEST_FILE, MODEL_FILE, NORMALIZER_FILE, Q_FILE
from ssmdp.mdp import SAMDP
from ssmdp.ppo import build_ppo
from ssmdp.sarsa import QNetwork, load_q, save_q
from ssmdp.ss_mdp import SSMDP
from ssmdp.victim import Victim, save_victim

from helpers import TASK, tiny_params

EPS = 0.075


def _ppo(stage: str) -> PPOSettings:
    return PPOSettings.model_validate(tiny_params()[stage]["ppo"])


@pytest.fixture(scope="module")
def made(tmp_path_factory, victim_dir, victim) -> SimpleNamespace:
    """A victim's adversary, gate (shown δ) and Q′, each written as its stage writes it."""
    root = tmp_path_factory.mktemp("artefacts")
    adv = build_ppo(_ppo("adversary"), SAMDP(make_vec_env(TASK, n_envs=1, seed=0), victim, EPS), seed=0)
    atomic_save(root / "adversary" / MODEL_FILE, adv.save)
    write_adversary_manifest(root / "adversary", TASK, victim, EPS, adv.policy)
    adversary = OptimalAttack.load(root / "adversary", EPS, victim)
    gate_env = SSMDP(make_vec_env(TASK, n_envs=1, seed=0), victim, adversary, show_delta=True)
    save_gate(build_ppo(_ppo("gate"), gate_env, seed=0), root / "gate", victim, adversary, True)
    save_q(QNetwork(victim.obs_dim, victim.act_dim, [16]), root / "sarsa" / Q_FILE)
    write_manifest(
        root / "sarsa", "sarsa", TASK, 11, 3, [Q_FILE], victim_sha256=victim_fingerprint(victim_dir)
    )
    return SimpleNamespace(root=root, adversary=adversary)


def _copy(src: Path, dest: Path) -> Path:
    shutil.copytree(src, dest)
    return dest


def _rehash(directory: Path) -> None:
    """Rewrite the manifest's hashes to the files as they are now (what a forger would do)."""
    manifest = read_json(directory / MANIFEST_FILE)
    manifest["files"] = {name: artefacts.sha256_file(directory / name) for name in manifest["files"]}
    (directory / MANIFEST_FILE).write_text(json.dumps(manifest))


def _edit_manifest(directory: Path, **changes) -> None:
    manifest = read_json(directory / MANIFEST_FILE)
    manifest.update(changes)
    (directory / MANIFEST_FILE).write_text(json.dumps(manifest))


class _RunsCode:
    """Unpickling this runs a shell command that creates ``marker``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch '{self.marker}'",))


def _other_victim(victim_dir: Path, dest: Path) -> Victim:
    """The same policy with other normalizer statistics: another victim of the same task."""
    d = _copy(victim_dir, dest)
    with np.load(d / NORMALIZER_FILE) as npz:
        stats = {k: npz[k] for k in npz.files}
    save_normalizer(
        d / NORMALIZER_FILE, stats["mean"] + 1.0, stats["var"], stats["clip_obs"], stats["epsilon"]
    )
    _rehash(d)
    return Victim.load(d, TASK)


# --- nothing is executed --------------------------------------------------------------------------


def test_a_pickled_normalizer_is_refused_without_running_it(tmp_path, victim_dir):
    marker = tmp_path / "ran"
    d = _copy(victim_dir, tmp_path / "victim")
    # an .npz whose array is a pickled object, and a bare pickle under the normalizer's name
    evil = np.empty(1, dtype=object)
    evil[0] = _RunsCode(marker)
    for write in (
        lambda f: np.savez(f, mean=evil, var=evil, clip_obs=evil, epsilon=evil),
        lambda f: f.write(pickle.dumps(_RunsCode(marker))),
    ):
        with (d / NORMALIZER_FILE).open("wb") as f:
            write(f)
        _rehash(d)
        with pytest.raises(CheckpointError, match=r"normalizer\.npz is not a readable normalizer"):
            Victim.load(d, TASK)
        assert not marker.exists()
    # The old vecnormalize.pkl beside it is never opened.
    _copy(victim_dir, tmp_path / "v2")
    (tmp_path / "v2" / "vecnormalize.pkl").write_bytes(pickle.dumps(_RunsCode(marker)))
    Victim.load(tmp_path / "v2", TASK)
    assert not marker.exists()


def _with_cloudpickle_payload(model_zip: Path, marker: Path) -> None:
    """Add to SB3's ``data`` JSON a cloudpickled field, as SB3 writes them, that runs code."""
    with zipfile.ZipFile(model_zip) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    data = json.loads(entries["data"])
    payload = base64.b64encode(pickle.dumps(_RunsCode(marker))).decode()
    data["observation_space"] = {":type:": "<class 'gymnasium.spaces.box.Box'>", ":serialized:": payload}
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(model_zip, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)


def test_a_cloudpickle_payload_in_model_zip_never_runs(tmp_path, victim_dir, victim):
    marker = tmp_path / "ran"
    d = _copy(victim_dir, tmp_path / "victim")
    _with_cloudpickle_payload(d / MODEL_FILE, marker)
    _rehash(d)
    loaded = Victim.load(d, TASK)  # only policy.pth is read: the payload is never touched
    assert not marker.exists()
    x = victim.normalize(np.random.default_rng(0).normal(size=(8, 11)))
    np.testing.assert_array_equal(loaded.act(x), victim.act(x))
    # The payload is live: SB3's own loader runs it. (This is what the loaders above avoid.)
    from stable_baselines3 import PPO

    with contextlib.suppress(Exception):  # whatever SB3 makes of the field afterwards
        PPO.load(d / MODEL_FILE, device="cpu")
    assert marker.exists()


def test_pickled_code_in_policy_weights_is_refused(tmp_path, victim_dir):
    marker = tmp_path / "ran"
    d = _copy(victim_dir, tmp_path / "victim")
    with zipfile.ZipFile(d / MODEL_FILE) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    buffer = io.BytesIO()
    torch.save({"mlp_extractor.policy_net.0.weight": _RunsCode(marker)}, buffer)
    entries["policy.pth"] = buffer.getvalue()
    with zipfile.ZipFile(d / MODEL_FILE, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    _rehash(d)
    with pytest.raises(CheckpointError, match=r"model\.zip is not a readable SB3 PPO checkpoint"):
        Victim.load(d, TASK)
    assert not marker.exists()


def test_pickled_code_in_q_is_refused(tmp_path, victim, made):
    marker = tmp_path / "ran"
    d = _copy(made.root / "sarsa", tmp_path / "sarsa")
    torch.save({"state_dict": _RunsCode(marker), "obs_dim": 11, "act_dim": 3, "hidden": [16]}, d / Q_FILE)
    _rehash(d)
    with pytest.raises(CheckpointError, match=r"q\.pt is not a readable Q-function checkpoint"):
        load_q(d / Q_FILE, victim=victim)
    assert not marker.exists()


# --- what an artefact was made for ----------------------------------------------------------------


def test_round_trip(victim_dir, victim, made):
    """What the stages write loads, and the loaded policies are exactly SB3's."""
    from stable_baselines3 import PPO

    x = victim.normalize(np.random.default_rng(1).normal(0, 3, (32, 11)))
    expected, _ = PPO.load(victim_dir / MODEL_FILE, device="cpu").predict(x, deterministic=True)
    np.testing.assert_array_equal(victim.act(x), np.clip(expected, -1, 1))
    assert victim.task == TASK and victim.fingerprint == victim_fingerprint(victim_dir)
    attack = OptimalAttack.load(made.root / "adversary", EPS, victim)
    assert attack.sha256 == artefacts.sha256_file(made.root / "adversary" / MODEL_FILE)
    gate = LearnedGate.load(made.root / "gate" / MODEL_FILE, victim, True, attack)
    assert set(np.unique(gate.decide(x, attack.perturb(x)))) <= {0, 1}
    assert load_q(made.root / "sarsa" / Q_FILE, victim=victim).obs_dim == 11
    manifest = read_json(made.root / "gate" / MANIFEST_FILE)
    assert manifest["policy"]["observation_shape"] == [22] and manifest["policy"]["action"] == "discrete2"
    assert manifest["show_delta"] is True and manifest["epsilon"] == EPS


def test_loading_leaves_the_global_rng_alone(victim_dir):
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    Victim.load(victim_dir, TASK)
    assert torch.equal(torch.rand(3), expected)


def test_a_victim_of_another_task_with_the_same_sizes_is_refused(tmp_path):
    """HalfCheetah and Walker2d both have 17 observations and 6 actions."""
    model = build_ppo(_ppo("victim"), make_vec_env("HalfCheetah-v5", n_envs=1, seed=0), seed=0)
    d = tmp_path / "victim"
    save_victim(d, "HalfCheetah-v5", model, np.zeros(17), np.ones(17), 10.0, 1e-8)
    Victim.load(d, "HalfCheetah-v5")
    with pytest.raises(
        CheckpointError, match=r"manifest\.json: task is 'HalfCheetah-v5', expected 'Walker2d-v5'"
    ):
        Victim.load(d, "Walker2d-v5")


def test_artefacts_of_another_victim_are_refused(tmp_path, victim_dir, victim, made):
    other = _other_victim(victim_dir, tmp_path / "other")
    assert other.fingerprint != victim.fingerprint
    both = rf"victim_sha256 is '{victim.fingerprint}', expected '{other.fingerprint}'"
    with pytest.raises(CheckpointError, match=rf"adversary/manifest\.json: {both}"):
        OptimalAttack.load(made.root / "adversary", EPS, other)
    with pytest.raises(CheckpointError, match=rf"gate/manifest\.json: {both}"):
        LearnedGate.load(made.root / "gate", other, True, made.adversary)
    with pytest.raises(CheckpointError, match=rf"sarsa/manifest\.json: {both}"):
        load_q(made.root / "sarsa" / Q_FILE, victim=other)


def test_a_gate_of_another_adversary_is_refused(tmp_path, victim, made):
    d = _copy(made.root / "adversary", tmp_path / "adversary")
    with zipfile.ZipFile(d / MODEL_FILE, "a") as archive:
        archive.writestr("note.txt", "another training run")
    _rehash(d)
    other = OptimalAttack.load(d, EPS, victim)
    with pytest.raises(CheckpointError, match=rf"adversary_sha256 is '{made.adversary.sha256}', expected"):
        LearnedGate.load(made.root / "gate", victim, True, other)


def test_epsilon_and_show_delta_mismatches_are_refused(victim, made):
    with pytest.raises(CheckpointError, match=r"adversary/manifest\.json: epsilon is 0\.075, expected 0\.05"):
        OptimalAttack.load(made.root / "adversary", 0.05, victim)
    with pytest.raises(CheckpointError, match=r"show_delta is True, expected False"):
        LearnedGate.load(made.root / "gate", victim, False, made.adversary)


def test_a_victim_not_loaded_from_an_artefact_is_refused(victim, made):
    snapshot = Victim(victim.normalizer, victim.actor, victim.action_low, victim.action_high)
    with pytest.raises(CheckpointError, match="loaded from its artefact"):
        OptimalAttack.load(made.root / "adversary", EPS, snapshot)
    with pytest.raises(TypeError, match="not its obs_dim"):
        OptimalAttack.load(made.root / "adversary", EPS, 11)


def test_the_wrong_kind_is_refused(victim_dir, victim, made):
    with pytest.raises(CheckpointError, match=r"kind is 'adversary', expected 'victim'"):
        Victim.load(made.root / "adversary", TASK)
    with pytest.raises(CheckpointError, match=r"kind is 'victim', expected 'adversary'"):
        OptimalAttack.load(victim_dir, EPS, victim)


# --- damaged, incomplete, tampered ----------------------------------------------------------------


@pytest.mark.parametrize("name", [MODEL_FILE, NORMALIZER_FILE])
def test_a_tampered_or_mismatched_victim_file_is_refused(tmp_path, victim_dir, name):
    d = _copy(victim_dir, tmp_path / "victim")
    data = bytearray((d / name).read_bytes())
    data[len(data) // 2] ^= 0x01
    (d / name).write_bytes(bytes(data))
    with pytest.raises(CheckpointError, match=rf"{name}: incomplete or mismatched artefact"):
        Victim.load(d, TASK)


def test_a_killed_save_leaves_a_pair_that_is_refused(tmp_path, victim_dir, monkeypatch):
    """A run killed after the new model.zip is in place but before the manifest: no mixed pair."""
    from stable_baselines3 import PPO

    import ssmdp.victim

    d = _copy(victim_dir, tmp_path / "victim")
    model = PPO.load(victim_dir / MODEL_FILE, device="cpu")  # our own fixture: trusted
    with torch.no_grad():
        model.policy.action_net.bias.add_(0.5)

    def killed(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(ssmdp.victim, "save_normalizer", killed)
    with pytest.raises(KeyboardInterrupt):
        save_victim(d, TASK, model, np.zeros(11), np.ones(11), 10.0, 1e-8)
    with pytest.raises(CheckpointError, match=r"model\.zip: incomplete or mismatched artefact"):
        Victim.load(d, TASK)
    assert not list(d.glob(".*")), "a temporary file was left behind"


@pytest.mark.parametrize("name", [MODEL_FILE, NORMALIZER_FILE])
@pytest.mark.parametrize("keep", [0.5, 0.9, 0.0])
def test_a_truncated_victim_file_is_a_checkpoint_error_naming_it(tmp_path, victim_dir, name, keep):
    d = _copy(victim_dir, tmp_path / "victim")
    data = (d / name).read_bytes()
    (d / name).write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(CheckpointError, match=rf"{name}: incomplete or mismatched"):
        Victim.load(d, TASK)
    _rehash(d)  # even a manifest that vouches for the cut file does not make it readable
    with pytest.raises(CheckpointError, match=rf"victim/{name} is not a readable"):
        Victim.load(d, TASK)


@pytest.mark.parametrize("keep", [0.5, 0.9, 0.0])
def test_a_truncated_adversary_gate_or_q_is_a_checkpoint_error_naming_it(tmp_path, victim, made, keep):
    for kind, name in (("adversary", MODEL_FILE), ("gate", MODEL_FILE), ("sarsa", Q_FILE)):
        d = _copy(made.root / kind, tmp_path / kind)
        data = (d / name).read_bytes()
        (d / name).write_bytes(data[: int(len(data) * keep)])
        _rehash(d)
        with pytest.raises(CheckpointError, match=rf"{kind}/{name} is not a readable"):
            if kind == "adversary":
                OptimalAttack.load(d, EPS, victim)
            elif kind == "gate":
                LearnedGate.load(d, victim, True, made.adversary)
            else:
                load_q(d / name, victim=victim)


def test_a_missing_or_damaged_manifest_is_refused(tmp_path, victim_dir, victim, made):
    d = _copy(victim_dir, tmp_path / "victim")
    (d / MANIFEST_FILE).unlink()
    with pytest.raises(CheckpointError, match=r"victim checkpoint missing: .*manifest\.json"):
        Victim.load(d, TASK)
    (d / "vecnormalize.pkl").write_bytes(b"an old-format directory")
    with pytest.raises(CheckpointError, match="predates manifests"):
        Victim.load(d, TASK)
    (d / MANIFEST_FILE).write_text('{"kind": "victim", "form')
    with pytest.raises(CheckpointError, match=r"manifest\.json is not a readable manifest"):
        Victim.load(d, TASK)
    d = _copy(victim_dir, tmp_path / "victim2")
    _edit_manifest(d, format=2)
    with pytest.raises(CheckpointError, match="format is 2, expected 1"):
        Victim.load(d, TASK)
    d = _copy(victim_dir, tmp_path / "victim3")
    _edit_manifest(d, policy={"net_arch": "big"})
    with pytest.raises(CheckpointError, match="policy section is malformed"):
        Victim.load(d, TASK)
    d = _copy(victim_dir, tmp_path / "victim4")
    manifest = read_json(d / MANIFEST_FILE)
    manifest["policy"]["net_arch"]["pi"] = [8]
    (d / MANIFEST_FILE).write_text(json.dumps(manifest))
    with pytest.raises(CheckpointError, match="weights do not fit the policy its manifest describes"):
        Victim.load(d, TASK)
    d = _copy(made.root / "sarsa", tmp_path / "sarsa")
    (d / MANIFEST_FILE).unlink()
    with pytest.raises(CheckpointError, match=r"sarsa checkpoint missing: .*manifest\.json"):
        load_q(d / Q_FILE, victim=victim)


def test_normalizer_is_byte_reproducible_and_the_fingerprint_is_its_content(tmp_path, victim_dir):
    with np.load(victim_dir / NORMALIZER_FILE, allow_pickle=False) as npz:
        stats = {k: npz[k] for k in npz.files}
    save_normalizer(tmp_path / "a.npz", stats["mean"], stats["var"], stats["clip_obs"], stats["epsilon"])
    assert (tmp_path / "a.npz").read_bytes() == (victim_dir / NORMALIZER_FILE).read_bytes()
    d = _copy(victim_dir, tmp_path / "victim")
    _edit_manifest(d, note="the manifest is not part of the fingerprint")
    assert victim_fingerprint(d) == victim_fingerprint(victim_dir)
