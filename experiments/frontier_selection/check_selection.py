"""One frontier gate's return on a given block of episodes, through the evaluation's own rollout.

python experiments/frontier_selection/check_selection.py <data/<task> dir> <run> <seed base> <episodes>
"""

import sys
from pathlib import Path

import torch

from ssmdp.attacks import OptimalAttack
from ssmdp.config import load_params
from ssmdp.gates import LearnedGate
from ssmdp.layout import TaskDirs
from ssmdp.rollout import rollout
from ssmdp.seeds import episode_seeds
from ssmdp.victim import Victim

data, run, base, n = Path(sys.argv[1]), sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
task = data.name
params = load_params("params.yaml")
torch.set_num_threads(params.torch_threads)
dirs = TaskDirs(data)
victim = Victim.load(dirs.victim, task)
adversary = OptimalAttack.load(dirs.adversary, params.epsilon[task], victim)
gate = LearnedGate.load(dirs.frontier / "gates" / run, victim, params.gate.show_delta, adversary)
res = rollout(
    victim, task, episode_seeds(base, n), adversary=adversary, gate=gate, n_envs=params.rollout_envs
)
s = res.summary()
print(
    f"{task} {run} episodes {base}..{base + n - 1}: return {s['mean']:.1f} ± {s['std']:.1f} "
    f"@ rate {s['attack_rate']:.3f}; episodes above 2,000: {int((res.returns > 2000).sum())}"
)
