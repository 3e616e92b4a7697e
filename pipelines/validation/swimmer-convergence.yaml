# Swimming speed of the default larva gait against resolution: the same 3-cycle rollout from rest at 48, 64
# and 96 cells per body length (water, Re_f = L^2 f / nu = 245), each gait period's displacement and the net
# one, the change from each resolution to the next, the observed order and the Richardson estimate of the
# converged value from the three finest (analysis/convergence: a Markdown report and the `convergence` table).
#   cargo wriggler run pipelines/validation/swimmer-convergence.yaml
#   cargo wriggler query "SELECT cells_per_length, quantity, value, change_to_finer, extrapolated, \"order\", error_to_extrapolated FROM convergence ORDER BY quantity, cells_per_length"
# Add 128 and 192 (the five resolutions take about 9 minutes on 2 cores, two rollouts at a time) with
#   -s 'steps.convergence.config.cells_per_length=[48, 64, 96, 128, 192]'
# and change the solver with e.g. -s steps.convergence.config.solver.config.ib.method=conjugate-gradient.
# With grid refinement around the swimmer (64-256 cells per body length in about 10 minutes on 2 cores):
#   -s 'steps.convergence.config.solver.config.grid.refined_patch=[1.6, 1.4]' -s 'steps.convergence.config.cells_per_length=[64, 96, 128, 192, 256]'
name: swimmer-convergence
description: larva swimming speed at 48, 64 and 96 cells per body length, its order and extrapolation
seed: 0
steps:
  gait:
    uses: gait/parametric
  convergence:
    uses: analysis/convergence
    inputs:
      gait: gait.gait
    config:
      cells_per_length: [48, 64, 96]
      cycles: 3
      solver:
        uses: solver/ib-lbm
        config:
          record:
            frames_per_cycle: 50
            vorticity_per_cycle: 4
            vorticity_stride: 4
