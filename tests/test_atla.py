"""Reading Zhang et al.'s ATLA PPO checkpoints safely: synthetic look-alikes, exploits, real files."""

from __future__ import annotations

import builtins
import os
import pickle
import subprocess
import sys
import types
import zipfile
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
import torch

from ssmdp.atla import (
    ForeignObject,
    load_atla_attack,
    load_atla_victim,
    safe_pickle,
    safe_torch_load,
)
from ssmdp.attacks import OptimalAttack
from ssmdp.victim import CheckpointError, Victim

# Stand-ins for their code base: pickled under a module name that no longer exists at load time.
FAKE_MODULE = "atla_fake_policy_gradients"

RELEASE = Path(__file__).resolve().parents[2] / "shared" / "atla_release" / "PPO"
needs_release = pytest.mark.skipif(not RELEASE.is_dir(), reason=f"ATLA release not found at {RELEASE}")


class RunningStat:
    def __init__(self, n: int, mean: np.ndarray, s: np.ndarray):
        self._n, self._M, self._S = n, mean, s


class Identity:
    pass


class ZFilter:
    def __init__(self, rs: RunningStat):
        self.center, self.scale, self.clip = True, True, 10.0
        self.rs, self.prev_filter, self.read_only = rs, Identity(), False


class Env:
    def __init__(self, state_filter: ZFilter, extra: object = None):
        self.state_filter = state_filter
        self.num_features = int(state_filter.rs._M.shape[0])
        self.extra = extra


def _touch_when_called(path: str) -> None:
    Path(path).touch()


class CallsForeignFunction:
    """Pickles as a call to a function of the fake module: loading must record it, not call it."""

    def __init__(self, path: Path):
        self.path = str(path)

    def __reduce__(self):
        return (_touch_when_called, (self.path,))


class Exploit:
    """A payload whose unpickling runs ``func(*args)`` under a normal unpickler."""

    def __init__(self, func, args):
        self.func, self.args = func, args

    def __reduce__(self):
        return (self.func, self.args)


FAKE_CLASSES = (RunningStat, Identity, ZFilter, Env, _touch_when_called)


@pytest.fixture
def fake_module():
    """Register the stand-ins under FAKE_MODULE while saving; gone again before anything loads."""
    module = types.ModuleType(FAKE_MODULE)
    saved = {}
    for obj in FAKE_CLASSES:
        saved[obj] = obj.__module__
        obj.__module__ = FAKE_MODULE
        setattr(module, obj.__name__, obj)
    sys.modules[FAKE_MODULE] = module
    yield
    sys.modules.pop(FAKE_MODULE, None)
    for obj, name in saved.items():
        obj.__module__ = name


def _policy(rng: np.random.Generator, in_dim: int, out_dim: int, scale: float = 1.0) -> OrderedDict:
    def t(*shape: int) -> torch.Tensor:
        return torch.tensor(rng.normal(0, scale, shape), dtype=torch.float32)

    return OrderedDict(
        [
            ("log_stdev", torch.zeros(out_dim)),
            ("affine_layers.0.weight", t(64, in_dim)),
            ("affine_layers.0.bias", t(64)),
            ("affine_layers.1.weight", t(64, 64)),
            ("affine_layers.1.bias", t(64)),
            ("final_mean.weight", t(out_dim, 64)),
            ("final_mean.bias", t(out_dim)),
        ]
    )


def _checkpoint(
    obs_dim: int = 11, act_dim: int = 3, *, attack: bool = False, extra: object = None, seed: int = 0
) -> dict:
    rng = np.random.default_rng(seed)
    n = 1000
    rs = RunningStat(n, rng.normal(0, 1, obs_dim), rng.uniform(0.5, 2.0, obs_dim) * (n - 1))
    ckpt = {
        "policy_model": _policy(rng, obs_dim, act_dim),
        "val_model": OrderedDict([("final.weight", torch.zeros(1, 64))]),
        "envs": [Env(ZFilter(rs), extra)],
    }
    if attack:
        ckpt["adversary_policy_model"] = _policy(rng, obs_dim, obs_dim)
        ckpt["adversary_val_model"] = OrderedDict([("final.weight", torch.zeros(1, 64))])
    return ckpt


def _save(obj: object, path: Path, legacy: bool = False) -> Path:
    torch.save(obj, path, _use_new_zipfile_serialization=not legacy)
    return path


def _mlp(state: OrderedDict, x: np.ndarray) -> np.ndarray:
    """Their network's mean, by hand."""
    p = {k: v.double().numpy() for k, v in state.items()}
    h = np.tanh(x @ p["affine_layers.0.weight"].T + p["affine_layers.0.bias"])
    h = np.tanh(h @ p["affine_layers.1.weight"].T + p["affine_layers.1.bias"])
    return h @ p["final_mean.weight"].T + p["final_mean.bias"]


# ---------------------------------------------------------------------------------------------
# Synthetic checkpoints with their structure
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("legacy", [False, True], ids=["zip", "legacy"])
def test_victim_normalizes_and_acts_like_their_code(tmp_path, fake_module, legacy):
    ckpt = _checkpoint()
    path = _save(ckpt, tmp_path / "model-ppo-hopper.model", legacy)
    del sys.modules[FAKE_MODULE]
    victim = load_atla_victim(path, "Hopper-v5")
    assert FAKE_MODULE not in sys.modules

    assert isinstance(victim, Victim) and (victim.obs_dim, victim.act_dim) == (11, 3)
    rs = ckpt["envs"][0].state_filter.rs
    obs = np.random.default_rng(1).normal(0, 3, (64, 11)).astype(np.float32)
    expected_x = np.clip((obs - rs._M) / (np.sqrt(rs._S / (rs._n - 1)) + 1e-8), -10, 10)
    x = victim.normalize(obs)
    np.testing.assert_allclose(x, expected_x, rtol=1e-5, atol=1e-5)
    assert victim.normalizer.clip == 10.0

    expected_a = np.clip(_mlp(ckpt["policy_model"], x.astype(np.float64)), -1, 1)  # Hopper's box is [−1, 1]³
    a = victim.act(x)
    assert a.shape == (64, 3) and a.dtype == np.float32
    # A float32 network against a float64 reference whose pre-clip outputs reach ~24: rounding
    # alone is a few 1e-6, and once in a full-suite run exceeded 1e-5.
    np.testing.assert_allclose(a, expected_a, atol=1e-4)
    assert (np.abs(expected_a) == 1).any() and (np.abs(expected_a) < 1).any()  # both branches exercised


def test_attack_embeds_its_victim_and_perturbs_within_epsilon(tmp_path, fake_module):
    ckpt = _checkpoint(attack=True)
    path = _save(ckpt, tmp_path / "attack-ppo-hopper.model")
    victim, adversary = load_atla_attack(path, "Hopper-v5", epsilon=0.075)

    assert isinstance(adversary, OptimalAttack) and adversary.epsilon == 0.075
    x = np.random.default_rng(2).normal(0, 2, (128, 11)).astype(np.float32)
    np.testing.assert_allclose(victim.act(x), np.clip(_mlp(ckpt["policy_model"], x), -1, 1), atol=1e-5)

    delta = adversary.perturb(x)
    assert delta.shape == x.shape and delta.dtype == np.float32
    # Compared in float64: float32(0.075) is above 0.075, and the bound must hold against ε itself.
    assert np.abs(delta.astype(np.float64)).max() <= 0.075
    mean = _mlp(ckpt["adversary_policy_model"], x)
    np.testing.assert_allclose(delta, 0.075 * np.clip(mean, -1, 1), atol=1e-6)
    assert (np.abs(mean) > 1).any(), "the test should exercise the clip"


def test_unknown_globals_are_recorded_never_called(tmp_path, fake_module):
    marker = tmp_path / "called"
    path = _save(_checkpoint(extra=CallsForeignFunction(marker)), tmp_path / "m.model")
    del sys.modules[FAKE_MODULE]
    sys.modules[FAKE_MODULE] = types.ModuleType(FAKE_MODULE)  # present, but empty: nothing to import
    victim = load_atla_victim(path, "Hopper-v5")
    assert victim.obs_dim == 11
    assert not marker.exists()
    record = safe_torch_load(path)["envs"][0].extra
    assert isinstance(record, ForeignObject)
    assert (record.foreign_module, record.foreign_name) == (FAKE_MODULE, "_touch_when_called")
    assert record.foreign_args == (str(marker),)
    assert not marker.exists()


# ---------------------------------------------------------------------------------------------
# Exploits
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("legacy", [False, True], ids=["zip", "legacy"])
@pytest.mark.parametrize("how", ["os.system", "builtins.exec", "subprocess.call"])
def test_malicious_checkpoint_is_refused_and_does_not_run(tmp_path, fake_module, how, legacy):
    pwned = tmp_path / "pwned"
    payload = {
        "os.system": Exploit(os.system, (f"touch {pwned}",)),
        "builtins.exec": Exploit(builtins.exec, (f"open({str(pwned)!r}, 'w').close()",)),
        "subprocess.call": Exploit(subprocess.call, (["touch", str(pwned)],)),
    }[how]
    ckpt = _checkpoint()
    ckpt["policy_model"] = payload
    path = _save(ckpt, tmp_path / "evil.model", legacy)
    with pytest.raises(CheckpointError, match="refusing") as err:
        load_atla_victim(path, "Hopper-v5")
    assert str(path) in str(err.value)
    assert not pwned.exists()


def test_state_cannot_be_set_on_whitelisted_callables():
    # GLOBAL collections.OrderedDict, then BUILD {'__init__': 1} on the class itself.
    payload = b"\x80\x02ccollections\nOrderedDict\n}X\x08\x00\x00\x00__init__K\x01sb."
    with pytest.raises(CheckpointError, match="refusing to set state"):
        safe_pickle.loads(payload)
    # OrderedDict(), then BUILD (None, {'__class__': 1}) on that instance.
    payload = b"\x80\x02ccollections\nOrderedDict\n)RN}X\t\x00\x00\x00__class__K\x01s\x86b."
    with pytest.raises(CheckpointError, match="dunder"):
        safe_pickle.loads(payload)


def test_getattr_gadget_is_refused():
    payload = pickle.dumps(Exploit(getattr, ("text", "upper")), protocol=2)
    with pytest.raises(CheckpointError, match=r"builtins\.getattr"):
        safe_pickle.loads(payload)


# ---------------------------------------------------------------------------------------------
# Clear errors
# ---------------------------------------------------------------------------------------------


def test_missing_path(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_atla_victim(tmp_path / "nope.model", "Hopper-v5")


@pytest.mark.parametrize("legacy", [False, True], ids=["zip", "legacy"])
def test_truncated_file(tmp_path, fake_module, legacy):
    path = _save(_checkpoint(), tmp_path / "m.model", legacy)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match=r"m\.model"):
        load_atla_victim(path, "Hopper-v5")


def test_not_an_atla_checkpoint(tmp_path):
    weights = _save({"weights": torch.zeros(3)}, tmp_path / "weights.pt")
    with pytest.raises(CheckpointError, match="not an ATLA PPO checkpoint"):
        load_atla_victim(weights, "Hopper-v5")

    text = tmp_path / "notes.txt"
    text.write_text("hello\n")
    with pytest.raises(CheckpointError, match=r"notes\.txt"):
        load_atla_victim(text, "Hopper-v5")

    archive = tmp_path / "other.zip"
    with zipfile.ZipFile(archive, "w") as z:
        z.writestr("readme.txt", "not a checkpoint")
    with pytest.raises(CheckpointError, match=r"no data\.pkl"):
        load_atla_victim(archive, "Hopper-v5")


def test_attack_needs_an_adversary(tmp_path, fake_module):
    path = _save(_checkpoint(), tmp_path / "model-ppo-hopper.model")
    with pytest.raises(CheckpointError, match="adversary_policy_model"):
        load_atla_attack(path, "Hopper-v5", epsilon=0.075)


@pytest.mark.parametrize("epsilon", [0.0, -0.1, float("nan")])
def test_attack_needs_a_positive_epsilon(tmp_path, fake_module, epsilon):
    path = _save(_checkpoint(attack=True), tmp_path / "attack.model")
    with pytest.raises(CheckpointError, match="epsilon"):
        load_atla_attack(path, "Hopper-v5", epsilon=epsilon)


def test_wrong_task_names_the_sizes(tmp_path, fake_module):
    path = _save(_checkpoint(), tmp_path / "model-ppo-hopper.model")
    with pytest.raises(CheckpointError, match=r"size 11, HalfCheetah-v5 gives 17"):
        load_atla_victim(path, "HalfCheetah-v5")


def test_ant_explains_the_111_dims(tmp_path, fake_module):
    path = _save(_checkpoint(111, 8), tmp_path / "model-ppo-ant.model")
    with pytest.raises(CheckpointError, match=r"111-dim.*MuJoCo 1\.5.*105"):
        load_atla_victim(path, "Ant-v5")


# ---------------------------------------------------------------------------------------------
# The released files
# ---------------------------------------------------------------------------------------------

RELEASED = [
    ("hopper", "Hopper-v5", 11, 3),
    ("halfcheetah", "HalfCheetah-v5", 17, 6),
    ("walker", "Walker2d-v5", 17, 6),
]


@needs_release
@pytest.mark.parametrize(("name", "task", "obs_dim", "act_dim"), RELEASED)
def test_released_victims_and_attacks_load(name, task, obs_dim, act_dim):
    victim = load_atla_victim(RELEASE / f"model-ppo-{name}.model", task)
    assert (victim.obs_dim, victim.act_dim) == (obs_dim, act_dim)
    assert victim.normalizer.clip == 10.0 and (victim.normalizer.scale > 0).all()

    attacked, adversary = load_atla_attack(RELEASE / f"attack-ppo-{name}.model", task, epsilon=0.1)
    assert (attacked.obs_dim, attacked.act_dim) == (obs_dim, act_dim)
    x = attacked.normalize(np.zeros((4, obs_dim), dtype=np.float32))
    assert attacked.act(x).shape == (4, act_dim)
    delta = adversary.perturb(x)
    assert delta.shape == (4, obs_dim) and np.abs(delta.astype(np.float64)).max() <= 0.1


@needs_release
@pytest.mark.parametrize("file", ["model-ppo-ant.model", "attack-ppo-ant.model"])
def test_released_ant_does_not_fit_ant_v5(file):
    with pytest.raises(CheckpointError, match=r"111-dim.*MuJoCo 1\.5.*105"):
        if file.startswith("attack"):
            load_atla_attack(RELEASE / file, "Ant-v5", epsilon=0.15)
        else:
            load_atla_victim(RELEASE / file, "Ant-v5")


@needs_release
def test_released_hopper_walks_and_its_adversary_hurts():
    from ssmdp.rollout import rollout

    clean = rollout(
        load_atla_victim(RELEASE / "model-ppo-hopper.model", "Hopper-v5"), "Hopper-v5", [0], n_envs=1
    )
    assert clean.returns[0] > 1000

    # The attack file's own victim (not the same network as model-ppo-hopper), under its adversary.
    victim, adversary = load_atla_attack(RELEASE / "attack-ppo-hopper.model", "Hopper-v5", epsilon=0.075)
    own_clean = rollout(victim, "Hopper-v5", [0], n_envs=1)
    attacked = rollout(victim, "Hopper-v5", [0], adversary=adversary, n_envs=1)
    assert own_clean.returns[0] > 1000
    assert attacked.returns[0] < own_clean.returns[0]
    assert attacked.summary()["attack_rate"] == 1.0
