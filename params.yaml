# Paper-scale settings of the ssmdp pipeline. Validated by ssmdp.config before any stage starts work;
# `dvc repro` reruns exactly the stages whose keys below (or code) changed.

# The MuJoCo tasks (gymnasium v5) the pipeline runs over.
tasks: [Hopper-v5, HalfCheetah-v5, Walker2d-v5, Ant-v5]
# The tasks the timing-attack stages (sarsa, tentative, gate, evaluate) and the report run for: a
# subset of `tasks`, so the frame attacks can be run for some tasks while others still train.
frame_attack_tasks: [Hopper-v5, HalfCheetah-v5, Walker2d-v5, Ant-v5]

# L-inf attack budget on the victim-normalized observation, as in Zhang et al.'s released models.
epsilon:
  Hopper-v5: 0.075
  HalfCheetah-v5: 0.15
  Walker2d-v5: 0.05
  Ant-v5: 0.15

# Where each task's victim and Optimal Attack come from: `train` (stages victim and adversary train
# them) or {atla: <path to a released attack-ppo-*.model>} (those stages import the victim embedded
# in that file and its adversary instead; see README, "The paper's own victims").
source:
  Hopper-v5: train
  HalfCheetah-v5: train
  Walker2d-v5: train
  Ant-v5: train

# Episode seeds are base, base+1, ...; each purpose has its own base, 100,000 apart, so no
# episode is used for two purposes (selection is never done on evaluation episodes).
seeds:
  train: 0
  victim_selection: 100000
  adversary_selection: 200000
  sarsa: 300000
  search: 400000
  gate_selection: 500000
  distill: 600000
  evaluation: 900000

# Parallel episodes in every evaluation rollout (one batched forward pass per step).
rollout_envs: 16

# torch CPU threads per stage. Float results differ slightly between thread counts; 1 keeps runs
# reproducible and lets two stages share a 2-core machine.
torch_threads: 1

victim:
  ppo:
    n_envs: 16
    n_steps: 256
    batch_size: 512
    n_epochs: 10
    learning_rate: 3.0e-4
    anneal_lr: true
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    log_std_init: 0.0
    net_arch: [64, 64]
    activation: tanh
  # Per task, the PPO keys that differ from `ppo` above ({} = none). HalfCheetah with the shared
  # settings plateaued near 5,000 in 2 M steps; lower action noise and a wider network are the
  # usual remedy for PPO there.
  overrides:
    Hopper-v5: {}
    HalfCheetah-v5: {log_std_init: -1.0, net_arch: [256, 256]}
    Walker2d-v5: {}
    Ant-v5: {}
  clip_obs: 10.0            # VecNormalize clip, observations and rewards
  eval_every: 200000        # env steps between selection evaluations
  selection_episodes: 10    # seeds.victim_selection episodes per selection evaluation
  final_episodes: 50        # seeds.evaluation episodes for the reported natural return
  timesteps:
    Hopper-v5: 2000000
    HalfCheetah-v5: 3000000
    Walker2d-v5: 3000000
    Ant-v5: 6000000

# The Optimal Attack h (Zhang et al. 2021): PPO in the SA-MDP against the frozen victim. Each
# entry of `scan` overrides some `ppo` keys; every run keeps its best checkpoint on the
# seeds.adversary_selection episodes, and the run that hurts the victim most there is kept.
adversary:
  ppo:
    n_envs: 16
    n_steps: 256
    batch_size: 512
    n_epochs: 10
    learning_rate: 3.0e-4
    anneal_lr: true
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    log_std_init: 0.0
    net_arch: [64, 64]
    activation: tanh
  # Per task: session 1 ran {3e-4, 1e-3} x 1 M steps everywhere; 1e-3 won on Hopper, HalfCheetah
  # and Ant, 3e-4 on Walker2d, and the Walker2d and Ant curves were still falling at 1 M. So the
  # scans moved towards the winners and the runs got longer (Zhang et al.: ~1 M, Ant ~5 M).
  scan:
    Hopper-v5: [{learning_rate: 3.0e-4}, {learning_rate: 1.0e-3}]
    HalfCheetah-v5: [{learning_rate: 1.0e-3}, {learning_rate: 3.0e-3}]
    Walker2d-v5: [{learning_rate: 3.0e-4}, {learning_rate: 5.0e-4}]
    Ant-v5: [{learning_rate: 1.0e-3}, {learning_rate: 2.0e-3}]
  # Per task, whether every scan run starts from a greedy gradient attack distilled into h's policy
  # (ssmdp.warm_start) instead of from scratch. Ant's runs from scratch reached only 369 / 506 on
  # selection in 2.5 M steps (476 on the evaluation episodes), while the greedy attack alone ends
  # the ant's episodes within ~100 steps (return ~130); PPO then improves on the distilled start.
  warm_start:
    Hopper-v5: false
    HalfCheetah-v5: false
    Walker2d-v5: false
    Ant-v5: true
  distill:
    pgd_steps: 10           # the teacher: sign-gradient ascent on the victim's control effort
    rounds: 4               # DAgger: round 0 on the teacher's episodes, then on the student's
    episodes: 48            # seeds.distill episodes per round
    iterations: 4000        # Adam steps per round, on all the states gathered so far
    learning_rate: 1.0e-3
    batch_size: 256
  eval_every: 100000
  selection_episodes: 10
  final_episodes: 50
  timesteps:                # per scan run
    Hopper-v5: 1000000
    HalfCheetah-v5: 2000000
    Walker2d-v5: 2000000
    Ant-v5: 2500000

# Robust Sarsa (Zhang et al. 2020): Q'(x, a) of the victim, the Tentative Frame Attack's critic.
# Fitted on the victim's own unattacked transitions (seeds.sarsa episodes) with the Sarsa target
# r + gamma * Q'_target(x', pi(x')) * (1 - terminal), plus weight * the IBP bound of the largest
# squared change of Q' over an L-inf ball of `radius` around the action (actions live in [-1, 1]);
# the radius ramps up linearly from 0 over the first `ramp_fraction` of the iterations.
sarsa:
  hidden: [128, 128]        # ReLU MLP on concat(x, a)
  learning_rate: 1.0e-3     # Adam; targets are scaled to order 1 (Q / (mean|r| / (1 - gamma)))
  batch_size: 512
  iterations: 60000         # gradient steps (~5 minutes of one CPU core); at 20,000 HalfCheetah's Q'
                            # was far from converged (held-out Pearson 0.21, now 0.96)
  gamma: 0.99
  target_update: 20         # steps between hard copies into the target net; each copy is ~one Bellman
                            # backup, and gamma^(iterations / target_update) must be ~0 (200 left Q 1/3 low)
  radius: 0.05              # final L-inf radius around the action
  ramp_fraction: 0.5
  weight: 0.1               # lambda of the robustness regularizer (0 = plain Sarsa)
  train_episodes: 50        # seeds.sarsa, seeds.sarsa + 1, ... : the episodes Q' is fitted on
  heldout_episodes: 10      # the next episodes: Q' checked against their measured returns-to-go

# Tentative Frame Attack: attack when t(x) = Q'(x, pi(x)) - Q'(x, pi(x + delta)) > beta. The grid
# is quantiles of t on clean seeds.search episodes (plus -inf = every step and +inf = never);
# beta* is chosen on those search episodes by `rule`: fewest_attacks_within picks the fewest
# attacked steps among the betas whose return is within `tolerance` x (clean - OA) of OA's.
tentative:
  quantiles: [0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98]
  # As many as the evaluation has, as for the gate's selection: on 10 episodes Ant's β* (0.73 of
  # the steps, 301 against OA's 187 there) gave 632 on the evaluation episodes.
  episodes: 50
  rule: fewest_attacks_within
  tolerance: 0.05

# Optimal Frame Attack: a PPO gate in the SS-MDP (reward -r - attack_cost * g), started at
# P(attack) = init_attack_prob (close to the Optimal Attack) and kept at its best on
# seeds.gate_selection episodes (the untrained start included).
gate:
  ppo:
    n_envs: 16
    n_steps: 256
    batch_size: 512
    n_epochs: 10
    learning_rate: 3.0e-4
    anneal_lr: true
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    log_std_init: 0.0       # unused by a Discrete(2) policy; kept so every PPO block reads alike
    net_arch: [64, 64]
    activation: tanh
  attack_cost: 0.0
  show_delta: false
  # The deterministic gate still always attacks at the start for any value > 0.5; lower values
  # only explore more. On Hopper, 0.95 never left "always attack" in 500 k steps; 0.7 did
  # (results/experiments/gate_hopper/).
  init_attack_prob: 0.7
  eval_every: 100000
  # As many as the evaluation has: gated returns can be bimodal (on Walker2d, a rare skipped step
  # lets the walker recover, ~+4,300), and 10 episodes hide a 2 % recovery rate (session 2's
  # Walker2d gate: 543 on 10 selection episodes, 635 on the evaluation's 50).
  selection_episodes: 50
  # With the learning rate annealed over 2 M steps, Ant's gate reached 137 on its selection episodes
  # by 0.9 M steps and Walker2d's 541 by 1.3 M (at the start, i.e. OA: 187 and 555; at best in the
  # 500 k-step runs: 163 and 544). Tried in session 4 after the 50-episode evaluation had shown
  # Walker2d's 500 k-step gate 2.7 above OA (results/experiments/gate_long/). Then, by the same
  # rule (2 M where its best on selection beats the 500 k-step run's): Hopper 711 (was 779);
  # HalfCheetah −181 did not beat −192, so it stays at 500 k.
  timesteps:
    Hopper-v5: 2000000
    HalfCheetah-v5: 500000
    Walker2d-v5: 2000000
    Ant-v5: 2000000

# The final evaluation: every method on the same seeds.evaluation episodes.
evaluate:
  episodes: 50

# The look of Table 1 / Fig. 2 (changing it reruns only the report).
report:
  dpi: 150
