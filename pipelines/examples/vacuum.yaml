# The larva gait in vacuum (no fluid: solver/kinematic), summarised from the lake. Runs in well under a second,
# which makes it the pipeline the test suite exercises the runner, the lake and the CLI with.
#   cargo wriggler run pipelines/examples/vacuum.yaml
#   cargo wriggler run pipelines/examples/vacuum.yaml -s sim.cycles=1,2,3 --multirun
name: vacuum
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
