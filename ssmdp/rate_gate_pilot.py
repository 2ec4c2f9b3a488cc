"""Rate-gate variants compared on selection episodes: the pilot that picks the rates stage's settings.

One task and one target rate: the TFA's β is bisected on ``seeds.search`` episodes and its
decisions are cloned as in the rates stage (:func:`ssmdp.rates.search_threshold`); then every
variant (a set of ``params.yaml`` overrides, e.g. ``rates.gate.acting=sampled``) trains one gate per
PPO seed from that same start. A run is judged as the rates stage keeps its checkpoint, on the
``seeds.gate_selection`` episodes only: the evaluation episodes are never read, so the variant the
pilot prefers may then be evaluated on them.

    python -m ssmdp.rate_gate_pilot --task Walker2d-v5 --rate 0.05 --seeds 1 2 3 \\
        --set rates.gate.long_runs.timesteps.Walker2d-v5=300000 --set rates.gate.acting=deterministic \\
        --variant plain --variant sampled rates.gate.acting=sampled --out runs/pilot

writes ``<out>/<variant>/<run>/`` (each gate's artefact, selection curve and λ per rollout),
``<out>/runs.csv`` (one row per run) and ``<out>/variants.csv`` (one row per variant).
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import pandas as pd
import torch
import yaml

from ssmdp.config import ConfigError, Params, load_params, parse_params
from ssmdp.io import atomic_save, read_json
from ssmdp.layout import COSTS_FILE, DATA, METRICS_FILE, PARAMS_FILE, RUNS_FILE, VARIANTS_FILE, TaskDirs
from ssmdp.rate_gate import CloneData, RateGate, RateGateMetrics, RateGateRun, train_rate_gate
from ssmdp.rates import Loaded, gate_run, load_attack, search_threshold
from ssmdp.ray_tasks import gather, put, ray_session
from ssmdp.rollout import rollout

#: The last rollouts whose attack rate a run's summary averages (the rate the dual step settles at).
LAST_ROLLOUTS = 10


def with_overrides(params: Params, overrides: list[str]) -> Params:
    """``params`` with each ``dotted.key=value`` set (the value read as YAML), validated again."""
    raw = copy.deepcopy(params.model_dump())
    for item in overrides:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"an override is written key=value, got {item!r}")
        *path, last = key.split(".")
        node = raw
        for part in path:
            if not isinstance(node, dict) or part not in node:
                raise ConfigError(f"{key}: no such key in params ({part!r})")
            node = node[part]
        if not isinstance(node, dict) or last not in node:
            raise ConfigError(f"{key}: no such key in params ({last!r})")
        node[last] = yaml.safe_load(value)
    return parse_params(raw)


def rate_split(task: str, run: RateGateRun, loaded: Loaded, n_envs: int, gate_dir: str) -> dict[str, float]:
    """The kept gate of ``gate_dir`` on the selection episodes again: its rate per episode (what a
    target names and selection reads) beside its share of all attacked steps, and the per-episode
    rates of the episodes that end early (falls) and of those that run to the time limit."""
    v, h, t, q = loaded["victim"], loaded["adversary"], loaded["tentative"], loaded["q_sha256"]
    gate = RateGate.load(gate_dir, v, h, t, q, run.sampling_seed)
    res = rollout(v, task, list(run.selection_seeds), adversary=h, gate=gate, n_envs=n_envs)
    rates, lengths = res.attack_rates, res.lengths
    fell = lengths < gym.spec(task).max_episode_steps
    return {
        "selection_episode_rate": float(rates.mean()),
        "selection_step_rate": float(res.attacked_steps.sum() / lengths.sum()),
        "selection_falls": float(fell.mean()),
        "falling_episode_rate": float(rates[fell].mean()) if fell.any() else np.nan,
        "surviving_episode_rate": float(rates[~fell].mean()) if (~fell).any() else np.nan,
    }


def _train(
    task: str, run: RateGateRun, data: CloneData, params: Params, data_dir: str, out_dir: str
) -> tuple[RateGateMetrics, dict[str, float]]:
    """One gate of one variant (a Ray task): train it, keep its best checkpoint in ``out_dir``, and
    split its rate (:func:`rate_split`)."""
    torch.set_num_threads(params.torch_threads)
    loaded = load_attack(task, params, data_dir)
    v, h, t, q = loaded["victim"], loaded["adversary"], loaded["tentative"], loaded["q_sha256"]
    metrics = train_rate_gate(task, run, v, h, t, q, data, out_dir, params.rollout_envs)
    return metrics, rate_split(task, run, loaded, params.rollout_envs, out_dir)


def _split_only(task: str, run: RateGateRun, params: Params, data_dir: str, out_dir: str):
    """A run already in ``out_dir`` (a Ray task): its metrics, and its rate split."""
    torch.set_num_threads(params.torch_threads)
    loaded = load_attack(task, params, data_dir)
    return read_json(Path(out_dir) / METRICS_FILE), rate_split(
        task, run, loaded, params.rollout_envs, out_dir
    )


def run_row(
    variant: str, metrics: RateGateMetrics, split: dict[str, float], costs: pd.DataFrame
) -> dict[str, Any]:
    """One run's summary: its kept checkpoint on the selection episodes, and where λ went."""
    last = costs.tail(LAST_ROLLOUTS)
    return {
        "variant": variant,
        "seed": metrics["seed"],
        "clone_agreement": metrics["clone_agreement"],
        "clone_entropy": metrics.get("clone_entropy", np.nan),
        "selection_return": metrics["selection_return"],
        "selection_rate": metrics["selection_rate"],
        "within_tolerance": metrics["within_tolerance"],
        "kept_trained": metrics["best_timesteps"] > 0,
        "best_timesteps": metrics["best_timesteps"],
        **split,
        "rollout_rate_last": float(last["rollout_attack_rate"].mean()),
        "final_cost": metrics["final_cost"],
        "wall_seconds": metrics["wall_seconds"],
    }


def variant_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per variant, over its seeds: the mean selection return (lower is more damage), how many runs
    meet the rate and how many keep a trained checkpoint rather than the clone."""
    grouped = runs.groupby("variant", sort=False)
    return pd.DataFrame(
        {
            "seeds": grouped.size(),
            "selection_return": grouped["selection_return"].mean(),
            "selection_return_sd": grouped["selection_return"].std(ddof=1),
            "selection_rate": grouped["selection_rate"].mean(),
            "within_tolerance": grouped["within_tolerance"].sum(),
            "kept_trained": grouped["kept_trained"].sum(),
            "clone_entropy": grouped["clone_entropy"].mean(),
        }
    ).reset_index()


def compare_variants(
    task: str,
    rate: float,
    params: Params,
    variants: dict[str, list[str]],
    seeds: list[int],
    data_dir: str | Path,
    out_dir: str | Path,
    train: bool = True,
) -> pd.DataFrame:
    """Train one gate per (variant, seed) from the same TFA start; the per-variant table. With
    ``train`` False, the runs already in ``out_dir`` are read and only their rates are split again."""
    if task not in params.rates.tasks:
        raise ConfigError(f"unknown task {task!r}; the rates stage runs {', '.join(params.rates.tasks)}")
    if not variants:
        raise ConfigError("give at least one --variant")
    if not seeds:
        raise ConfigError("give at least one PPO seed")
    configured = {name: with_overrides(params, sets) for name, sets in variants.items()}
    data_dir, out_dir = str(Path(data_dir).resolve()), Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    with ray_session(out_dir) as remote:
        [(choice, clone)] = gather(
            [remote(search_threshold)("tentative_frame", rate, task, params, data_dir)],
            f"pilot@{task} search",
        )
        data = put(clone["data"])
        jobs = [
            (name, gate_run(p, task, choice, clone, seed), out_dir / name)
            for name, p in configured.items()
            for seed in seeds
        ]
        work = _train if train else _split_only
        refs = [
            remote(work)(
                task, run, *([data] if train else []), configured[name], data_dir, str(folder / run.name)
            )
            for name, run, folder in jobs
        ]
        results = gather(refs, f"pilot@{task} gates")
    rows = [
        run_row(name, m, split, pd.read_csv(folder / run.name / COSTS_FILE))
        for (name, run, folder), (m, split) in zip(jobs, results, strict=True)
    ]
    runs = pd.DataFrame(rows)
    table = variant_table(runs)
    atomic_save(out_dir / RUNS_FILE, lambda p: runs.to_csv(p, index=False))
    atomic_save(out_dir / VARIANTS_FILE, lambda p: table.to_csv(p, index=False))
    return table


class Pilot(NamedTuple):
    """A pilot's command line, read and checked: what :func:`compare_variants` is called with."""

    task: str
    rate: float
    params: Params
    variants: dict[str, list[str]]
    seeds: list[int]
    data_dir: str
    out_dir: str
    train: bool


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m ssmdp.rate_gate_pilot", description=__doc__.split("\n")[0])
    p.add_argument("--task", required=True)
    p.add_argument("--rate", type=float, required=True, help="the target attack rate")
    p.add_argument("--seeds", type=int, nargs="+", required=True, help="PPO seeds of every variant")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="for every variant")
    p.add_argument(
        "--variant",
        action="append",
        nargs="+",
        required=True,
        metavar=("NAME", "KEY=VALUE"),
        help="a variant's name and its overrides (repeat for each variant)",
    )
    p.add_argument("--params", default=PARAMS_FILE)
    p.add_argument("--data", default=None, help="the task's stage folders (default: data/<task>)")
    p.add_argument("--out", required=True)
    p.add_argument(
        "--split-only",
        action="store_true",
        help="train nothing: split the rates of the runs already in --out again (runs.csv, variants.csv)",
    )
    return p


def prepare(argv: list[str] | None = None) -> Pilot:
    """Read the command line and validate every variant's params, before any run starts."""
    args = parser().parse_args(argv)
    if not 0.0 < args.rate < 1.0:
        raise ConfigError(f"--rate must lie in (0, 1), got {args.rate}")
    variants = {name: [*args.set, *sets] for name, *sets in args.variant}
    if len(variants) != len(args.variant):
        raise ConfigError("two variants share a name")
    params = load_params(args.params)
    for sets in variants.values():
        with_overrides(params, sets)
    data_dir = args.data or str(DATA / args.task)
    missing = [
        str(d) for d in (TaskDirs(Path(data_dir)).victim, TaskDirs(Path(data_dir)).sarsa) if not d.is_dir()
    ]
    if missing:
        raise ConfigError(
            f"no stage folder {', '.join(missing)}: the pilot needs the task's victim, h and Q′"
        )
    return Pilot(
        args.task,
        args.rate,
        with_overrides(params, args.set),
        variants,
        args.seeds,
        data_dir,
        args.out,
        not args.split_only,
    )


def main(argv: list[str] | None = None) -> None:
    table = compare_variants(*prepare(argv))
    with pd.option_context("display.width", 160, "display.max_columns", 20):
        print(table.to_string(index=False, float_format=lambda v: f"{v:,.3f}"))


if __name__ == "__main__":
    main()
