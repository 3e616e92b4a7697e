# The paper's loop: Baseline Guided Policy Search from the larva gait. PPO adds joint-angle residuals to the
# baseline on the CFD clone (a 3-layer LSTM trained on the shared CFD dataset, as in clone-models) until the
# augmented policy beats the baseline; its angles over the last period are fitted back to the 12 parameters;
# the fitted gait becomes the new baseline only if the clone and then the IB-LBM (48 cells/L) confirm that it
# swims further. Residuals stay within the clone's training range (0.04 rad, about 5% of the peak angle).
# Small by default (5 iterations of 5 to 20 PPO updates of 400 steps); full size with e.g.
#   -s steps.bgps.config.iterations=20 -s steps.bgps.config.updates_per_iteration=100
#   cargo wriggler run pipelines/paper/bgps.yaml
#   cargo wriggler query "SELECT iteration, kind, episode, return, baseline_return FROM episodes WHERE kind = 'deterministic'"
#   cargo wriggler query "SELECT evaluation, role, solver, objective, accepted FROM optimiser WHERE step = 'bgps'"
name: bgps
description: BGPS-PPO on the LSTM clone, improvements verified in the IB-LBM
seed: 0
steps:
  gait:
    uses: gait/parametric
  dataset:
    uses: dataset/cfd-sweep
    description: 32 gaits within +-5% of the larva gait (Latin hypercube, omega fixed), 3 cycles each in the IB-LBM at 48 cells/L
    inputs:
      gait: gait.gait
    config:
      sampling:
        method: latin_hypercube
        samples: 32
        relative_range: 0.05
      split:
        validation: 0.2
        test: 0.2
      cycles: 3
      solver:
        uses: solver/ib-lbm
        config:
          grid:
            cells_per_length: 48
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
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
            cells_per_length: 48
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
      env:
        cycles: 2
        control_steps_per_cycle: 20
        residual_scale: 0.04
      iterations: 5
      updates_per_iteration: 20
      min_updates: 5
