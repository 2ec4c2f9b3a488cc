"""Side run: Ant's warm-started Optimal Attack trained where the ant never becomes unhealthy.

PPO trains in Ant-v5 with healthy_z_range = (−inf, inf): no episode terminates (each runs to the
1,000-step limit) and every step pays the +1 healthy reward, so ending an episode early gains the
adversary nothing and only the per-step 1 + forward velocity − control cost is left to drive down.
Selection still scores the victim's plain return in the real Ant-v5 (which terminates when the
torso leaves [0.2, 1.0]) on the 10 seeds.adversary_selection episodes. The evaluation episodes are
not run. Run from the repo root:

    python experiments/adversary_ant_no_termination/no_termination_run.py TIMESTEPS OUT_DIR
"""

import functools
import sys

import numpy as np

import ssmdp.adversary_training as at
from ssmdp.config import load_params

timesteps, out_dir = int(sys.argv[1]), sys.argv[2]
at.make_vec_env = functools.partial(at.make_vec_env, env_kwargs={"healthy_z_range": (-np.inf, np.inf)})
at.evaluate_adversary = lambda task, params, victim, out_dir, record: record
params = load_params("params.yaml")
adv = params.adversary.model_copy(
    update={
        "scan": {"Ant-v5": [{"learning_rate": 1.0e-3}]},
        "timesteps": {**params.adversary.timesteps, "Ant-v5": timesteps},
    }
)
print(at.train_adversary("Ant-v5", params.model_copy(update={"adversary": adv}), "data/Ant-v5/victim", out_dir))
