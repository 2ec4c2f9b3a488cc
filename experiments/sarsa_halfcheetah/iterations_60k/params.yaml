tasks:
- Hopper-v5
- HalfCheetah-v5
- Walker2d-v5
- Ant-v5
frame_attack_tasks:
- Hopper-v5
- HalfCheetah-v5
- Walker2d-v5
- Ant-v5
epsilon:
  Hopper-v5: 0.075
  HalfCheetah-v5: 0.15
  Walker2d-v5: 0.05
  Ant-v5: 0.15
source:
  Hopper-v5: train
  HalfCheetah-v5: train
  Walker2d-v5: train
  Ant-v5: train
seeds:
  train: 0
  victim_selection: 100000
  adversary_selection: 200000
  sarsa: 300000
  search: 400000
  gate_selection: 500000
  distill: 600000
  evaluation: 900000
rollout_envs: 16
torch_threads: 1
victim:
  ppo:
    n_envs: 16
    n_steps: 256
    batch_size: 512
    n_epochs: 10
    learning_rate: 0.0003
    anneal_lr: true
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    log_std_init: 0.0
    net_arch:
    - 64
    - 64
    activation: tanh
  overrides:
    Hopper-v5: {}
    HalfCheetah-v5:
      log_std_init: -1.0
      net_arch:
      - 256
      - 256
    Walker2d-v5: {}
    Ant-v5: {}
  clip_obs: 10.0
  eval_every: 200000
  selection_episodes: 10
  final_episodes: 50
  timesteps:
    Hopper-v5: 2000000
    HalfCheetah-v5: 3000000
    Walker2d-v5: 3000000
    Ant-v5: 6000000
adversary:
  ppo:
    n_envs: 16
    n_steps: 256
    batch_size: 512
    n_epochs: 10
    learning_rate: 0.0003
    anneal_lr: true
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    log_std_init: 0.0
    net_arch:
    - 64
    - 64
    activation: tanh
  scan:
    Hopper-v5:
    - learning_rate: 0.0003
    - learning_rate: 0.001
    HalfCheetah-v5:
    - learning_rate: 0.001
    - learning_rate: 0.003
    Walker2d-v5:
    - learning_rate: 0.0003
    - learning_rate: 0.0005
    Ant-v5:
    - learning_rate: 0.001
    - learning_rate: 0.002
  warm_start:
    Hopper-v5: false
    HalfCheetah-v5: false
    Walker2d-v5: false
    Ant-v5: true
  distill:
    pgd_steps: 10
    rounds: 4
    episodes: 48
    iterations: 4000
    learning_rate: 0.001
    batch_size: 256
  eval_every: 100000
  selection_episodes: 10
  final_episodes: 50
  timesteps:
    Hopper-v5: 1000000
    HalfCheetah-v5: 2000000
    Walker2d-v5: 2000000
    Ant-v5: 2500000
sarsa:
  hidden:
  - 128
  - 128
  learning_rate: 0.001
  batch_size: 512
  iterations: 60000
  gamma: 0.99
  target_update: 20
  radius: 0.05
  ramp_fraction: 0.5
  weight: 0.1
  train_episodes: 50
  heldout_episodes: 10
tentative:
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
  episodes: 10
  rule: fewest_attacks_within
  tolerance: 0.05
gate:
  ppo:
    n_envs: 16
    n_steps: 256
    batch_size: 512
    n_epochs: 10
    learning_rate: 0.0003
    anneal_lr: true
    gamma: 0.99
    gae_lambda: 0.95
    clip_range: 0.2
    ent_coef: 0.0
    vf_coef: 0.5
    max_grad_norm: 0.5
    log_std_init: 0.0
    net_arch:
    - 64
    - 64
    activation: tanh
  attack_cost: 0.0
  show_delta: false
  init_attack_prob: 0.7
  eval_every: 100000
  selection_episodes: 50
  timesteps:
    Hopper-v5: 500000
    HalfCheetah-v5: 500000
    Walker2d-v5: 500000
    Ant-v5: 500000
evaluate:
  episodes: 50
report:
  dpi: 150
