# Baseline Guided Policy Search from the larva gait, in gait coordinates (as bgps-tangent of
# compare-optimisers.yaml): on the CFD clone (a 3-layer LSTM trained on the shared CFD dataset, as in
# clone-models) PPO sets the gait parameters once per cycle within the clone's training range (+-5% of each
# parameter's scale); the gait of its mean-action episode's last cycle (which the fitter recovers exactly) is
# searched along on the clone, and the best point becomes the new baseline only if the IB-LBM (128 cells/L, refined)
# confirms it (at most 4 CFD rollouts). Objective: the displacement over cycles 2-3 of 3. The paper's joint
# residuals: -s bgps.env.action=joints (see bgps-joints in compare-optimisers.yaml for its settings).
# Small by default (8 iterations of 6 PPO updates); larger with e.g.
#   -s bgps.iterations=20 -s bgps.verify_budget=10
#   cargo wriggler run pipelines/paper/bgps.yaml
#   cargo wriggler query "SELECT iteration, kind, episode, displacement, baseline_return FROM episodes WHERE kind = 'deterministic'"
#   cargo wriggler query "SELECT iteration, episode_objective, fitted_objective, opposite_objective, verified_objective, accepted FROM bgps_candidates"
#   cargo wriggler query "SELECT evaluation, role, solver, objective, accepted FROM optimiser WHERE step = 'bgps'"
name: bgps
description: BGPS-PPO on the LSTM clone, improvements verified in the IB-LBM
seed: 0
include: dataset.yaml
steps:
  lstm:
    uses: model/lstm
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      hidden: 128
  bgps:
    uses: optimiser/bgps-ppo
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      verify:
        uses: solver/ib-lbm
        config:
          grid:
            cells_per_length: 128
            refined_patch: [1.8, 1.6]
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
      verify_budget: 4
      search:
        bound: 0.05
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
