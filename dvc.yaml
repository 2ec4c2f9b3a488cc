# The ssmdp pipeline. Each stage executes one notebook with papermill; its deps are exactly the
# files it reads and the ssmdp modules it imports, its params exactly the keys it uses. Executed
# notebooks are outs (the readable record), never deps. All outs are committed to git (cache: false).
# ssmdp/config.py is deliberately no dep: it holds no defaults, only checks, so every value a stage
# uses is a params.yaml key listed under its params:, and a new check cannot change a result.
stages:
  victim:
    foreach: ${tasks}
    do:
      cmd: >-
        mkdir -p data/${item}/notebooks &&
        papermill notebooks/01_victim.ipynb data/${item}/notebooks/01_victim.ipynb
        -k python3 --log-output --no-progress-bar -p task ${item}
      deps:
        - notebooks/01_victim.ipynb
        - ssmdp/envs.py
        - ssmdp/io.py
        - ssmdp/ppo.py
        - ssmdp/rollout.py
        - ssmdp/victim.py
        - ssmdp/victim_training.py
      params:
        - seeds.train
        - seeds.victim_selection
        - seeds.evaluation
        - rollout_envs
        - torch_threads
        - victim.ppo
        - victim.clip_obs
        - victim.eval_every
        - victim.selection_episodes
        - victim.final_episodes
        - victim.timesteps.${item}
      outs:
        - data/${item}/victim/model.zip:
            cache: false
        - data/${item}/victim/vecnormalize.pkl:
            cache: false
        - data/${item}/victim/curve.png:
            cache: false
        - data/${item}/notebooks/01_victim.ipynb:
            cache: false
      metrics:
        - data/${item}/victim/metrics.json:
            cache: false
      plots:
        - data/${item}/victim/curve.csv:
            cache: false
            x: timesteps
            y: return_mean

  adversary:
    foreach: ${tasks}
    do:
      cmd: >-
        mkdir -p data/${item}/notebooks &&
        papermill notebooks/02_adversary.ipynb data/${item}/notebooks/02_adversary.ipynb
        -k python3 --log-output --no-progress-bar -p task ${item}
      deps:
        - notebooks/02_adversary.ipynb
        - data/${item}/victim/model.zip
        - data/${item}/victim/vecnormalize.pkl
        - ssmdp/adversary_training.py
        - ssmdp/attacks.py
        - ssmdp/envs.py
        - ssmdp/io.py
        - ssmdp/mdp.py
        - ssmdp/ppo.py
        - ssmdp/rollout.py
        - ssmdp/victim.py
      params:
        - epsilon.${item}
        - seeds.train
        - seeds.adversary_selection
        - seeds.evaluation
        - rollout_envs
        - torch_threads
        - adversary.ppo
        - adversary.scan
        - adversary.eval_every
        - adversary.selection_episodes
        - adversary.final_episodes
        - adversary.timesteps.${item}
      outs:
        - data/${item}/adversary/model.zip:
            cache: false
        - data/${item}/adversary/curve.png:
            cache: false
        - data/${item}/notebooks/02_adversary.ipynb:
            cache: false
      metrics:
        - data/${item}/adversary/metrics.json:
            cache: false
      plots:
        - data/${item}/adversary/curve.csv:
            cache: false
            x: timesteps
            y: return_mean
