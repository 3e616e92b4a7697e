# The paper's hypothesis, tested: does RL-guided search (BGPS-PPO) need fewer simulations per improvement
# than hill climbing? BGPS, finite-difference hill climbing and CMA-ES start from the larva gait on the CFD
# clone (the LSTM of clone-models, on the shared CFD dataset); each reports the displacement reached against
# the rollouts it spent and the wall time, and each one's final gait is checked in the IB-LBM at 48 cells/L
# (hill climbing and CMA-ES check their best gait at the end; BGPS checks every improvement before accepting
# it). Every search stays within the clone's training range (+-5% of each parameter's scale; BGPS residuals of
# at most 0.04 rad, about 5% of the peak angle): outside it the clone's errors are what gets optimised.
# Small by default (150 rollouts for the black-box searches, 5 BGPS iterations); full size with e.g.
#   -s steps.hill-climb.config.budget=600 -s steps.cmaes.config.budget=600 -s steps.bgps.config.iterations=20
#   cargo wriggler run pipelines/paper/compare-optimisers.yaml
#   cargo wriggler query "SELECT step, max(evaluation) AS rollouts, max(best) AS best FROM optimiser WHERE role = 'candidate' GROUP BY step"
name: compare-optimisers
description: BGPS-PPO vs hill climbing vs CMA-ES from the larva gait, on the clone, verified in the IB-LBM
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
  hill-climb:
    uses: optimiser/hill-climb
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
      cycles: 2
      budget: 150
      search:
        bound: 0.05
  cmaes:
    uses: optimiser/cmaes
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
      cycles: 2
      budget: 150
      search:
        bound: 0.05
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
  compare:
    uses: analysis/optimiser-comparison
    inputs:
      results: [hill-climb.gait, cmaes.gait, bgps.gait]
