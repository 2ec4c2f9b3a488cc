"""What the pipeline costs here, as ratios measured side by side, and how that cost grows.

    make bench                                 # = python benchmarks/bench.py
    python benchmarks/bench.py --quick         # tiny sizes, writes to /tmp/ssmdp-bench/: checks it runs

One run measures everything and writes ``benchmarks/results.json`` and ``benchmarks/results.md`` (the
table the README quotes). Each ratio is measured in this run: its cases alternate within every repeat
(A B, B A, ...) and the medians are compared. Nothing is asserted: the targets are printed
next to what was measured. Both files name the machine (cores, CPU model, load average at start and
end), the commit (``-dirty`` if tracked files differ from it) and the date; run it on an idle machine.

Sections, top to bottom, one function each:

1. ``raw``: the vector env of every rollout (``make_rollout_envs``) stepped with random actions, and
   ``mujoco.mj_step`` alone: the floor of any attacked loop.
2. ``eval_vs_raw``: ``ssmdp.rollout.rollout`` (victim, Optimal Attack, learned gate; and clean) with
   one slot per episode, in env steps (sum of episode lengths) per second over the raw rate.
3. ``eval_2core_vs_1core``: the same episodes split across 2 processes against 1 process.
4. ``train_vs_sb3_default``: the pipeline's victim PPO against SB3's default PPO, env steps per second.
5. ``grid_parallel_speedup``: a small gate grid through ``ssmdp.frontier.run_grid`` on Ray against
   ``train_and_evaluate`` in a loop; per-run cost and the paper-scale grid projected from it.
6. growth: evaluation wall time against parallel episodes, a no-op ``dvc repro`` on a fresh clone,
   the stage wall times the stages recorded, peak RSS of each stage kind, and the projected
   ``dvc repro --force``.

Modules, in this folder: ``settings`` (every size, path and target), ``common`` (what the sections
share), ``throughput`` (1-4), ``grid`` (5), ``growth`` (6), ``stages`` (the peak-RSS children),
``results_md`` (results.md and the targets table); this file runs them and writes the results.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time

from common import attack, log, machine, paper_params
from grid import grid_params, measure_grid, project_frontier
from growth import measure_dvc_noop, measure_peak_rss, measure_scaling, project_table1, stage_records
from results_md import headline, markdown
from settings import FULL, QUICK, REPO, RSS_KINDS, SCRATCH
from stages import stage_child, stage_params
from throughput import measure_2core, measure_eval_vs_raw, measure_raw, measure_train, victim_ppo

from ssmdp.layout import BENCHMARK_JSON, BENCHMARK_MD, BENCHMARK_PARTIAL_JSON


def check_full_settings() -> None:
    """--quick runs tiny sizes; this at least loads every full-size setting and artefact it would use."""
    grid_params(FULL)
    for kind in FULL.rss_kinds:
        stage_params(kind, quick=False)
    for task in FULL.tasks:
        attack(task)
        victim_ppo(task)
    log(f"full-size settings valid; artefacts of {', '.join(FULL.tasks)} load")


# ----------------------------------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="tiny sizes, results to /tmp/ssmdp-bench/")
    ap.add_argument(
        "--one-pass",
        action="store_true",
        help="full sizes, but one repeat of each figure and no peak-RSS children (about a third of the time)",
    )
    ap.add_argument("--stage-child", choices=RSS_KINDS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.stage_child:
        stage_child(args.stage_child, args.quick)
        return

    import torch

    sizes = QUICK if args.quick else FULL
    if args.one_pass and not args.quick:
        sizes = dataclasses.replace(FULL, repeats=1, grid_repeats=1, rss_kinds=())
    out_dir = SCRATCH if args.quick else REPO / "benchmarks"
    for d in (SCRATCH, out_dir):
        d.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(paper_params().torch_threads)
    t0 = time.perf_counter()
    r: dict = {"machine": machine(), "sizes": dataclasses.asdict(sizes)}
    log(f"{r['machine']['cores']} cores, {r['machine']['cpu']}, commit {r['machine']['commit']}")
    if sizes.quick:
        check_full_settings()
    try:
        r["raw_env_steps_per_s"] = measure_raw(sizes)
        r["eval_vs_raw"] = measure_eval_vs_raw(sizes)
        r["eval_2core_vs_1core"] = measure_2core(sizes)
        r["train_vs_sb3_default"] = measure_train(sizes)
        r["grid_parallel_speedup"] = measure_grid(sizes)
        r["projection_frontier"] = project_frontier(r["grid_parallel_speedup"])
        records = stage_records()
        r["growth"] = {
            "eval_scaling": measure_scaling(sizes),
            "dvc_noop": measure_dvc_noop(sizes.quick),
            "stage_records": records,
            "peak_rss": measure_peak_rss(sizes),
            "projection_table1": project_table1(records),
        }
    except BaseException:
        # Whatever was measured before the failure is kept, beside (never instead of) the results.
        partial = out_dir / BENCHMARK_PARTIAL_JSON
        partial.write_text(json.dumps(r, indent=2) + "\n")
        log(f"failed; what was measured is in {partial}")
        raise
    r["machine"]["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    r["bench_wall_s"] = time.perf_counter() - t0
    r["targets"] = [{"figure": f, "measured": v, "target": t, "verdict": d} for f, v, t, d in headline(r)]
    (out_dir / BENCHMARK_JSON).write_text(json.dumps(r, indent=2) + "\n")
    (out_dir / BENCHMARK_MD).write_text(markdown(r))
    log(f"wrote {out_dir}/{BENCHMARK_JSON} and {BENCHMARK_MD} in {r['bench_wall_s']:.0f} s")
    print("\n".join(markdown(r).split("\n## ")[0].splitlines()[2:]))


if __name__ == "__main__":
    main()
