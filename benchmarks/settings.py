"""Every setting of the benchmark in one place: paths, the sizes of a full and a --quick run, the
stage kinds, timeouts, and the targets each figure is read against. Nothing here runs anything."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ssmdp import layout  # paths only: no torch

REPO = Path(__file__).resolve().parent.parent
DATA = REPO / layout.DATA
SCRATCH = Path("/tmp/ssmdp-bench")  # clones, grid outputs, stage outputs, --quick results
#: Stage kinds whose peak RSS is measured (a frontier run: what one Ray worker of the frontier runs).
RSS_KINDS = ("victim", "adversary", "sarsa", "tentative", "gate", "frontier_run", "evaluate", "report")
HWM_MARK = "VmHWM_kB"  # the last line a stage child prints: its peak RSS
#: The entry point: a stage child (peak RSS) is this script run with ``--stage-child``.
BENCH = REPO / "benchmarks" / "bench.py"


@dataclasses.dataclass(frozen=True)
class Sizes:
    tasks: tuple[str, ...]  # tasks of the per-task figures (1-3)
    repeats: int  # interleaved repeats of every ratio; medians are reported
    episodes: int  # episodes of one evaluation, all in parallel (n_envs = episodes)
    raw_steps: int  # batched steps of the raw vector env per repeat
    mj_steps: int  # mujoco.mj_step calls per repeat
    train_steps: int  # env steps of each PPO of train_vs_sb3_default
    grid_costs: tuple[float, ...]  # λ of the small gate grid
    grid_seeds: tuple[int, ...]  # PPO seeds of the small gate grid
    grid_steps: int  # gate-training env steps of each grid run
    grid_episodes: int  # selection and evaluation episodes of each grid run
    grid_repeats: int  # interleaved repeats of the grid (sequential / Ray)
    scaling_episodes: tuple[int, ...]  # parallel episodes of the growth figure
    stage_steps: int  # PPO env steps of the short stage versions (peak RSS)
    rss_kinds: tuple[str, ...]  # stage kinds whose peak RSS is measured
    quick: bool


FULL = Sizes(
    tasks=("Hopper-v5", "HalfCheetah-v5", "Walker2d-v5", "Ant-v5"),
    repeats=3,
    episodes=50,
    raw_steps=300,
    mj_steps=20_000,
    train_steps=49_152,  # 12 rollouts of the pipeline's PPO (16 x 256), 24 of the default (1 x 2048)
    grid_costs=(0.1, 1.0),
    grid_seeds=(1, 2),
    grid_steps=32_768,  # 8 rollouts of the gate's PPO
    grid_episodes=50,  # as gate.selection_episodes and evaluate.episodes in params.yaml
    grid_repeats=2,
    scaling_episodes=(10, 50, 200),
    stage_steps=8_192,  # 2 rollouts of 16 x 256
    rss_kinds=RSS_KINDS,
    quick=False,
)
QUICK = Sizes(
    tasks=("Hopper-v5",),
    repeats=1,
    episodes=4,
    raw_steps=20,
    mj_steps=1_000,
    train_steps=2_048,
    grid_costs=(0.1,),
    grid_seeds=(1, 2),
    grid_steps=2_048,
    grid_episodes=4,
    grid_repeats=1,
    scaling_episodes=(2, 4, 8),
    stage_steps=256,
    rss_kinds=("gate",),  # one child: the others run the same code (each checked once with --quick sizes)
    quick=True,
)
#: Tasks of the one-task figures (training, grid, growth, peak RSS).
ONE_TASK = "Hopper-v5"
#: Ray workers the paper-scale frontier grid is projected onto (besides this machine's cores).
RAY_WORKERS = (8, 32)
#: The gate PPO of the --quick grid: rollouts of 16 x 64 instead of 16 x 256.
QUICK_GATE_PPO = {"n_steps": 64, "batch_size": 256}
#: A worker's half of an evaluation fails the benchmark (instead of hanging it) after this many seconds.
POOL_TIMEOUT_S = 900
#: A no-op dvc repro is killed (and reported so) after this many seconds.
DVC_TIMEOUT_S = 600
#: The targets each figure is read against: key → (comparison, value).
TARGETS = {
    "eval_vs_raw": (">=", 0.9),
    "eval_2core_vs_1core": (">=", 1.6),
    "train_vs_sb3_default": (">=", 4.0),
    "grid_parallel_speedup": (">=", 1.8),
    "dvc_noop_seconds": ("<", 10.0),
    "peak_rss_mb": ("<", 2048.0),
    "table1_chain_hours_2_cores": ("<=", 2.0),
}
#: Stage kind → its notebook (executed/<task>/<notebook>.ipynb records its wall time).
NOTEBOOKS = {
    "victim": "01_victim",
    "adversary": "02_adversary",
    "sarsa": "03_robust_sarsa",
    "tentative": "04_tentative",
    "gate": "05_gate",
    "evaluate": "06_evaluate",
    "frontier": "07_frontier",
}
TABLE1_CHAIN = ("victim", "adversary", "sarsa", "tentative", "gate", "evaluate")
