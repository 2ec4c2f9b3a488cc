"""Side run: Ant's warm-started Optimal Attack trained with a termination penalty.

PPO trains on −r − P·[the episode terminated] (truncations at the time limit are not penalized);
selection still scores the victim's plain return. The evaluation episodes are not
run (the record of the scan is printed instead), so that adopting a setting from here is not
informed by them. Run from the repo root:

    python experiments/adversary_ant_termination_penalty/penalty_run.py P TIMESTEPS OUT_DIR
"""

import sys

import numpy as np

import ssmdp.adversary_training as at
from ssmdp.config import load_params
from ssmdp.mdp import SAMDP

penalty, timesteps, out_dir = float(sys.argv[1]), int(sys.argv[2]), sys.argv[3]


class PenalizedSAMDP(SAMDP):
    def step_wait(self):
        obs, reward, done, infos = super().step_wait()
        terminated = np.array([d and not i.get("TimeLimit.truncated", False) for d, i in zip(done, infos)])
        return obs, (reward - penalty * terminated).astype(np.float32), done, infos


at.SAMDP = PenalizedSAMDP
at.evaluate_adversary = lambda task, params, victim, out_dir, record: record
params = load_params("params.yaml")
adv = params.adversary.model_copy(
    update={
        "scan": {"Ant-v5": [{"learning_rate": 1.0e-3}]},
        "timesteps": {**params.adversary.timesteps, "Ant-v5": timesteps},
    }
)
params = params.model_copy(update={"adversary": adv})
m = at.train_adversary("Ant-v5", params, "data/Ant-v5/victim", out_dir)
print(m)
