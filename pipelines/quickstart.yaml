# The quickstart: the project's larva gait swimming freely in the IB-LBM CFD on a coarse grid (48 cells per body
# length, 2 gait cycles, about 15 seconds on 2 cores), with outline, surface forces and vorticity written to the lake
# and a summary read back from it.
#   cargo wriggler run pipelines/quickstart.yaml
#   cargo wriggler run pipelines/quickstart.yaml -s sim.solver.grid.cells_per_length=64
#   cargo wriggler query "SELECT rollout_id, status, displacement, mean_speed FROM rollouts"
name: quickstart
description: larva gait in the IB-LBM CFD (coarse grid), written to the lake and summarised
seed: 0
steps:
  gait:
    uses: gait/parametric
    description: the project's default larva gait (see GaitParams::larva_default)
  sim:
    uses: solver/ib-lbm
    inputs:
      gait: gait.gait
    config:
      cycles: 2
      solver:
        grid:
          cells_per_length: 48
          domain: [5.0, 4.0]
        record:
          frames_per_cycle: 50
          vorticity_per_cycle: 10
          vorticity_stride: 2
  summary:
    uses: analysis/summary
    inputs:
      rollouts: sim.rollouts
    config:
      print: true
