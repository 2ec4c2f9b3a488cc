"""One frontier run (ssmdp.frontier.train_and_evaluate) with the params' frontier settings.

    python one_run.py <task> <data dir> <attack cost> <seed> <out dir>
"""

import json
import sys
from pathlib import Path

import numpy as np

from ssmdp.config import load_params
from ssmdp.frontier import FrontierRun, train_and_evaluate

task, data, cost, seed, out = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
params = load_params("params.yaml")
result = train_and_evaluate(task, params, data, FrontierRun(cost, seed), out)
print(
    json.dumps(
        {
            "task": task,
            "start": params.gate.frontier.start,
            "attack_cost": cost,
            "seed": seed,
            "return": float(np.mean(result["returns"])),
            "attack_rate": float(np.mean(result["attack_rates"])),
            "best_timesteps": result["best_timesteps"],
            "selection_return": result["selection_return"],
            "selection_attack_rate": json.loads((Path(out) / "metrics.json").read_text())["selection"]["attack_rate"],
        }
    ),
    flush=True,
)
