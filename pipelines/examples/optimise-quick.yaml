# Every optimiser in under a minute: a small LSTM clone trained on the committed dataset (as in clone-quick),
# then hill climbing, CMA-ES and BGPS-PPO (joint residuals, and steps in gait coordinates) improving the
# larva gait on solver/surrogate, and the comparison.
# Too small to mean much (see pipelines/paper/compare-optimisers.yaml); this shows the plumbing and serves
# the tests.
#   cargo wriggler run pipelines/examples/optimise-quick.yaml
#   cargo wriggler query "SELECT step, max(evaluation) AS rollouts, max(best) AS best FROM optimiser GROUP BY step"
name: optimise-quick
description: hill climbing, CMA-ES and BGPS-PPO on a small surrogate, compared
seed: 0
steps:
  gait:
    uses: gait/parametric
  lstm:
    uses: model/lstm
    config:
      dataset: datasets/larva-small
      layers: 1
      hidden: 32
      training:
        epochs: 20
        device: cpu
  hill-climb:
    uses: optimiser/hill-climb
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      cycles: 1
      budget: 12
      search:
        vary: [p01, p02, p07, p08]
  cmaes:
    uses: optimiser/cmaes
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      cycles: 1
      budget: 16
      search:
        vary: [p01, p02, p07, p08]
  bgps:
    uses: optimiser/bgps-ppo
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      env:
        action: joints
        cycles: 1
        control_steps_per_cycle: 10
      ppo:
        n_steps: 20
        n_envs: 2
        n_epochs: 2
      iterations: 1
      updates_per_iteration: 3
      min_updates: 1
      fitter:
        fit: [p01, p02, p03, p04, p05, p06, p07, p08, p09, p10, p11]
        iterations: 300
  bgps-tangent:
    uses: optimiser/bgps-ppo
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      env:
        action: tangent
        cycles: 1
        decisions_per_cycle: 2
      search:
        vary: [p01, p02, p07, p08]
      ppo:
        n_steps: 8
        n_envs: 2
        n_epochs: 2
        batch_size: 8
        gamma: 1.0
        log_std_init: -1.0
        normalize_reward: true
      iterations: 2
      updates_per_iteration: 3
      min_updates: 3
      fitter:
        fit: [p01, p02, p07, p08]
        iterations: 300
  compare:
    uses: analysis/optimiser-comparison
    inputs:
      results: [hill-climb.gait, cmaes.gait, bgps.gait, bgps-tangent.gait]
