# The ssmdp pipeline. Each stage executes one notebook through `python -m ssmdp.stage`, which checks
# params.yaml first, and puts the stage's outs back as they were if the notebook fails or the run is
# interrupted; outs are `persist: true`, so DVC itself never deletes them before a run. A stage's deps
# are exactly the files it reads and the ssmdp modules its notebook imports (tests/test_stage_deps.py),
# its params exactly the keys it uses, plus data/params.valid, the out of check_params, so that no stage
# runs on an invalid params.yaml. ssmdp/config.py is no other stage's dep: it is the schema of
# params.yaml, holding no value and no behaviour, so every value a stage uses is a key under its params:.
# Executed notebooks (executed/) are outs, the readable record, and never deps. All outs are
# committed to git (cache: false).
stages:
  check_params:
    # Every stage depends on its out, so a plain `dvc repro` refuses an invalid params.yaml before
    # any stage runs. It reruns at every change of params.yaml, in seconds, and writes the same bytes.
    cmd: python -m ssmdp.stage --check-params params.yaml --mark data/params.valid
    deps:
      - params.yaml
      - ssmdp/config.py
    outs:
      - data/params.valid:
          cache: false
          persist: true
  victim:
    foreach: ${tasks}
    do:
      cmd: python -m ssmdp.stage victim@${item} notebooks/01_victim.ipynb executed/${item}/01_victim.ipynb -p task ${item}
      deps:
        - notebooks/01_victim.ipynb
        - data/params.valid
        - references/atla_release.sha256
        - ssmdp/artefacts.py
        - ssmdp/atla.py
        - ssmdp/atla_import.py
        - ssmdp/untrusted_pickle.py
        - ssmdp/attacks.py
        - ssmdp/envs.py
        - ssmdp/io.py
        - ssmdp/layout.py
        - ssmdp/mdp.py
        - ssmdp/checkpoint.py
        - ssmdp/ppo.py
        - ssmdp/readings.py
        - ssmdp/rollout.py
        - ssmdp/seeds.py
        - ssmdp/victim.py
        - ssmdp/victim_training.py
      params:
        - source.${item}
        - epsilon.${item}
        - seeds.train
        - seeds.victim_selection
        - seeds.evaluation
        - rollout_envs
        - torch_threads
        - victim.ppo
        - victim.overrides.${item}
        - victim.clip_obs
        - victim.eval_every
        - victim.selection_episodes
        - victim.final_episodes
        - victim.timesteps.${item}
      outs:
        - data/${item}/victim/model.zip:
            cache: false
            persist: true
        - data/${item}/victim/normalizer.npz:
            cache: false
            persist: true
        - data/${item}/victim/manifest.json:
            cache: false
            persist: true
        - data/${item}/victim/curve.png:
            cache: false
            persist: true
        - executed/${item}/01_victim.ipynb:
            cache: false
            persist: true
      metrics:
        - data/${item}/victim/metrics.json:
            cache: false
            persist: true
      plots:
        - data/${item}/victim/curve.csv:
            cache: false
            persist: true
            x: timesteps
            y: return_mean
            title: ${item} — victim — selection return
            x_label: env steps
            y_label: return (selection episodes)

  adversary:
    foreach: ${tasks}
    do:
      cmd: python -m ssmdp.stage adversary@${item} notebooks/02_adversary.ipynb executed/${item}/02_adversary.ipynb -p task ${item}
      deps:
        - notebooks/02_adversary.ipynb
        - data/params.valid
        - references/atla_release.sha256
        - data/${item}/victim/model.zip
        - data/${item}/victim/normalizer.npz
        - data/${item}/victim/manifest.json
        - ssmdp/adversary_training.py
        - ssmdp/artefacts.py
        - ssmdp/atla.py
        - ssmdp/atla_import.py
        - ssmdp/untrusted_pickle.py
        - ssmdp/attacks.py
        - ssmdp/envs.py
        - ssmdp/io.py
        - ssmdp/layout.py
        - ssmdp/mdp.py
        - ssmdp/checkpoint.py
        - ssmdp/ppo.py
        - ssmdp/readings.py
        - ssmdp/rollout.py
        - ssmdp/seeds.py
        - ssmdp/victim.py
        - ssmdp/warm_start.py
      params:
        - source.${item}
        - epsilon.${item}
        - seeds.train
        - seeds.adversary_selection
        - seeds.distill
        - seeds.evaluation
        - rollout_envs
        - torch_threads
        - adversary.ppo
        - adversary.scan.${item}
        - adversary.warm_start.${item}
        - adversary.distill
        - adversary.eval_every
        - adversary.selection_episodes
        - adversary.final_episodes
        - adversary.timesteps.${item}
        - adversary.env_kwargs.${item}
        - adversary.termination_penalty.${item}
      outs:
        - data/${item}/adversary/model.zip:
            cache: false
            persist: true
        - data/${item}/adversary/manifest.json:
            cache: false
            persist: true
        - data/${item}/adversary/curve.png:
            cache: false
            persist: true
        - executed/${item}/02_adversary.ipynb:
            cache: false
            persist: true
      metrics:
        - data/${item}/adversary/metrics.json:
            cache: false
            persist: true
      plots:
        - data/${item}/adversary/curve.csv:
            cache: false
            persist: true
            x: timesteps
            y: return_mean
            template: by_series
            title: ${item} — Optimal Attack — victim's selection return, per scan run
            x_label: env steps
            y_label: return (selection episodes)

  sarsa:
    foreach: ${frame_attack_tasks}
    do:
      cmd: python -m ssmdp.stage sarsa@${item} notebooks/03_robust_sarsa.ipynb executed/${item}/03_robust_sarsa.ipynb -p task ${item}
      deps:
        - notebooks/03_robust_sarsa.ipynb
        - data/params.valid
        - data/${item}/victim/model.zip
        - data/${item}/victim/normalizer.npz
        - data/${item}/victim/manifest.json
        - data/${item}/adversary/model.zip
        - data/${item}/adversary/manifest.json
        - ssmdp/artefacts.py
        - ssmdp/attacks.py
        - ssmdp/behaviour.py
        - ssmdp/envs.py
        - ssmdp/gates.py
        - ssmdp/io.py
        - ssmdp/layout.py
        - ssmdp/readings.py
        - ssmdp/rollout.py
        - ssmdp/ibp.py
        - ssmdp/sarsa.py
        - ssmdp/q_quality.py
        - ssmdp/sarsa_training.py
        - ssmdp/seeds.py
        - ssmdp/timing_signal.py
        - ssmdp/victim.py
      params:
        - epsilon.${item}
        - seeds.train
        - seeds.sarsa
        - seeds.sarsa_diagnostic
        - seeds.timing_control
        - rollout_envs
        - torch_threads
        - sarsa
      outs:
        - data/${item}/sarsa/q.pt:
            cache: false
            persist: true
        - data/${item}/sarsa/manifest.json:
            cache: false
            persist: true
        - data/${item}/sarsa/timing.csv:
            cache: false
            persist: true
        - data/${item}/sarsa/fit.png:
            cache: false
            persist: true
        - executed/${item}/03_robust_sarsa.ipynb:
            cache: false
            persist: true
      metrics:
        - data/${item}/sarsa/metrics.json:
            cache: false
            persist: true

  tentative:
    foreach: ${frame_attack_tasks}
    do:
      cmd: python -m ssmdp.stage tentative@${item} notebooks/04_tentative.ipynb executed/${item}/04_tentative.ipynb -p task ${item}
      deps:
        - notebooks/04_tentative.ipynb
        - data/params.valid
        - data/${item}/victim/model.zip
        - data/${item}/victim/normalizer.npz
        - data/${item}/victim/manifest.json
        - data/${item}/adversary/model.zip
        - data/${item}/adversary/manifest.json
        - data/${item}/sarsa/q.pt
        - data/${item}/sarsa/manifest.json
        - ssmdp/artefacts.py
        - ssmdp/attacks.py
        - ssmdp/envs.py
        - ssmdp/gates.py
        - ssmdp/io.py
        - ssmdp/layout.py
        - ssmdp/readings.py
        - ssmdp/rollout.py
        - ssmdp/ibp.py
        - ssmdp/sarsa.py
        - ssmdp/seeds.py
        - ssmdp/tentative.py
        - ssmdp/victim.py
      params:
        - epsilon.${item}
        - seeds.search
        - rollout_envs
        - torch_threads
        - tentative
      outs:
        - data/${item}/tentative/beta.json:
            cache: false
            persist: true
        - data/${item}/tentative/sweep.png:
            cache: false
            persist: true
        - executed/${item}/04_tentative.ipynb:
            cache: false
            persist: true
      plots:
        - data/${item}/tentative/sweep.csv:
            cache: false
            persist: true
            x: attack_rate
            y: return_mean
            title: ${item} — TFA's beta sweep
            x_label: attack rate
            y_label: return (selection episodes)

  gate:
    foreach: ${frame_attack_tasks}
    do:
      cmd: python -m ssmdp.stage gate@${item} notebooks/05_gate.ipynb executed/${item}/05_gate.ipynb -p task ${item}
      deps:
        - notebooks/05_gate.ipynb
        - data/params.valid
        - data/${item}/victim/model.zip
        - data/${item}/victim/normalizer.npz
        - data/${item}/victim/manifest.json
        - data/${item}/adversary/model.zip
        - data/${item}/adversary/manifest.json
        - ssmdp/artefacts.py
        - ssmdp/attacks.py
        - ssmdp/envs.py
        - ssmdp/gate_training.py
        - ssmdp/gates.py
        - ssmdp/io.py
        - ssmdp/layout.py
        - ssmdp/mdp.py
        - ssmdp/checkpoint.py
        - ssmdp/ppo.py
        - ssmdp/readings.py
        - ssmdp/rollout.py
        - ssmdp/seeds.py
        - ssmdp/ss_mdp.py
        - ssmdp/victim.py
      params:
        - epsilon.${item}
        - seeds.train
        - seeds.gate_selection
        - rollout_envs
        - torch_threads
        - gate.ppo
        - gate.attack_cost
        - gate.show_delta
        - gate.init_attack_prob
        - gate.eval_every
        - gate.selection_episodes
        - gate.timesteps.${item}
      outs:
        - data/${item}/gate/model.zip:
            cache: false
            persist: true
        - data/${item}/gate/manifest.json:
            cache: false
            persist: true
        - data/${item}/gate/curve.png:
            cache: false
            persist: true
        - executed/${item}/05_gate.ipynb:
            cache: false
            persist: true
      metrics:
        - data/${item}/gate/metrics.json:
            cache: false
            persist: true
      plots:
        - data/${item}/gate/curve.csv:
            cache: false
            persist: true
            x: timesteps
            y: return_mean
            title: ${item} — gate — victim's selection return
            x_label: env steps
            y_label: return (selection episodes)

  frontier:
    foreach: ${gate.frontier.tasks}
    do:
      cmd: python -m ssmdp.stage frontier@${item} notebooks/07_frontier.ipynb executed/${item}/07_frontier.ipynb -p task ${item}
      deps:
        - notebooks/07_frontier.ipynb
        - data/params.valid
        - data/${item}/victim/model.zip
        - data/${item}/victim/normalizer.npz
        - data/${item}/victim/manifest.json
        - data/${item}/adversary/model.zip
        - data/${item}/adversary/manifest.json
        - data/${item}/gate/model.zip
        - data/${item}/gate/manifest.json
        - ssmdp/artefacts.py
        - ssmdp/attacks.py
        - ssmdp/envs.py
        - ssmdp/frontier.py
        - ssmdp/gate_training.py
        - ssmdp/gates.py
        - ssmdp/io.py
        - ssmdp/layout.py
        - ssmdp/mdp.py
        - ssmdp/checkpoint.py
        - ssmdp/ppo.py
        - ssmdp/ray_tasks.py
        - ssmdp/readings.py
        - ssmdp/rollout.py
        - ssmdp/seeds.py
        - ssmdp/ss_mdp.py
        - ssmdp/stats.py
        - ssmdp/victim.py
      params:
        - epsilon.${item}
        - seeds.train
        - seeds.gate_selection
        - seeds.evaluation
        - seeds.timing_control
        - rollout_envs
        - torch_threads
        - gate.ppo
        - gate.show_delta
        - gate.init_attack_prob
        - gate.eval_every
        - gate.selection_episodes
        - gate.frontier.attack_costs.${item}
        - gate.frontier.train_seeds
        - gate.frontier.timesteps.${item}
        - gate.frontier.selection_episodes
        - gate.frontier.start
        - evaluate.episodes
        - evaluate.bootstrap_reps
      outs:
        - data/${item}/frontier/gates:
            cache: false
            persist: true
        - data/${item}/frontier/runs.csv:
            cache: false
            persist: true
        - data/${item}/frontier/episodes.csv:
            cache: false
            persist: true
        - data/${item}/frontier/frontier.png:
            cache: false
            persist: true
        - executed/${item}/07_frontier.ipynb:
            cache: false
            persist: true
      plots:
        - data/${item}/frontier/points.csv:
            cache: false
            persist: true
            template: scatter
            x: attack_rate
            y: return_mean
            title: ${item} — OFA frontier (mean over seeds per attack cost)
            x_label: attack rate
            y_label: return (evaluation episodes)

  evaluate:
    foreach: ${frame_attack_tasks}
    do:
      cmd: python -m ssmdp.stage evaluate@${item} notebooks/06_evaluate.ipynb executed/${item}/06_evaluate.ipynb -p task ${item}
      deps:
        - notebooks/06_evaluate.ipynb
        - data/params.valid
        - data/${item}/victim/model.zip
        - data/${item}/victim/normalizer.npz
        - data/${item}/victim/manifest.json
        - data/${item}/adversary/model.zip
        - data/${item}/adversary/manifest.json
        - data/${item}/sarsa/q.pt
        - data/${item}/sarsa/manifest.json
        - data/${item}/tentative/beta.json
        - data/${item}/tentative/sweep.csv
        - data/${item}/gate/model.zip
        - data/${item}/gate/manifest.json
        - ssmdp/artefacts.py
        - ssmdp/attacks.py
        - ssmdp/envs.py
        - ssmdp/evaluate.py
        - ssmdp/gates.py
        - ssmdp/io.py
        - ssmdp/layout.py
        - ssmdp/readings.py
        - ssmdp/rollout.py
        - ssmdp/ibp.py
        - ssmdp/sarsa.py
        - ssmdp/seeds.py
        - ssmdp/stats.py
        - ssmdp/victim.py
      params:
        - epsilon.${item}
        - seeds.evaluation
        - seeds.timing_control
        - rollout_envs
        - torch_threads
        - gate.show_delta
        - evaluate
      outs:
        - data/${item}/evaluate/episodes.csv:
            cache: false
            persist: true
        - data/${item}/evaluate/returns.png:
            cache: false
            persist: true
        - executed/${item}/06_evaluate.ipynb:
            cache: false
            persist: true
      metrics:
        - data/${item}/evaluate/summary.json:
            cache: false
            persist: true
      plots:
        - data/${item}/evaluate/curves.csv:
            cache: false
            persist: true
            template: by_series
            x: attack_rate
            y: return_mean
            title: ${item} — return vs attack rate (random timing, TFA's beta sweep)
            x_label: attack rate
            y_label: return (evaluation episodes)

  rates:
    foreach: ${rates.tasks}
    do:
      cmd: >-
        python -m ssmdp.stage rates@${item} notebooks/09_rates.ipynb executed/${item}/09_rates.ipynb
        -p task ${item}
      deps:
        - notebooks/09_rates.ipynb
        - data/params.valid
        - data/${item}/victim/model.zip
        - data/${item}/victim/normalizer.npz
        - data/${item}/victim/manifest.json
        - data/${item}/adversary/model.zip
        - data/${item}/adversary/manifest.json
        - data/${item}/sarsa/q.pt
        - data/${item}/sarsa/manifest.json
        - ssmdp/artefacts.py
        - ssmdp/attacks.py
        - ssmdp/checkpoint.py
        - ssmdp/envs.py
        - ssmdp/gates.py
        - ssmdp/hierarchical.py
        - ssmdp/ibp.py
        - ssmdp/io.py
        - ssmdp/layout.py
        - ssmdp/mdp.py
        - ssmdp/ppo.py
        - ssmdp/rate_gate.py
        - ssmdp/ray_tasks.py
        - ssmdp/rates.py
        - ssmdp/readings.py
        - ssmdp/rollout.py
        - ssmdp/sarsa.py
        - ssmdp/seeds.py
        - ssmdp/ss_mdp.py
        - ssmdp/timing_baselines.py
        - ssmdp/victim.py
      params:
        - epsilon.${item}
        - seeds.search
        - seeds.clone
        - seeds.gate_selection
        - seeds.evaluation
        - seeds.timing_control
        - rollout_envs
        - torch_threads
        - gate.ppo
        - rates.targets
        - rates.tolerance
        - rates.search
        - rates.clone
        - rates.gate.train_seeds
        - rates.gate.timesteps.${item}
        - rates.gate.dual_learning_rate
        - rates.gate.initial_cost
        - rates.gate.dual_scale
        - rates.gate.acting
        - rates.gate.eval_every
        - rates.gate.selection_episodes
        - rates.burst_episodes
        - evaluate.episodes
        - evaluate.bootstrap_reps
      outs:
        - data/${item}/rates/thresholds.json:
            cache: false
            persist: true
        - data/${item}/rates/episodes.csv:
            cache: false
            persist: true
        - data/${item}/rates/comparisons.csv:
            cache: false
            persist: true
        - data/${item}/rates/gates:
            cache: false
            persist: true
        - data/${item}/rates/rates.png:
            cache: false
            persist: true
        - executed/${item}/09_rates.ipynb:
            cache: false
            persist: true
      plots:
        - data/${item}/rates/points.csv:
            cache: false
            persist: true
            template: scatter
            x: attack_rate
            y: return_mean
            title: ${item} — every timing method at common target rates
            x_label: attack rate
            y_label: return (evaluation episodes)

  burst_diagnostic:
    foreach: ${burst_diagnostic.tasks}
    do:
      cmd: >-
        python -m ssmdp.stage burst_diagnostic@${item} notebooks/10_burst_diagnostic.ipynb
        executed/${item}/10_burst_diagnostic.ipynb -p task ${item}
      deps:
        - notebooks/10_burst_diagnostic.ipynb
        - data/params.valid
        - data/${item}/victim/model.zip
        - data/${item}/victim/normalizer.npz
        - data/${item}/victim/manifest.json
        - data/${item}/adversary/model.zip
        - data/${item}/adversary/manifest.json
        - data/${item}/sarsa/q.pt
        - data/${item}/sarsa/manifest.json
        - data/${item}/tentative/beta.json
        - ssmdp/artefacts.py
        - ssmdp/attacks.py
        - ssmdp/burst_diagnostic.py
        - ssmdp/envs.py
        - ssmdp/gates.py
        - ssmdp/ibp.py
        - ssmdp/io.py
        - ssmdp/layout.py
        - ssmdp/readings.py
        - ssmdp/rollout.py
        - ssmdp/sarsa.py
        - ssmdp/seeds.py
        - ssmdp/victim.py
      params:
        - epsilon.${item}
        - seeds.sarsa_diagnostic
        - torch_threads
        - burst_diagnostic.episodes
        - burst_diagnostic.states
        - burst_diagnostic.bursts
        - burst_diagnostic.horizons
      outs:
        - data/${item}/burst_diagnostic/summary.csv:
            cache: false
            persist: true
        - data/${item}/burst_diagnostic/states.csv:
            cache: false
            persist: true
        - data/${item}/burst_diagnostic/auc.png:
            cache: false
            persist: true
        - executed/${item}/10_burst_diagnostic.ipynb:
            cache: false
            persist: true

  sarsa_fits:
    foreach: ${sarsa_fits.tasks}
    do:
      cmd: >-
        python -m ssmdp.stage sarsa_fits@${item} notebooks/11_sarsa_fits.ipynb
        executed/${item}/11_sarsa_fits.ipynb -p task ${item}
      deps:
        - notebooks/11_sarsa_fits.ipynb
        - data/params.valid
        - data/${item}/victim/model.zip
        - data/${item}/victim/normalizer.npz
        - data/${item}/victim/manifest.json
        - data/${item}/adversary/model.zip
        - data/${item}/adversary/manifest.json
        - data/${item}/sarsa/q.pt
        - data/${item}/sarsa/manifest.json
        - data/${item}/tentative/beta.json
        - data/${item}/rates/episodes.csv
        - ssmdp/artefacts.py
        - ssmdp/attacks.py
        - ssmdp/behaviour.py
        - ssmdp/burst_diagnostic.py
        - ssmdp/checkpoint.py
        - ssmdp/envs.py
        - ssmdp/gates.py
        - ssmdp/hierarchical.py
        - ssmdp/ibp.py
        - ssmdp/io.py
        - ssmdp/layout.py
        - ssmdp/mdp.py
        - ssmdp/ppo.py
        - ssmdp/q_quality.py
        - ssmdp/rate_gate.py
        - ssmdp/rates.py
        - ssmdp/ray_tasks.py
        - ssmdp/readings.py
        - ssmdp/rollout.py
        - ssmdp/sarsa.py
        - ssmdp/sarsa_fits.py
        - ssmdp/sarsa_training.py
        - ssmdp/seeds.py
        - ssmdp/ss_mdp.py
        - ssmdp/timing_baselines.py
        - ssmdp/timing_signal.py
        - ssmdp/victim.py
      params:
        - epsilon.${item}
        - seeds.train
        - seeds.sarsa
        - seeds.sarsa_diagnostic
        - seeds.search
        - seeds.gate_selection
        - seeds.evaluation
        - seeds.timing_control
        - rollout_envs
        - torch_threads
        - sarsa
        - sarsa_fits.fits
        - rates.targets
        - rates.tolerance
        - rates.search
        - rates.burst_episodes
        - burst_diagnostic.episodes
        - burst_diagnostic.states
        - burst_diagnostic.bursts
        - burst_diagnostic.horizons
        - evaluate.episodes
      outs:
        - data/${item}/sarsa_fits/thresholds.json:
            cache: false
            persist: true
        - data/${item}/sarsa_fits/episodes.csv:
            cache: false
            persist: true
        - data/${item}/sarsa_fits/diagnostic.csv:
            cache: false
            persist: true
        - data/${item}/sarsa_fits/metrics.json:
            cache: false
            persist: true
        - data/${item}/sarsa_fits/fits:
            cache: false
            persist: true
        - executed/${item}/11_sarsa_fits.ipynb:
            cache: false
            persist: true

  report:
    cmd: python -m ssmdp.stage report notebooks/08_report.ipynb executed/08_report.ipynb
    deps:
      - notebooks/08_report.ipynb
      - data/params.valid
      - references/paper_table1.csv
      - ssmdp/artefacts.py
      - ssmdp/attacks.py
      - ssmdp/burst_diagnostic.py
      - ssmdp/checkpoint.py
      - ssmdp/diagnostic_report.py
      - ssmdp/envs.py
      - ssmdp/gates.py
      - ssmdp/hierarchical.py
      - ssmdp/ibp.py
      - ssmdp/io.py
      - ssmdp/layout.py
      - ssmdp/mdp.py
      - ssmdp/ppo.py
      - ssmdp/rate_gate.py
      - ssmdp/rates.py
      - ssmdp/rates_report.py
      - ssmdp/ray_tasks.py
      - ssmdp/readings.py
      - ssmdp/report.py
      - ssmdp/rollout.py
      - ssmdp/sarsa.py
      - ssmdp/seeds.py
      - ssmdp/ss_mdp.py
      - ssmdp/timing_baselines.py
      - ssmdp/victim.py
      # The report reads every task's data/<task>/evaluate/, data/<task>/frontier/episodes.csv,
      # data/<task>/rates/, data/<task>/burst_diagnostic/summary.csv and data/<task>/sarsa_fits/.
      # DVC cannot list per-task files of a task list, so the dep is data/ as a whole; executed
      # notebooks live in executed/, outside it, and every file under data/<task>/ is upstream of
      # those, so the report reruns exactly when one of its inputs can have changed.
      - data
    params:
      - frame_attack_tasks
      - gate.frontier.tasks
      - rates.tasks
      - burst_diagnostic.tasks
      - sarsa_fits.tasks
      - epsilon
      - seeds.timing_control
      - evaluate.bootstrap_reps
      - report
    outs:
      - results/table1.md:
          cache: false
          persist: true
      - results/table1.csv:
          cache: false
          persist: true
      - results/timing_gain.md:
          cache: false
          persist: true
      - results/timing_gain.csv:
          cache: false
          persist: true
      - results/frontier.csv:
          cache: false
          persist: true
      - results/fig2.png:
          cache: false
          persist: true
      - results/rates.md:
          cache: false
          persist: true
      - results/rates.csv:
          cache: false
          persist: true
      - results/rates_comparisons.csv:
          cache: false
          persist: true
      - results/fig_rates.png:
          cache: false
          persist: true
      - results/burst_diagnostic.md:
          cache: false
          persist: true
      - executed/08_report.ipynb:
          cache: false
          persist: true
    metrics:
      - results/metrics.json:
          cache: false
          persist: true
