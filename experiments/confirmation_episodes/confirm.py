"""Every method of Table 1 on 200 further episodes (seeds 700,000–700,199, used by no stage), with
the committed artefacts: is each comparison of the 50-episode evaluation more than noise?
Run from the repo root (writes OUT/<task>/episodes.csv and OUT/<task>/summary.json, OUT relative
to this file's folder):

    python experiments/confirmation_episodes/confirm.py TASK OUT
"""

import sys
from pathlib import Path

from ssmdp.config import load_params
from ssmdp.evaluate import evaluate_task

task, out = sys.argv[1], sys.argv[2]
params = load_params("params.yaml")
params = params.model_copy(
    update={
        "seeds": params.seeds.model_copy(update={"evaluation": 700_000}),
        "evaluate": params.evaluate.model_copy(update={"episodes": 200}),
    }
)
evaluate_task(task, params, Path("data") / task, Path(__file__).parent / out / task)
