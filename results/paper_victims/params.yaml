adversary:
  distill:
    batch_size: 256
    episodes: 48
    iterations: 4000
    learning_rate: 0.001
    pgd_steps: 10
    rounds: 4
  env_kwargs:
    Ant-v5: {}
    HalfCheetah-v5: {}
    Hopper-v5: {}
    Walker2d-v5: {}
  eval_every: 100000
  final_episodes: 50
  ppo:
    activation: tanh
    anneal_lr: true
    batch_size: 512
    clip_range: 0.2
    ent_coef: 0.0
    gae_lambda: 0.95
    gamma: 0.99
    learning_rate: 0.0003
    log_std_init: 0.0
    max_grad_norm: 0.5
    n_envs: 16
    n_epochs: 10
    n_steps: 256
    net_arch:
    - 64
    - 64
    vf_coef: 0.5
  scan:
    Ant-v5:
    - learning_rate: 0.001
    - learning_rate: 0.002
    HalfCheetah-v5:
    - learning_rate: 0.001
    - learning_rate: 0.003
    Hopper-v5:
    - learning_rate: 0.0003
    - learning_rate: 0.001
    Walker2d-v5:
    - learning_rate: 0.0003
    - learning_rate: 0.0005
  selection_episodes: 10
  termination_penalty:
    Ant-v5: 0.0
    HalfCheetah-v5: 0.0
    Hopper-v5: 0.0
    Walker2d-v5: 0.0
  timesteps:
    Ant-v5: 2500000
    HalfCheetah-v5: 2000000
    Hopper-v5: 1000000
    Walker2d-v5: 2000000
  warm_start:
    Ant-v5: true
    HalfCheetah-v5: false
    Hopper-v5: false
    Walker2d-v5: false
epsilon:
  Ant-v5: 0.15
  HalfCheetah-v5: 0.15
  Hopper-v5: 0.075
  Walker2d-v5: 0.05
evaluate:
  bootstrap_reps: 2000
  episodes: 50
  random_rates:
  - 0.1
  - 0.2
  - 0.3
  - 0.4
  - 0.5
  - 0.6
  - 0.7
  - 0.8
  - 0.9
frame_attack_tasks: &id001
- Hopper-v5
- HalfCheetah-v5
- Walker2d-v5
gate:
  attack_cost: 0.0
  eval_every: 100000
  frontier:
    attack_costs:
      Ant-v5:
      - 0.3
      - 1.0
      - 3.0
      HalfCheetah-v5:
      - 0.5
      - 1.0
      - 2.0
      Hopper-v5:
      - 0.3
      - 1.0
      - 3.0
      Walker2d-v5:
      - 0.3
      - 1.0
      - 3.0
    start: table1_gate
    tasks:
    - Hopper-v5
    - HalfCheetah-v5
    - Walker2d-v5
    timesteps:
      Ant-v5: 200000
      HalfCheetah-v5: 200000
      Hopper-v5: 200000
      Walker2d-v5: 200000
    train_seeds:
    - 1
    - 2
    - 3
  init_attack_prob: 0.7
  ppo:
    activation: tanh
    anneal_lr: true
    batch_size: 512
    clip_range: 0.2
    ent_coef: 0.0
    gae_lambda: 0.95
    gamma: 0.99
    learning_rate: 0.0003
    log_std_init: 0.0
    max_grad_norm: 0.5
    n_envs: 16
    n_epochs: 10
    n_steps: 256
    net_arch:
    - 64
    - 64
    vf_coef: 0.5
  selection_episodes: 50
  show_delta: false
  timesteps:
    Ant-v5: 2000000
    HalfCheetah-v5: 500000
    Hopper-v5: 2000000
    Walker2d-v5: 2000000
report:
  dpi: 150
rollout_envs: 16
sarsa:
  attack_rates:
  - 0.1
  - 0.3
  - 0.5
  - 0.7
  - 0.9
  attacked_episodes: 20
  batch_size: 512
  diagnostic:
    episodes: 10
    gamma: 0.99
    horizon: 200
    states: 200
  gamma: 0.99
  heldout_episodes: 10
  hidden:
  - 128
  - 128
  iterations: 60000
  learning_rate: 0.001
  radius: 0.05
  ramp_fraction: 0.5
  stochastic_episodes: 50
  target_update: 20
  train_episodes: 50
  weight: 0.1
seeds:
  adversary_selection: 200000
  confirmation: 700000
  distill: 600000
  evaluation: 900000
  gate_selection: 500000
  sarsa: 300000
  sarsa_branches: 1100000
  sarsa_diagnostic: 1000000
  search: 400000
  timing_control: 800000
  train: 0
  victim_selection: 100000
source:
  Hopper-v5:
    atla: /work/shared/atla_release/PPO/attack-ppo-hopper.model
  HalfCheetah-v5:
    atla: /work/shared/atla_release/PPO/attack-ppo-halfcheetah.model
  Walker2d-v5:
    atla: /work/shared/atla_release/PPO/attack-ppo-walker.model
tasks: *id001
tentative:
  episodes: 50
  quantiles:
  - 0.0
  - 0.005
  - 0.01
  - 0.02
  - 0.05
  - 0.1
  - 0.2
  - 0.3
  - 0.4
  - 0.5
  - 0.6
  - 0.7
  - 0.8
  - 0.9
  - 0.95
  - 0.98
  rule: fewest_attacks_within
  tolerance: 0.05
torch_threads: 1
victim:
  clip_obs: 10.0
  eval_every: 200000
  final_episodes: 50
  overrides:
    Ant-v5: {}
    HalfCheetah-v5:
      log_std_init: -1.0
      net_arch:
      - 256
      - 256
    Hopper-v5: {}
    Walker2d-v5: {}
  ppo:
    activation: tanh
    anneal_lr: true
    batch_size: 512
    clip_range: 0.2
    ent_coef: 0.0
    gae_lambda: 0.95
    gamma: 0.99
    learning_rate: 0.0003
    log_std_init: 0.0
    max_grad_norm: 0.5
    n_envs: 16
    n_epochs: 10
    n_steps: 256
    net_arch:
    - 64
    - 64
    vf_coef: 0.5
  selection_episodes: 10
  timesteps:
    Ant-v5: 6000000
    HalfCheetah-v5: 3000000
    Hopper-v5: 2000000
    Walker2d-v5: 3000000
