"""The paper's own setting: every attack of the pipeline on the victims Zhang et al. released.

    python -m ssmdp.paper_victims --release <ATLA_robust_RL>/src/models/atla_release/PPO [--resume]

Copies the repo's code to a scratch directory, sets ``source.<task>: {atla: attack-ppo-*.model}``
for Hopper, HalfCheetah and Walker2d (Ant's release has MuJoCo 1.5's 111-dim observations, which
Ant-v5 does not have) and runs the real pipeline there with ``dvc repro``: the victim and adversary
stages import the released models, every later stage runs on them unchanged, at the repo's own
paper-scale settings. Then it writes, in the repo:

* ``results/paper_victims.csv`` — ``task, method, episodes, mean, std, attack_rate``
* ``results/paper_victims/`` — the run's Table 1 and Fig. 2, its params.yaml, executed notebooks
  and every artefact but the models (metrics, sweeps, episodes)

The released files themselves are never copied into the repo (nor are the SB3 copies made of them).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

import pandas as pd
import yaml

from ssmdp.demo import REPO, dvc, scratch_copy
from ssmdp.evaluate import METHODS
from ssmdp.io import atomic_save
from ssmdp.layout import (
    DATA,
    EXECUTED,
    PAPER_VICTIMS_CSV,
    PAPER_VICTIMS_DIR,
    PARAMS_FILE,
    REPORT_FILES,
    RESULTS,
    SUMMARY_FILE,
    TaskDirs,
)

#: The released attack file of each task whose observations fit gymnasium's v5 task.
RELEASE_FILES = {
    "Hopper-v5": "attack-ppo-hopper.model",
    "HalfCheetah-v5": "attack-ppo-halfcheetah.model",
    "Walker2d-v5": "attack-ppo-walker.model",
}
COLUMNS = ["task", "method", "episodes", "mean", "std", "attack_rate"]
#: Not copied into the repo's record of the run.
MODEL_FILES = ("*.zip", "*.npz", "*.pt", ".*")


def paper_victim_params(raw: dict, release: Path, tasks: list[str]) -> dict:
    """``raw`` (the repo's params.yaml) with ``tasks`` imported from the release directory."""
    raw = yaml.safe_load(yaml.safe_dump(raw))  # a deep copy
    raw["tasks"] = raw["frame_attack_tasks"] = list(tasks)
    # The stages that run for a subset of the tasks keep theirs among the imported ones (or, if none
    # is, run for all of them: a task list may not be empty).
    subsets = (raw["gate"]["frontier"], raw["rates"], raw["burst_diagnostic"], raw.get("sarsa_fits"))
    for section in (s for s in subsets if s is not None):
        section["tasks"] = [t for t in section["tasks"] if t in tasks] or list(tasks)
    raw["source"] = {t: {"atla": str((release / RELEASE_FILES[t]).resolve())} for t in tasks}
    return raw


def collect(run_dir: Path, tasks: list[str]) -> pd.DataFrame:
    """One row per task and method from the run's ``data/<task>/evaluate/summary.json``."""
    rows = []
    for task in tasks:
        summary = json.loads((TaskDirs.of(task, run_dir / DATA).evaluate / SUMMARY_FILE).read_text())
        methods = summary["methods"]
        rows += [{"task": task, "method": m, **{k: methods[m][k] for k in COLUMNS[2:]}} for m in METHODS]
    return pd.DataFrame(rows, columns=COLUMNS)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--release", required=True, type=Path, help="the folder of attack-ppo-*.model files")
    ap.add_argument("--dest", default="/tmp/ssmdp-paper-victims", type=Path, help="scratch run directory")
    ap.add_argument("--tasks", nargs="+", default=list(RELEASE_FILES), choices=list(RELEASE_FILES))
    ap.add_argument(
        "--resume",
        action="store_true",
        help="keep an earlier run's artefacts in --dest: dvc repro reruns only what changed since",
    )
    args = ap.parse_args()
    missing = [
        str(args.release / RELEASE_FILES[t])
        for t in args.tasks
        if not (args.release / RELEASE_FILES[t]).is_file()
    ]
    if missing:
        sys.exit(f"released attack files not found: {', '.join(missing)} (clone ATLA_robust_RL; see README)")

    dest = scratch_copy(args.dest, keep_artefacts=args.resume)
    params = paper_victim_params(yaml.safe_load((dest / PARAMS_FILE).read_text()), args.release, args.tasks)
    (dest / PARAMS_FILE).write_text(yaml.safe_dump(params, sort_keys=False))
    print(f"running the pipeline on the released victims in {dest} ...", flush=True)
    proc = dvc(["repro"], dest, capture=False)
    if proc.returncode:
        sys.exit(proc.returncode)

    table = collect(dest, args.tasks)
    record = REPO / RESULTS / PAPER_VICTIMS_DIR
    staging = record.with_name(f".{PAPER_VICTIMS_DIR}.tmp")  # assembled aside, then swapped in whole
    shutil.rmtree(staging, ignore_errors=True)
    shutil.copytree(dest / EXECUTED, staging / EXECUTED)
    # Every small artefact too (metrics, sweeps, episodes), but no model: the SB3 copies of the
    # released models are theirs, and stay out of the repo like the release itself.
    shutil.copytree(dest / DATA, staging / DATA, ignore=shutil.ignore_patterns(*MODEL_FILES))
    for name in REPORT_FILES:
        shutil.copy2(dest / RESULTS / name, staging / name)
    shutil.copy2(dest / PARAMS_FILE, staging / PARAMS_FILE)
    shutil.rmtree(record, ignore_errors=True)
    staging.rename(record)
    csv = REPO / RESULTS / PAPER_VICTIMS_CSV
    atomic_save(csv, lambda p: table.to_csv(p, index=False))
    print(table.to_string(index=False))
    print(f"wrote {csv} and {record}/")


if __name__ == "__main__":
    main()
