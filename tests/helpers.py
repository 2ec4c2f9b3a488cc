"""What several test files share: the repo's paths, tiny params, running a stage notebook, and
look-alikes of Zhang et al.'s ATLA checkpoints (their classes, pickled under a module that no longer
exists at load time)."""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from ssmdp import demo

REPO = Path(__file__).resolve().parent.parent
TASK = "Hopper-v5"


def notebook_errors(path: Path) -> list:
    """The error outputs of an executed notebook."""
    import nbformat

    nb = nbformat.read(path, as_version=4)
    return [
        o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.output_type == "error"
    ]


def run_stage_notebook(name: str, tmp_path: Path, params: dict | None = None, **parameters) -> Path:
    """Execute ``notebooks/<name>.ipynb`` with papermill on ``params`` (default: tiny params for
    ``TASK``); return the executed copy, asserting it has no error output."""
    import papermill as pm

    params_path = tmp_path / "params.yaml"
    params_path.write_text(yaml.safe_dump(params or tiny_params()))
    executed = tmp_path / f"{name}.ipynb"
    pm.execute_notebook(
        REPO / "notebooks" / f"{name}.ipynb",
        executed,
        parameters={"task": TASK, "params_path": str(params_path), **parameters},
        kernel_name="python3",
        progress_bar=False,
    )
    assert not notebook_errors(executed)
    return executed


def tiny_params(task: str = TASK) -> dict:
    """The repo's params.yaml cut down to one task and a budget of seconds (a fresh copy each call)."""
    return demo.tiny_params(yaml.safe_load((REPO / "params.yaml").read_text()), task)


# --- ATLA look-alikes ----------------------------------------------------------------------------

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
