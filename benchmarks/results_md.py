"""The report: results.md from a results dict (the headline table of figures against their targets,
then one section a figure), ``verdict`` and ``headline`` (also the ``targets`` of results.json)."""

from __future__ import annotations

from settings import ONE_TASK, TARGETS

from ssmdp.layout import METRICS_FILE


def verdict(key: str, value: float | None) -> str:
    """ "met", or by what factor the figure falls short of its target."""
    if value is None:
        return "not measured"
    op, target = TARGETS[key]
    if {">=": value >= target, "<": value < target, "<=": value <= target}[op]:
        return "met"
    return f"short ×{target / value if op == '>=' else value / target:.2f}"


def headline(r: dict) -> list[list[str]]:
    """(figure, measured, target, verdict) rows: every figure with a target."""
    rows = []
    for task, v in r["eval_vs_raw"].items():
        ratio = v["attacked"]["ratio"]
        rows.append(
            [f"eval_vs_raw, attacked, {task}", f"{ratio:.2f}", "≥ 0.9", verdict("eval_vs_raw", ratio)]
        )
    for task, v in r["eval_2core_vs_1core"].items():
        if task != "cold_s":
            ratio = v["ratio"]
            rows.append(
                [
                    f"eval_2core_vs_1core, {task}",
                    f"{ratio:.2f}",
                    "≥ 1.6",
                    verdict("eval_2core_vs_1core", ratio),
                ]
            )
    tr = r["train_vs_sb3_default"]
    rows.append([f"train_vs_sb3_default, {tr['task']}", f"{tr['ratio']:.2f}", "≥ 4",
                 verdict("train_vs_sb3_default", tr["ratio"])])  # fmt: skip
    gr = r["grid_parallel_speedup"]
    rows.append([f"grid_parallel_speedup, {gr['workers']} workers (with Ray's start)",
                 f"{gr['speedup']:.2f} ({gr['speedup_incl_ray_start']:.2f})", "≥ 1.8",
                 verdict("grid_parallel_speedup", gr["speedup"])])  # fmt: skip
    dvc = r["growth"]["dvc_noop"]
    stale = "" if dvc["up_to_date"] else f" (`{dvc['command']}`: the commit is not up to date)"
    measured = f"{dvc['wall_s']:.1f} s{stale}"
    rows.append(["no-op dvc repro, fresh clone", measured, "< 10 s",
                 verdict("dvc_noop_seconds", dvc["wall_s"] if dvc["up_to_date"] else None)])  # fmt: skip
    rss = [v["peak_rss_mb"] for v in r["growth"]["peak_rss"].values() if v.get("returncode") == 0]
    if rss:
        rows.append(
            [
                "peak RSS, largest stage kind",
                f"{max(rss):,.0f} MB",
                "< 2 GB",
                verdict("peak_rss_mb", max(rss)),
            ]
        )
    t1 = r["growth"]["projection_table1"]
    for name, key in (
        ("2 lanes", "two_lanes_h"),
        ("one stage at a time, as dvc runs it", "one_stage_at_a_time_h"),
    ):
        rows.append([f"dvc repro --force, Table 1 chain, {name}", f"{t1[key]:.2f} h", "≤ 2 h",
                     verdict("table1_chain_hours_2_cores", t1[key])])  # fmt: skip
    return rows


def table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows])


def md_header(r: dict) -> str:
    m = r["machine"]
    quick = " **--quick: tiny sizes; the figures mean nothing.**" if r["sizes"]["quick"] else ""
    return (
        f"Measured by `make bench` on {m['cores']} cores ({m['cpu']}), commit `{m['commit']}`, {m['date']}; "
        f"load average {m['load_average_start']} at the start, {m['load_average_end']} at the end; "
        f"repeats {r['sizes']['repeats']}, interleaved, medians; torch threads {m['torch_threads']}.{quick}"
    )


def section(title: str, prose: str, body: str) -> str:
    """A results.md section: its heading, a paragraph saying how it was measured, then its table."""
    return "\n".join([title, "", prose, "", body])


def md_eval(r: dict) -> str:
    raw, ev = r["raw_env_steps_per_s"], r["eval_vs_raw"]
    rows = []
    for task, e in ev.items():
        c, a = e["clean"], e["attacked"]
        rows.append([
            task,
            f"{raw[task]['mj_step_as_env_steps_per_s']:,.0f}",
            f"{raw[task]['vector_env_steps_per_s']:,.0f}",
            f"{c['env_steps_per_s']:,.0f} ({c['ratio']:.2f})",
            f"{a['env_steps_per_s']:,.0f} ({a['ratio']:.2f})",
            f"{a['mean_length']:.0f}",
            f"{a['slot_use']:.2f}",
            f"{e['make_rollout_envs_s']:.2f}",
        ])  # fmt: skip
    header = ["task", "mj_step (as env steps)", "raw vector env", "clean loop", "attacked loop",
              "attacked mean length", "slot use", "make envs s"]  # fmt: skip
    return section(
        f"## The evaluation loop against raw stepping ({r['sizes']['episodes']} episodes, one slot each)",
        "Env steps/s counted as the sum of episode lengths; in brackets, over the raw vector env (random "
        "actions). `mj_step`: MuJoCo alone, divided by the frame skip. Slot use: Σ lengths / (slots × "
        "longest episode), the share of the batched policy inference that counts (a slot whose episode "
        "ended is not stepped, but the policies still see the whole batch until the longest ends). The "
        "rollout's timing includes making and closing its envs (last column).",
        table(header, rows),
    )


def md_2core(r: dict) -> str:
    two = r["eval_2core_vs_1core"]
    rows = [
        [t, f"{v['wall_1_process_s']:.2f}", f"{v['wall_2_processes_s']:.2f}", f"{v['ratio']:.2f}",
         f"{v['identical_to_halves_in_1_process']}/{v['episodes']}", f"{v['same_lengths']}/{v['episodes']}",
         f"{v['returns_within_1e-6']}/{v['episodes']}", f"{v['max_abs_return_diff']:.3g}",
         f"{v['mean_return_1_process']:.1f} / {v['mean_return_2_processes']:.1f}"]
        for t, v in two.items()
        if t != "cold_s"
    ]  # fmt: skip
    header = ["task", "1 process s", "2 processes s", "ratio", "returns = same halves in 1 process",
              "lengths = 1 process", "returns within 1e-6 of 1 process", "max abs return diff",
              "mean return 1 / 2 processes"]  # fmt: skip
    cold = two["cold_s"]
    return section(
        "## One evaluation on 2 cores (attacked; 2 forked processes, half of the seeds each)",
        "Workers started and artefacts loaded before the timing; with the pool started inside it, "
        f"{cold['task']} took {cold['wall_2_processes_incl_start_s']:.1f} s. The 2-process returns are "
        "compared with the same two halves run in 1 process (the same batch layout: identical if the "
        "split is right) and with the one-process run (another layout: equal only up to float summation "
        "order, which MuJoCo amplifies over an episode; see ssmdp.rollout).",
        table(header, rows),
    )


def md_train(r: dict) -> str:
    tr = r["train_vs_sb3_default"]
    rows = [
        [name, tr[key]["settings"], f"{tr[key]['env_steps_per_s']:,.0f}"]
        for name, key in (("pipeline (victim.ppo)", "pipeline"), ("SB3 default", "sb3_default"))
    ]
    return "\n".join([
        f"## Training throughput ({tr['task']}, {tr['steps']:,} env steps each)",
        "",
        table(["PPO", "settings", "env steps/s"], rows),
        "",
        f"Ratio {tr['ratio']:.2f}; {tr['note']}.",
    ])  # fmt: skip


def md_grid(r: dict) -> str:
    gr, fp = r["grid_parallel_speedup"], r["projection_frontier"]
    pr = gr["per_run"]
    workers = ", ".join(f"{h:.2f} h on {n} Ray workers" for n, h in fp["ray_workers_h"].items())
    rows = [
        [t, v["runs"], f"{v['steps_per_run']:,}", f"{v['scale']:.2f}", f"{v['run_s']:.0f}"]
        for t, v in fp["tasks"].items()
    ]
    return "\n".join([
        f"## Gate grid on Ray ({gr['task']}, {gr['grid']})",
        "",
        f"Sequential {gr['sequential_s']:.1f} s; Ray with {gr['workers']} workers {gr['ray_s']:.1f} s "
        f"({gr['ray_incl_start_s']:.1f} s with Ray's start and stop): speedup {gr['speedup']:.2f} "
        f"({gr['speedup_incl_ray_start']:.2f}). Ray's returns equal the sequential ones within "
        f"{gr['ray_equals_sequential_max_abs_return_diff']:.3g}.",
        "",
        f"Per run {pr['wall_s']:.1f} s = {pr['fixed_s']:.1f} s fixed (loading, set-up, final evaluation) + "
        f"{pr['selection_checks']} selection checks of ≈ {pr['selection_check_s']:.1f} s + training at "
        f"**{pr['train_s_per_100k_steps']:.1f} s per 100 k gate steps** "
        f"({pr['whole_run_s_per_100k_steps']:.1f} s per 100 k steps for the whole run at this size).",
        "",
        f"Projected, the paper-scale frontier grid of params.yaml ({fp['runs']} runs): "
        f"{fp['sequential_h']:.2f} h in sequence, {fp['this_machine_h']:.2f} h on this machine's "
        f"{fp['this_machine_cores']} cores (at the measured speedup), {workers}. Assumes {fp['assumes']}.",
        "",
        table(["task", "runs", "steps per run", f"cost scale vs {ONE_TASK}", "projected s per run"], rows),
    ])  # fmt: skip


def md_growth(r: dict) -> str:
    g, fp = r["growth"], r["projection_frontier"]
    sc, dvc, t1 = g["eval_scaling"], g["dvc_noop"], g["projection_table1"]
    scaling = "; ".join(
        f"{n} episodes {v['wall_s']:.2f} s ({v['env_steps_per_s']:,.0f} env steps/s)"
        for n, v in sc["episodes"].items()
    )
    records = [
        [x["stage"], f"{x['notebook_s']:,.0f}" if x["notebook_s"] is not None else "—",
         ", ".join(f"{k} {v:,.0f}" for k, v in x["metrics"].items()) or "—",
         "—" if x["overlapping_stages"] is None else x["overlapping_stages"]]
        for x in g["stage_records"]
    ]  # fmt: skip
    rss = [
        [k, f"{v['peak_rss_mb']:,.0f}" if "peak_rss_mb" in v else "—",
         f"{v['wall_s']:.0f}" if "wall_s" in v else "—", v.get("skipped") or v.get("error") or ""]
        for k, v in g["peak_rss"].items()
    ]  # fmt: skip
    chains = ", ".join(f"{t} {h:.2f} h" for t, h in t1["chains_h"].items())
    missing = f"; no record of {', '.join(t1['missing_records'])}" if t1["missing_records"] else ""
    workers = ", ".join(f"{h:.2f} h on {n} Ray workers" for n, h in fp["ray_workers_h"].items())
    return "\n".join([
        "## How cost grows",
        "",
        f"Attacked evaluation, {sc['task']}, n_envs = episodes: {scaling}.",
        "",
        f"No-op dvc repro on a fresh clone of the commit: `{dvc['command']}` took {dvc['wall_s']:.1f} s and "
        f"printed: {dvc['printed']}",
        "",
        "Stage wall times as recorded by the stage (papermill's duration of the executed notebook; the "
        "timing keys of its metrics.json), and how many other recorded stages ran at the same time. "
        "Whether other jobs shared the cores is recorded nowhere: these are not idle-machine figures.",
        "",
        table(["stage", "notebook s", METRICS_FILE, "overlapping stages"], records),
        "",
        f"Peak RSS of each stage kind ({ONE_TASK}): a short version of the stage's core function in a "
        "process of its own (PPO stages cut to a few thousand steps, Robust Sarsa to 500 iterations on "
        "its full data, tentative and evaluate at full size; nothing they hold grows with training "
        "length). A frontier run is what one Ray worker runs; Ray's own processes are not counted.",
        "",
        table(["stage kind", "peak RSS MB", "wall s", "note"], rss),
        "",
        f"`dvc repro --force`, projected from the recorded stage times: Table 1's chain (victim … evaluate "
        f"per task, then the report) {t1['one_stage_at_a_time_h']:.2f} h one stage at a time (as dvc runs "
        f"it), {t1['two_lanes_h']:.2f} h as 2 lanes of per-task chains; per task {chains}{missing}. The "
        f"frontier grid on top: {fp['this_machine_h']:.2f} h on this machine, {workers}.",
    ])  # fmt: skip


def markdown(r: dict) -> str:
    parts = [
        "# Benchmarks",
        md_header(r),
        table(["figure", "measured", "target", ""], headline(r)),
        md_eval(r),
        md_2core(r),
        md_train(r),
        md_grid(r),
        md_growth(r),
    ]
    return "\n\n".join(parts) + "\n"
