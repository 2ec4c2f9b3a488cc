# Paper-scale settings of the ssmdp pipeline. Validated by ssmdp.config before any stage starts work;
# `dvc repro` reruns exactly the stages whose keys below (or code) changed.

# The MuJoCo tasks (gymnasium v5) the pipeline runs over.
tasks: [Hopper-v5, HalfCheetah-v5, Walker2d-v5, Ant-v5]
# The tasks the timing-attack stages (sarsa, tentative, gate, frontier, evaluate) and the report
# run for: a subset of `tasks`.
frame_attack_tasks: [Hopper-v5, HalfCheetah-v5, Walker2d-v5, Ant-v5]

# Per task, the L-inf bound epsilon of the perturbation of the normalized observation x (units of x),
# as in Zhang et al.'s released models.
epsilon:
  Hopper-v5: 0.075
  HalfCheetah-v5: 0.15
  Walker2d-v5: 0.05
  Ant-v5: 0.15

# Where each task's victim and Optimal Attack come from: `train` (stages victim and adversary train
# them) or {atla: <path to a released attack-ppo-*.model>} (those stages import the victim embedded
# in that file and its adversary instead; see docs/paper_victims.md).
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
  confirmation: 700000      # episodes read by experiments/confirmation_episodes; kept so no purpose reuses them
  timing_control: 800000    # seeds of the random-timing gates' RNGs (not episodes)
  evaluation: 900000
  sarsa_diagnostic: 1000000 # episodes on which the timing signal of Q' is measured
  sarsa_branches: 1100000   # episodes read by experiments/sarsa_paired_branches; kept so no purpose reuses them
  clone: 1200000            # episodes of the TFA attacking that rate gates are cloned on
  holdout: 1300000          # the hold-out: read once, by the confirm stage alone

# Parallel episodes in every evaluation rollout (one batched forward pass per step).
rollout_envs: 16

# torch CPU threads per stage (threads). Float results differ slightly between thread counts, so
# runs are bit-identical only at the same value.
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
  # Per task, the PPO keys that differ from `ppo` above ({} = none; why HalfCheetah's differ:
  # docs/results.md).
  overrides:
    Hopper-v5: {}
    HalfCheetah-v5: {log_std_init: -1.0, net_arch: [256, 256]}
    Walker2d-v5: {}
    Ant-v5: {}
  clip_obs: 10.0            # VecNormalize clip of observations and rewards (normalized units)
  eval_every: 200000        # env steps between selection evaluations
  selection_episodes: 10    # seeds.victim_selection episodes per selection evaluation
  final_episodes: 50        # seeds.evaluation episodes for the reported natural return
  # Per task, env steps of training.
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
  # Per task, the scan: one run per entry, each entry the `ppo` keys it overrides (how the learning
  # rates were chosen: docs/results.md).
  scan:
    Hopper-v5: [{learning_rate: 3.0e-4}, {learning_rate: 1.0e-3}]
    HalfCheetah-v5: [{learning_rate: 1.0e-3}, {learning_rate: 3.0e-3}]
    Walker2d-v5: [{learning_rate: 3.0e-4}, {learning_rate: 5.0e-4}]
    Ant-v5: [{learning_rate: 1.0e-3}, {learning_rate: 2.0e-3}]
  # Per task, whether every scan run starts from a greedy gradient attack distilled into h's policy
  # (ssmdp.warm_start, settings in `distill`) instead of from scratch (why Ant's do:
  # docs/ant_attack.md).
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
  # Per task, keyword arguments of gymnasium.make for the env h trains in (e.g. Ant-v5's
  # healthy_z_range); selection and evaluation use the task as registered.
  env_kwargs:
    Hopper-v5: {}
    HalfCheetah-v5: {}
    Walker2d-v5: {}
    Ant-v5: {}
  # Per task, reward units taken from h's training reward on a step whose episode terminates (a
  # fall; not the time limit). 0: the SA-MDP as defined.
  termination_penalty:
    Hopper-v5: 0.0
    HalfCheetah-v5: 0.0
    Walker2d-v5: 0.0
    Ant-v5: 0.0
  # Env steps between selection evaluations; seeds.adversary_selection episodes per selection
  # evaluation; seeds.evaluation episodes of the reported returns.
  eval_every: 100000
  selection_episodes: 10
  final_episodes: 50
  timesteps:                # per task, env steps of each scan run
    Hopper-v5: 1000000
    HalfCheetah-v5: 2000000
    Walker2d-v5: 2000000
    Ant-v5: 2500000

# Robust Sarsa (Zhang et al. 2020): Q'(x, a) of the victim, the Tentative Frame Attack's critic.
# Fitted on seeds.sarsa episodes of the clean victim, of its stochastic policy and of random-timing
# attacks by h (docs/design.md, "Behaviour data of Q′"), with the Sarsa target
# r + gamma * Q'_target(x', pi(x')) * (1 - terminal), plus weight * the IBP bound of the largest
# squared change of Q' over an L-inf ball of `radius` around the action (actions live in [-1, 1]);
# the radius ramps up linearly from 0 over the first `ramp_fraction` of the iterations.
sarsa:
  hidden: [128, 128]        # ReLU MLP on concat(x, a)
  learning_rate: 1.0e-3     # Adam; targets are scaled to order 1 (Q / (mean|r| / (1 - gamma)))
  batch_size: 512
  iterations: 60000         # gradient steps (why 60,000: experiments/sarsa_halfcheetah/)
  gamma: 0.99
  target_update: 20         # gradient steps between hard copies into the target net; each copy is ~one
                            # Bellman backup, so gamma^(iterations / target_update) must be ~0
  radius: 0.05              # final L-inf radius around the action (action units; actions in [-1, 1])
  ramp_fraction: 0.5
  weight: 0.1               # lambda of the robustness regularizer (0 = plain Sarsa)
  train_episodes: 50        # seeds.sarsa, seeds.sarsa + 1, ...: the clean victim's episodes Q' is fitted on
  stochastic_episodes: 50   # seeds.sarsa episodes where the victim samples from its Gaussian policy
  attack_rates: [0.1, 0.3, 0.5, 0.7, 0.9]  # P(attack) per step of random-timing attacks by h (episodes)
  attacked_episodes: 20     # seeds.sarsa episodes per attack rate
  heldout_episodes: 10      # the next episodes: Q' checked against their measured returns-to-go
  diagnostic:               # the timing signal of Q' against simulated one-step deviations
    states: 200             # states visited under the Optimal Attack at which it is measured (states)
    episodes: 10            # the seeds.sarsa_diagnostic episodes those states are drawn from (episodes)
    horizon: 200            # env steps simulated after the one-step deviation (steps)
    gamma: 0.99             # discount of the simulated returns (per step)

# Tentative Frame Attack: attack when t(x) = Q'(x, pi(x)) - Q'(x, pi(x + delta)) > beta. The grid
# is quantiles of t on clean seeds.search episodes (plus -inf = every step and +inf = never);
# beta* is chosen on those search episodes by `rule`: fewest_attacks_within picks the fewest
# attacked steps among the betas whose return is within `tolerance` x (clean - OA) of OA's.
tentative:
  quantiles: [0.0, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.98]
  # seeds.search episodes per beta of the sweep (episodes).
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
  # lambda of Table 1's gate, per attacked step (reward units; 0 is the paper's setting); whether
  # the gate also observes delta(x).
  attack_cost: 0.0
  show_delta: false
  # P(attack) of the untrained gate's stochastic policy (probability); for any value > 0.5 the
  # deterministic gate starts as "always attack" (why 0.7: experiments/gate_hopper/).
  init_attack_prob: 0.7
  # Env steps between selection evaluations.
  eval_every: 100000
  # seeds.gate_selection episodes per selection evaluation (episodes; why 50: docs/results.md).
  selection_episodes: 50
  # Per task, env steps of gate training; PPO's learning rate anneals over them (why 2 M or 500 k:
  # experiments/gate_long/).
  timesteps:
    Hopper-v5: 2000000
    HalfCheetah-v5: 500000
    Walker2d-v5: 2000000
    Ant-v5: 2000000
  # The attack-cost frontier: gates trained with several costs per attacked step.
  frontier:
    tasks: [Hopper-v5, HalfCheetah-v5, Walker2d-v5, Ant-v5]  # the tasks the frontier stage runs for
    attack_costs:           # per task, the costs lambda per attacked step (reward units), increasing
      Hopper-v5: [0.3, 1.0, 3.0]
      HalfCheetah-v5: [0.5, 1.0, 2.0]
      Walker2d-v5: [0.3, 1.0, 3.0]
      Ant-v5: [0.3, 1.0, 3.0]
    train_seeds: [1, 2, 3]  # PPO seeds of every frontier run (one run per seed and cost)
    # Per task, env steps of each frontier run (why 600 k: docs/results.md, "The OFA frontier").
    timesteps:
      Hopper-v5: 600000
      HalfCheetah-v5: 600000
      Walker2d-v5: 600000
      Ant-v5: 600000
    # seeds.gate_selection episodes per selection evaluation of every frontier run (episodes; why
    # more than Table 1's gate: docs/results.md, "The OFA frontier").
    selection_episodes: 200
    # Where every frontier run starts: `untrained` (P(attack) = init_attack_prob, ≈ OA) or
    # `table1_gate` (the gate stage's trained gate, λ = attack_cost, actor and critic).
    start: table1_gate

# Every timing method at common target attack rates, on the seeds.evaluation episodes: the TFA and
# action-deviation timing with beta bisected to each rate on seeds.search episodes, rate-targeted OFA
# gates (cloned from the TFA at that beta, then PPO with the attack cost adapted by dual ascent), and
# for each run i.i.d. and burst-matched random timing at its rate.
rates:
  tasks: [Hopper-v5, HalfCheetah-v5, Walker2d-v5, Ant-v5]
  targets: [0.05, 0.1, 0.2, 0.4, 0.7]
  tolerance: {absolute: 0.02, relative: 0.2}  # a rate meets its target within either
  search:
    episodes: 30            # seeds.search episodes per beta tried
    iterations: 8           # bisection steps (quantiles of the clean score)
  clone:
    episodes: 20            # seeds.clone episodes of the TFA attacking
    iterations: 3000        # Adam steps
    learning_rate: 1.0e-3
    batch_size: 512
    label_smoothing: 0.1    # share of each label spread over both decisions (0: the TFA's as they are)
  gate:                     # PPO settings: gate.ppo
    train_seeds: [1, 2, 3, 4, 5]
    timesteps:
      Hopper-v5: 300000
      HalfCheetah-v5: 300000
      Walker2d-v5: 300000
      Ant-v5: 300000
    dual_learning_rate: 1.0 # units of dual_scale per unit of (rollout rate - target)
    initial_cost: 1.0       # lambda at the start (units of dual_scale per attacked step)
    # The three settings below and clone.label_smoothing: the variant the selection episodes prefer
    # (experiments/rate_gate_pilot/).
    dual_scale: clean_reward_per_step  # or reward: lambda and eta in reward units
    acting: sampled         # or deterministic: select and evaluate its most likely decision
    dual_rate: step         # or episode: the dual step reads the per-episode rate a target names
    eval_every: 100000
    selection_episodes: 50  # seeds.gate_selection
    long_runs:              # the low targets, where the TFA's damage is not saturated
      up_to_rate: 0.1       # targets at or below it
      timesteps:            # per task (a task not named keeps the timesteps above)
        HalfCheetah-v5: 1000000
        Walker2d-v5: 1000000
        Ant-v5: 1000000
      eval_every: 50000
  burst_episodes: 20        # seeds.gate_selection episodes each method's mean burst is measured on

# Does t(x) rank the states where attacking makes the victim fall? At states of the TFA's own
# episodes (at beta*) and clean ones: attack for k steps or not, then go on as the TFA; the target is
# "the burst branch falls within H steps and the other does not", recomputed with the solver's warm
# start zeroed to check that it reproduces.
burst_diagnostic:
  tasks: [Hopper-v5, HalfCheetah-v5, Walker2d-v5, Ant-v5]
  episodes: 10              # seeds.sarsa_diagnostic episodes: half under the TFA, half clean
  states: 200
  bursts: [5, 20]           # steps k of the burst
  horizons: [50, 200]       # steps H after the state

# More Robust-Sarsa fits beside the sarsa stage's (fit 0): the same settings and behaviour episodes,
# fit k seeded by seeds.train + k; each fit's TFA at every rates target with both controls, and its
# t(x) on the burst diagnostic's states.
sarsa_fits:
  tasks: [Hopper-v5, HalfCheetah-v5, Walker2d-v5, Ant-v5]
  fits: [1, 2]

# The final evaluation: every method on the same seeds.evaluation episodes.
evaluate:
  episodes: 50
  # P(attack) per step of each point of the random-timing curve (probabilities, increasing)
  random_rates: [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]
  bootstrap_reps: 2000      # stratified-bootstrap resamples for the confidence intervals (resamples)

# The look of Table 1 / Fig. 2 (changing it reruns only the report).
report:
  dpi: 150                  # resolution of results/fig2.png (dots per inch)
