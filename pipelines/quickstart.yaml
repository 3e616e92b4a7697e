# The quickstart: the project's larva gait, simulated by the kinematic (vacuum) solver, summarised from the lake.
#   cargo wriggler run pipelines/quickstart.yaml
#   cargo wriggler run pipelines/quickstart.yaml -s sim.cycles=1,2,3 --multirun
name: quickstart
description: larva gait in vacuum, written to the lake and summarised
seed: 0
steps:
  gait:
    uses: gait/parametric
    description: the project's default larva gait (see GaitParams::larva_default)
  sim:
    uses: solver/kinematic
    inputs:
      gait: gait.gait
    config:
      cycles: 2
      solver:
        steps_per_cycle: 200
        record_every: 4
  summary:
    uses: analysis/summary
    inputs:
      rollouts: sim.rollouts
    config:
      print: true
