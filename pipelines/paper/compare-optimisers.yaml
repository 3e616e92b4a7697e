# The paper's hypothesis, tested fairly: does RL-guided search (BGPS-PPO) need fewer simulations than hill
# climbing? Four optimisers start from the larva gait on the CFD clone (the 3x128 LSTM of clone-models, on the
# shared 32-gait CFD dataset) within one search box (+-5% of each parameter's scale, the clone's training
# range) and maximise one objective, the steady-state displacement over cycles 2-3 of a 3-cycle rollout from
# rest. All four confirm gains by one rule: the IB-LBM at 128 cells/L on a refined patch runs the start, then each new best as
# it is found, at most 4 CFD rollouts per run (the start's included); a search's result is the best gait the
# CFD confirmed.
#   - bgps-joints: the paper's BGPS, PPO adding joint-angle residuals (0.04 rad at most) 10 times a cycle,
#     fitted back to the gait parameters over the last cycle;
#   - bgps-tangent: PPO acting on the gait parameters themselves, once per cycle, in the search box's
#     coordinates (a unit action is one hill-climbing step), so the fit back is exact;
#   - hill-climb: one-sided finite differences, the best neighbour (the paper's baseline);
#   - cmaes: CMA-ES.
# Both BGPS modes share everything else: rewards in percent of the baseline's displacement per cycle,
# terminated episodes with gamma 1, a periodic observation, a line search along the fitted step
# (alpha 1, 0.5, 2, -1) before the CFD check, and the agent re-centred after an acceptance.
# One run per seed (the dataset and the clone are shared: their seeds are fixed):
#   cargo wriggler run pipelines/paper/compare-optimisers.yaml --multirun
#   cargo wriggler report 'compare-optimisers-*' -o pipelines/paper/figures/compare-optimisers
#   cargo wriggler query "SELECT run, step, max(evaluation) AS rollouts, max(best) AS best FROM optimiser WHERE role = 'candidate' GROUP BY run, step ORDER BY step, run"
name: compare-optimisers
description: BGPS (joint residuals, gait coordinates) vs hill climbing vs CMA-ES from the larva gait, on the clone, gains confirmed in the IB-LBM, over seeds
seed: 0
sweep:
  seed: "range(0, 5)"
include: dataset.yaml
steps:
  dataset:
    # The seed a run with seed 0 derives for `dataset` (and below for `lstm`): every run of the sweep shares
    # the dataset and the clone of the other paper pipelines.
    seed: 5053108074922798430
  lstm:
    uses: model/lstm
    seed: 8636995840535830271
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      hidden: 128
  hill-climb:
    uses: optimiser/hill-climb
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      verify: &verify
        uses: solver/ib-lbm
        config:
          grid:
            cells_per_length: 128
            refined_patch: [1.8, 1.6]
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
      verify_budget: 4
      cycles: 3
      transient_cycles: 1
      budget: 150
      search: &box
        bound: 0.05
  cmaes:
    uses: optimiser/cmaes
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      verify: *verify
      verify_budget: 4
      cycles: 3
      transient_cycles: 1
      budget: 150
      search: *box
  bgps-tangent:
    uses: optimiser/bgps-ppo
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      verify: *verify
      verify_budget: 4
      search: *box
      env:
        action: tangent
        cycles: 3
        transient_cycles: 1
        decisions_per_cycle: 1
        tangent_step: 0.25
      ppo:
        n_steps: 6
        n_envs: 2
        batch_size: 12
        n_epochs: 10
        learning_rate: 0.003
        gamma: 1.0
        gae_lambda: 1.0
        log_std_init: -0.5
      iterations: 8
      updates_per_iteration: 6
      min_updates: 6
  bgps-joints:
    uses: optimiser/bgps-ppo
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      verify: *verify
      verify_budget: 4
      search: *box
      env:
        action: joints
        cycles: 3
        transient_cycles: 1
        control_steps_per_cycle: 10
        residual_scale: 0.04
      ppo:
        n_steps: 60
        n_envs: 2
        batch_size: 120
        n_epochs: 10
        learning_rate: 0.003
        gamma: 1.0
        gae_lambda: 1.0
        log_std_init: -0.5
      iterations: 8
      updates_per_iteration: 6
      min_updates: 6
  compare:
    uses: analysis/optimiser-comparison
    inputs:
      results: [hill-climb.gait, cmaes.gait, bgps-tangent.gait, bgps-joints.gait]
