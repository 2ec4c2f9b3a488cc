"""The peak-RSS children: the short version of each stage kind's core function that
``python benchmarks/bench.py --stage-child KIND`` runs, printing its own peak RSS last."""

from __future__ import annotations

import shutil
from pathlib import Path

from common import paper_params, with_updates
from settings import DATA, FULL, HWM_MARK, ONE_TASK, REPO, SCRATCH

from ssmdp import layout


def vm_hwm_kb() -> int:
    """This process's peak resident set size (kB), from /proc/self/status."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    raise RuntimeError("no VmHWM in /proc/self/status")


def stage_params(kind: str, quick: bool):
    """The settings of a stage kind's short version. Full mode: paper settings with PPO training cut
    to ``FULL.stage_steps`` steps and Robust Sarsa to 500 iterations (its data at full size),
    tentative and evaluate at full size; --quick: the demo's tiny settings."""
    import yaml

    from ssmdp.config import parse_params
    from ssmdp.demo import tiny_params

    t, n, p = ONE_TASK, FULL.stage_steps, paper_params()
    if quick:
        return parse_params(tiny_params(yaml.safe_load((REPO / layout.PARAMS_FILE).read_text()), t))
    short = {
        "victim": {f"victim.timesteps.{t}": n, "victim.eval_every": n},
        "adversary": {
            f"adversary.timesteps.{t}": n,
            "adversary.eval_every": n,
            f"adversary.scan.{t}": p.adversary.scan[t][:1],
        },
        "sarsa": {"sarsa.iterations": 500, "sarsa.diagnostic.states": 20},
        "gate": {f"gate.timesteps.{t}": n, "gate.eval_every": n},
        "frontier_run": {f"gate.frontier.timesteps.{t}": n, "gate.eval_every": n},
    }
    return with_updates(p, short.get(kind, {}))


def stage_child(kind: str, quick: bool) -> None:
    """One stage kind's core function on :func:`stage_params` (ONE_TASK), outputs under SCRATCH; prints
    its peak RSS last."""
    import torch

    t, p = ONE_TASK, stage_params(kind, quick)
    torch.set_num_threads(p.torch_threads)
    out = SCRATCH / "stage-out" / kind
    shutil.rmtree(out, ignore_errors=True)
    data = DATA / t
    dirs = layout.TaskDirs(data)
    if kind == "victim":
        from ssmdp.victim_training import train_victim

        train_victim(t, p, out)
    elif kind == "adversary":
        from ssmdp.adversary_training import train_adversary

        train_adversary(t, p, dirs.victim, out)
    elif kind == "sarsa":
        from ssmdp.sarsa_training import train_sarsa

        train_sarsa(t, p, dirs.victim, dirs.adversary, out)
    elif kind == "tentative":
        from ssmdp.tentative import search_beta

        search_beta(t, p, data, out)
    elif kind == "gate":
        from ssmdp.gate_training import train_gate

        train_gate(t, p, dirs.victim, dirs.adversary, out)
    elif kind == "frontier_run":
        from ssmdp.frontier import FrontierRun, train_and_evaluate

        f = p.gate.frontier
        train_and_evaluate(t, p, str(data), FrontierRun(f.attack_costs[t][0], f.train_seeds[0]), str(out))
    elif kind == "evaluate":
        from ssmdp.evaluate import evaluate_task

        evaluate_task(t, p, data, out)
    elif kind == "report":
        from ssmdp.report import write_report

        write_report(p, DATA, out, REPO / layout.REFERENCES / layout.PAPER_TABLE1_FILE)
    print(f"{HWM_MARK} {vm_hwm_kb()}", flush=True)
