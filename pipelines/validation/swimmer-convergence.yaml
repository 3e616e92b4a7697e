# Swimming speed of the default larva gait against resolution: the same 3-cycle rollout at 48, 64 and 96 cells
# per body length (water, Re_f = L^2 f / nu = 245), one run per resolution, each summarised from the lake.
#   cargo wriggler run pipelines/validation/swimmer-convergence.yaml --multirun
#   cargo wriggler query "SELECT solver, cycles, displacement, displacement / cycles AS per_cycle, mean_speed FROM rollouts"
# Add 128 and 192 (about 2.5 and 8.5 minutes on 2 cores) with
#   -s steps.sim.config.solver.grid.cells_per_length=48,64,96,128,192 --multirun
name: swimmer-convergence
description: larva swimming speed at 48, 64 and 96 cells per body length
seed: 0
sweep:
  steps.sim.config.solver.grid.cells_per_length: [48, 64, 96]
steps:
  gait:
    uses: gait/parametric
  sim:
    uses: solver/ib-lbm
    inputs:
      gait: gait.gait
    config:
      cycles: 3
      solver:
        record:
          frames_per_cycle: 50
          vorticity_per_cycle: 4
          vorticity_stride: 4
  summary:
    uses: analysis/summary
    inputs:
      rollouts: sim.rollouts
