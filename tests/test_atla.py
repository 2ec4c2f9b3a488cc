"""Reading Zhang et al.'s ATLA PPO checkpoints safely: synthetic look-alikes, exploits, real files."""

from __future__ import annotations

import builtins
import hashlib
import io
import json
import os
import pickle
import shutil
import struct
import subprocess
import sys
import time
import types
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest
import torch

from ssmdp import atla, untrusted_pickle
from ssmdp.atla import load_atla_attack, load_atla_victim
from ssmdp.attacks import OptimalAttack
from ssmdp.untrusted_pickle import ForeignObject, safe_pickle, safe_torch_load
from ssmdp.victim import CheckpointError, Victim

from helpers import (
    FAKE_MODULE,
    RELEASE,
    CallsForeignFunction,
    Exploit,
    _checkpoint,
    _mlp,
    _save,
    needs_release,
)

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
    # OrderedDict(), then BUILD {'items': 1}: an attribute that shadows the method our code calls.
    payload = b"\x80\x02ccollections\nOrderedDict\n)R}X\x05\x00\x00\x00itemsK\x01sb."
    with pytest.raises(CheckpointError, match="'items' on OrderedDict"):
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
# Hostile input: refused within bounded time, memory and stack
# ---------------------------------------------------------------------------------------------


def _torch_zip(data_pkl: bytes, path: Path) -> Path:
    """A torch.save zip archive whose data.pkl is ``data_pkl``."""
    saved = io.BytesIO()
    torch.save({}, saved)
    with zipfile.ZipFile(saved) as src, zipfile.ZipFile(path, "w") as dst:
        for info in src.infolist():
            dst.writestr(info.filename, data_pkl if info.filename.endswith("data.pkl") else src.read(info))
    return path


def _hand_made_zip(path: Path, members: list[tuple[str, bytes, int, int]]) -> Path:
    """A zip archive of deflated ``(name, deflate stream, crc, declared size)`` members, whatever
    they really decompress to."""
    body, directory = bytearray(), bytearray()
    for name, stream, crc, size in members:
        offset, encoded = len(body), name.encode()
        body += struct.pack(
            "<IHHHHHIIIHH", 0x04034B50, 20, 0, 8, 0, 0, crc, len(stream), size, len(encoded), 0
        )
        body += encoded + stream
        directory += struct.pack(
            "<IHHHHHHIIIHHHHHII", 0x02014B50, 20, 20, 0, 8, 0, 0, crc, len(stream), size, len(encoded),
            0, 0, 0, 0, 0, offset,
        )  # fmt: skip
        directory += encoded
    end = struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, len(members), len(members), len(directory), len(body), 0)
    path.write_bytes(bytes(body + directory + end))
    return path


def _deflated_zeros(mib: int) -> tuple[bytes, int]:
    """A deflate stream of ``mib`` MiB of zeros (~1 kB each: one fully flushed compressed MiB,
    repeated) and their CRC-32."""
    zeros = bytes(1 << 20)
    compressor = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = compressor.compress(zeros) + compressor.flush(zlib.Z_FULL_FLUSH)
    stream = block * mib + compressor.flush(zlib.Z_FINISH)
    crc = 0
    for _ in range(mib):
        crc = zlib.crc32(zeros, crc)
    return stream, crc


BOMB_MIB = 512


def _deflated(content: bytes) -> tuple[bytes, int, int]:
    compressor = zlib.compressobj(9, zlib.DEFLATED, -15)
    return compressor.compress(content) + compressor.flush(), zlib.crc32(content), len(content)


def _zip_bomb(path: Path, kind: str) -> Path:
    # The records torch checks before it reads data.pkl, so that the bomb goes off in its reader.
    records = [("archive/version", *_deflated(b"3\n")), ("archive/byteorder", *_deflated(b"little"))]
    if kind == "one member":  # data.pkl decompresses to 512 MiB, and says so
        stream, crc = _deflated_zeros(BOMB_MIB)
        return _hand_made_zip(path, [*records, ("archive/data.pkl", stream, crc, BOMB_MIB << 20)])
    if kind == "many members":  # each within the per-member cap, 128 MiB in all
        member_bytes = untrusted_pickle.MAX_ZIP_MEMBER_BYTES
        stream, crc = _deflated_zeros(member_bytes >> 20)
        members = [(f"archive/data/{i}", stream, crc, member_bytes) for i in range(8)]
        return _hand_made_zip(path, [*records, ("archive/data.pkl", stream, crc, 16 << 20), *members])
    # "lying header": declares 1 kB, with a CRC matching 1 kB of zeros, but holds 512 MiB of them
    stream, _ = _deflated_zeros(BOMB_MIB)
    return _hand_made_zip(path, [*records, ("archive/data.pkl", stream, zlib.crc32(bytes(1000)), 1000)])


def _shared_key_pickle(levels: int = 64) -> bytes:
    """{k: 1} with k = (x, x), x = (y, y), … 64 levels down: 333 bytes, through the memo, for a key
    whose str() has 2⁶⁴ parts."""
    key = b"X\x01\x00\x00\x00a" + b"q\x01h\x01\x86" * levels  # BINPUT 1, BINGET 1, TUPLE2
    return b"\x80\x02}q\x00" + key + b"K\x01s."


def _deep_pickle(where: str, depth: int = 100_000) -> bytes:
    if where == "key":  # {((…('a',),…),): 1}
        return b"\x80\x02}X\x01\x00\x00\x00a" + b"\x85" * depth + b"K\x01s."
    # {"policy_model": [[[…[]…]]], "envs": []}: MARK × depth, EMPTY_LIST, LIST × depth
    value = b"(" * depth + b"]" + b"l" * depth
    return b"\x80\x02}(X\x0c\x00\x00\x00policy_model" + value + b"X\x04\x00\x00\x00envs]u."


def _hostile_files(directory: Path) -> dict[str, Path]:
    directory.mkdir(exist_ok=True)
    files = {f"zip bomb, {k}": _zip_bomb(directory / f"bomb-{k.replace(' ', '-')}.model", k)
             for k in ("one member", "many members", "lying header")}  # fmt: skip
    files["shared key"] = _torch_zip(_shared_key_pickle(), directory / "shared-key.model")
    files["long key"] = _torch_zip(
        pickle.dumps({"k" * 10_000_000: 1}, protocol=2), directory / "long-key.model"
    )
    for where in ("key", "value"):
        files[f"deep {where}"] = _torch_zip(_deep_pickle(where), directory / f"deep-{where}.model")
    return files


@pytest.mark.parametrize("kind", ["one member", "many members"])
def test_zip_bomb_is_refused_by_its_declared_sizes(tmp_path, kind):
    path = _zip_bomb(tmp_path / "bomb.model", kind)
    assert path.stat().st_size < 1 << 20
    t0 = time.perf_counter()
    with pytest.raises(CheckpointError, match="uncompressed bytes") as err:
        load_atla_victim(path, "Hopper-v5")
    assert time.perf_counter() - t0 < 5
    assert str(path) in str(err.value)


def test_zip_member_lying_about_its_size_is_read_only_that_far(tmp_path):
    path = _zip_bomb(tmp_path / "bomb.model", "lying header")
    with pytest.raises(CheckpointError, match=r"bomb\.model"):
        load_atla_victim(path, "Hopper-v5")


def test_shared_key_is_refused_not_formatted(tmp_path):
    data = _shared_key_pickle()
    assert len(data) < 400
    path = _torch_zip(data, tmp_path / "key.model")
    with pytest.raises(CheckpointError, match="dict key") as err:
        load_atla_victim(path, "Hopper-v5")
    assert str(path) in str(err.value) and len(str(err.value)) < 1000
    with pytest.raises(CheckpointError, match="dict key"):
        safe_pickle.loads(data)


def test_long_key_is_truncated_in_the_message(tmp_path):
    path = _torch_zip(pickle.dumps({"k" * 10_000_000: 1}, protocol=2), tmp_path / "key.model")
    with pytest.raises(CheckpointError, match="not an ATLA PPO checkpoint") as err:
        load_atla_victim(path, "Hopper-v5")
    assert "kkk...kkk" in str(err.value) and len(str(err.value)) < 1000


@pytest.mark.parametrize("where", ["key", "value"])
def test_deep_nesting_is_a_checkpoint_error_not_a_recursion_error(tmp_path, where):
    path = _torch_zip(_deep_pickle(where), tmp_path / "deep.model")
    with pytest.raises(CheckpointError, match=r"dict key|nested more than") as err:
        load_atla_victim(path, "Hopper-v5")
    assert str(path) in str(err.value)


_MEASURE = """
import json, resource, sys
from ssmdp.atla import load_atla_victim
from ssmdp.victim import CheckpointError

def peak():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss << 10

# A safety net, should the reader regress: 2 GiB of address space beyond what is mapped now.
mapped = int(open("/proc/self/statm").read().split()[0]) * resource.getpagesize()
resource.setrlimit(resource.RLIMIT_AS, (mapped + (2 << 30), resource.RLIM_INFINITY))
load_atla_victim(sys.argv[1], "Hopper-v5")  # warm-up on a valid checkpoint
base, results = peak(), {}
for path in sys.argv[2:]:
    try:
        load_atla_victim(path, "Hopper-v5")
        results[path] = None
    except CheckpointError as err:
        results[path] = str(err)
print(json.dumps({"increase": peak() - base, "results": results}))
"""


def test_hostile_files_stay_within_bounded_memory(tmp_path, fake_module):
    """All of them in one fresh process: its peak RSS (a high-water mark) may rise by < 200 MB."""
    valid = _save(_checkpoint(), tmp_path / "valid.model")
    files = _hostile_files(tmp_path / "hostile")
    run = subprocess.run(
        [sys.executable, "-c", _MEASURE, str(valid), *map(str, files.values())],
        capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    report = json.loads(run.stdout.splitlines()[-1])
    for name, path in files.items():
        message = report["results"][str(path)]
        assert message is not None and str(path) in message, (name, message)
        assert len(message) < 1000, (name, message[:2000])
    assert report["increase"] < 200 << 20, report["increase"]


def test_a_strided_tensor_cannot_pose_as_a_huge_one(tmp_path):
    # One float64 viewed with stride 0 as 2 GiB: .float() or a copy would materialise it.
    path = _save(
        {"policy_model": {"w": torch.zeros(1, dtype=torch.float64).expand(1 << 28)}}, tmp_path / "m.pt"
    )
    with pytest.raises(CheckpointError, match="refusing a tensor of shape"):
        safe_torch_load(path)


@pytest.mark.parametrize("legacy", [False, True], ids=["zip", "legacy"])
def test_storages_are_capped(tmp_path, monkeypatch, legacy):
    path = _save({"w": torch.zeros(300)}, tmp_path / "m.pt", legacy)
    monkeypatch.setattr(untrusted_pickle, "MAX_TENSOR_BYTES", 1000)
    with pytest.raises(CheckpointError, match=r"refusing a (storage|tensor)"):
        safe_torch_load(path)


def test_file_size_and_pickle_length_are_capped(tmp_path, monkeypatch):
    path = _save({"w": list(range(2000))}, tmp_path / "m.pt")
    monkeypatch.setattr(untrusted_pickle, "MAX_PICKLE_OPS", 1000)
    with pytest.raises(CheckpointError, match="more than 1000 opcodes"):
        safe_torch_load(path)
    monkeypatch.setattr(untrusted_pickle, "MAX_FILE_BYTES", 1000)
    with pytest.raises(CheckpointError, match="larger than 1000 bytes"):
        safe_torch_load(path)


def test_containers_are_capped(monkeypatch):
    monkeypatch.setattr(untrusted_pickle, "MAX_CONTAINER_ITEMS", 10)
    with pytest.raises(CheckpointError, match="list of 11 items"):
        safe_pickle.loads(pickle.dumps({"x": list(range(11))}, protocol=2))
    assert safe_pickle.loads(pickle.dumps({"x": list(range(10))}, protocol=2)) == {"x": list(range(10))}


def test_bytes_cannot_be_allocated_from_a_count():
    payload = b"\x80\x02c__builtin__\nbytes\nJ\x00\x00\x00\x40\x85R."  # bytes(2**30)
    with pytest.raises(CheckpointError, match=r"builtins\.bytes"):
        safe_pickle.loads(payload)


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


# ---------------------------------------------------------------------------------------------
# Checksums of the released files
# ---------------------------------------------------------------------------------------------


def _listed() -> dict[str, str]:
    lines = atla.RELEASE_CHECKSUMS.read_text().splitlines()
    return {name: digest for digest, name in (line.split("  ", 1) for line in lines)}


@needs_release
def test_released_files_are_all_listed_and_verify():
    root = RELEASE.parent
    files = sorted(root.glob("*/*.model"))
    assert {f.relative_to(root).as_posix() for f in files} == set(_listed())
    for file in files:
        assert atla.verify_release_file(file) == _listed()[f"{file.parent.name}/{file.name}"]


@needs_release
def test_a_modified_copy_of_a_released_file_is_refused(tmp_path):
    copy = tmp_path / "PPO" / "attack-ppo-hopper.model"  # matched by its last two components
    copy.parent.mkdir()
    shutil.copyfile(RELEASE / copy.name, copy)
    assert atla.verify_release_file(copy) == _listed()["PPO/attack-ppo-hopper.model"]

    data = bytearray(copy.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 10] = bytes(b ^ 0xFF for b in data[middle : middle + 10])
    copy.write_bytes(data)
    actual, expected = hashlib.sha256(data).hexdigest(), _listed()["PPO/attack-ppo-hopper.model"]
    for load in (
        lambda: atla.verify_release_file(copy),
        lambda: load_atla_attack(copy, "Hopper-v5", epsilon=0.075),
        lambda: load_atla_victim(copy, "Hopper-v5"),
    ):
        with pytest.raises(CheckpointError, match="sha256") as err:
            load()
        assert str(copy) in str(err.value) and actual in str(err.value) and expected in str(err.value)


def test_unlisted_files_are_refused_unless_allowed(tmp_path, fake_module):
    # Named like a released file, but not in a PPO/ or SAPPO/ folder: not listed, so read by default.
    path = _save(_checkpoint(), tmp_path / "model-ppo-hopper.model")
    with pytest.raises(CheckpointError, match="not a released ATLA file"):
        atla.verify_release_file(path)
    assert (
        atla.verify_release_file(path, allow_unlisted=True) == hashlib.sha256(path.read_bytes()).hexdigest()
    )
    with pytest.raises(CheckpointError, match="not a released ATLA file"):
        load_atla_victim(path, "Hopper-v5", allow_unlisted=False)
    assert load_atla_victim(path, "Hopper-v5").obs_dim == 11
