"""Section 6, how cost grows: evaluation wall time against parallel episodes, a no-op dvc repro on a
fresh clone, the stage wall times the stages recorded, peak RSS of each stage kind (measured in
children, see ``stages``), and the ``dvc repro --force`` of Table 1 projected from the records."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

from common import eval_seeds, interleaved, log, median, paper_params, timed_rollout
from settings import (
    BENCH,
    DATA,
    DVC_TIMEOUT_S,
    HWM_MARK,
    NOTEBOOKS,
    ONE_TASK,
    REPO,
    SCRATCH,
    TABLE1_CHAIN,
    Sizes,
)

from ssmdp import layout

# -------------------------------------------------------------------------------------- 6. growth


def measure_scaling(s: Sizes) -> dict:
    """Attacked evaluation wall time against the number of parallel episodes (n_envs = episodes)."""
    walls: dict[str, list[float]] = {str(n): [] for n in s.scaling_episodes}
    steps = {}
    for _, case in interleaved(list(walls), s.repeats):
        wall, res = timed_rollout(ONE_TASK, eval_seeds(int(case)), attacked=True)
        walls[case].append(wall)
        steps[case] = int(res.lengths.sum())
    out = {
        n: {"wall_s": median(w), "env_steps": steps[n], "env_steps_per_s": steps[n] / median(w)}
        for n, w in walls.items()
    }
    log("eval wall time: " + ", ".join(f"{n} episodes {v['wall_s']:.2f} s" for n, v in out.items()))
    return {"task": ONE_TASK, "attacked": True, "episodes": out}


def run_killable(cmd: list[str], cwd: Path, env: dict, timeout: float) -> tuple[int | None, str, float]:
    """Run ``cmd`` in its own process group; on timeout kill that group. (returncode or None, output, s)."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        cmd,
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        output, _ = proc.communicate(timeout=timeout)
        code = proc.returncode
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        output, _ = proc.communicate()
        code = None
    return code, output, time.perf_counter() - t0


def measure_dvc_noop(quick: bool) -> dict:
    """``python -m dvc repro`` on a fresh ``git clone`` (the committed state), the venv's bin first on
    PATH. A first clone checks with ``dvc status`` that nothing would run; if something would, the
    second clone times ``dvc repro --dry`` instead, so the benchmark never starts a stage. --quick
    times the ``dvc status`` of the first clone only."""
    env = {**os.environ, "PATH": str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", "")}

    def fresh_clone(name: str) -> Path:
        dest = SCRATCH / name
        shutil.rmtree(dest, ignore_errors=True)
        subprocess.run(["git", "clone", "--quiet", "--no-hardlinks", str(REPO), str(dest)], check=True)
        return dest

    def dvc(args: list[str], clone: str) -> tuple[int | None, str, float]:
        return run_killable([sys.executable, "-m", "dvc", *args], fresh_clone(clone), env, DVC_TIMEOUT_S)

    cmd = ["status"]
    code, output, wall = dvc(cmd, "clone-status")
    up_to_date = code == 0 and "up to date" in output
    stale = [x.rstrip(":") for x in output.splitlines() if x.endswith(":") and x[:1] not in ("", " ", "\t")]
    changed = sorted({x.split(":", 1)[1].strip() for x in output.splitlines() if "modified:" in x})
    if not quick:
        cmd = ["repro"] if up_to_date else ["repro", "--dry"]
        code, output, wall = dvc(cmd, "clone-repro")
    lines = [x.strip() for x in output.splitlines() if x.strip()]
    printed = lines[-1] if up_to_date and lines else f"{len(stale)} stages not up to date: {', '.join(stale)}"
    out = {
        "command": "python -m dvc " + " ".join(cmd),
        "up_to_date": up_to_date,
        "returncode": code,
        "wall_s": wall,
        "printed": printed[:300],
        "dvc_status_changed": changed,  # what a fresh clone's dvc status lists as modified
    }
    log(f"dvc: {out['command']} {wall:.1f} s ({out['printed'][:80]})")
    return out


def stage_records() -> list[dict]:
    """Each stage's wall time as recorded by the stage: its notebook's papermill duration (the whole
    stage) and the timing keys of its metrics.json; and how many other recorded stages ran at the same
    time (other jobs on the machine are not recorded anywhere, so they cannot be counted)."""
    rows = []
    items = [(kind, task, f"{task}/{nb}") for task in paper_params().tasks for kind, nb in NOTEBOOKS.items()]
    for kind, task, nb in [*items, ("report", None, "08_report")]:
        path = REPO / layout.EXECUTED / f"{nb}.ipynb"
        if not path.is_file():
            continue
        pm = json.loads(path.read_text())["metadata"].get("papermill", {})
        metrics_path = getattr(layout.TaskDirs.of(task, DATA), kind) / layout.METRICS_FILE if task else None
        metrics = json.loads(metrics_path.read_text()) if metrics_path and metrics_path.is_file() else {}
        rows.append(
            {
                "stage": f"{kind}@{task}" if task else kind,
                "kind": kind,
                "task": task,
                "notebook_s": pm.get("duration"),
                "start": pm.get("start_time"),
                "end": pm.get("end_time"),
                "metrics": {k: v for k, v in metrics.items() if k.endswith("_seconds") or k == "timesteps"},
            }
        )
    timed = [r for r in rows if r["start"] and r["end"]]
    spans = [(datetime.fromisoformat(r["start"]), datetime.fromisoformat(r["end"])) for r in timed]
    for r in rows:
        r["overlapping_stages"] = None
    for r, (a0, a1) in zip(timed, spans, strict=True):
        r["overlapping_stages"] = sum(b0 < a1 and a0 < b1 for b0, b1 in spans) - 1
    return rows


def project_table1(records: list[dict]) -> dict:
    """``dvc repro --force`` of Table 1's chain (victim … evaluate per task, then report) from the
    recorded stage times: as dvc runs it (one stage at a time), and as 2 lanes (the per-task chains
    split over 2 cores, longest first)."""
    seconds = {r["stage"]: r["notebook_s"] for r in records if r["notebook_s"] is not None}
    chains, missing = {}, []
    for task in paper_params().frame_attack_tasks:
        stages = [f"{k}@{task}" for k in TABLE1_CHAIN]
        missing += [st for st in stages if st not in seconds]
        chains[task] = sum(seconds.get(st, 0.0) for st in stages)
    report = seconds.get("report", 0.0)
    lanes = [0.0, 0.0]
    for chain in sorted(chains.values(), reverse=True):
        lanes[lanes.index(min(lanes))] += chain
    return {
        "chains_h": {t: c / 3600 for t, c in chains.items()},
        "one_stage_at_a_time_h": (sum(chains.values()) + report) / 3600,
        "two_lanes_h": (max(lanes) + report) / 3600,
        "missing_records": missing,
        "source": "stage wall times as recorded by the stages (executed notebooks' papermill duration)",
    }


def measure_peak_rss(s: Sizes) -> dict:
    """Peak RSS of each stage kind: a short version of the stage's core function in a child process
    (``--stage-child``), which prints its own ``VmHWM`` last. Not ``ru_maxrss``: on Linux a child's
    ``ru_maxrss`` starts at its parent's RSS (inherited across fork and exec), so every child of
    this large process would report at least this process's size."""
    out = {}
    logs = SCRATCH / "stage-logs"
    logs.mkdir(parents=True, exist_ok=True)
    for kind in s.rss_kinds:
        missing = report_inputs_missing() if kind == "report" else []
        if missing:
            out[kind] = {"skipped": f"its inputs are not there yet: {', '.join(missing)}"}
            continue
        cmd = [sys.executable, str(BENCH), "--stage-child", kind] + (["--quick"] * s.quick)
        log_path = logs / f"{kind}.log"
        t0 = time.perf_counter()
        with log_path.open("w") as log_file:
            code = subprocess.run(cmd, cwd=REPO, stdout=log_file, stderr=subprocess.STDOUT).returncode
        wall = time.perf_counter() - t0
        lines = log_path.read_text().strip().splitlines() or ["no output"]
        out[kind] = {"wall_s": wall, "returncode": code}
        if code == 0 and lines[-1].startswith(HWM_MARK):
            out[kind]["peak_rss_mb"] = int(lines[-1].split()[1]) / 1024
            log(f"peak RSS {kind}: {out[kind]['peak_rss_mb']:.0f} MB ({wall:.0f} s)")
        else:
            out[kind]["error"] = lines[-1][:200]
            log(f"peak RSS {kind}: failed (exit {code}), see {log_path}")
    return out


def report_inputs_missing() -> list[str]:
    paths = []
    for task in paper_params().frame_attack_tasks:
        dirs = layout.TaskDirs.of(task, DATA)
        for path in (
            dirs.evaluate / layout.SUMMARY_FILE,
            dirs.evaluate / layout.CURVES_FILE,
            dirs.frontier / layout.POINTS_FILE,
        ):
            if not path.is_file():
                paths.append(str(path.relative_to(REPO)))
    return paths
