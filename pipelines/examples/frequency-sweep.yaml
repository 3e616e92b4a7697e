# An ablation written as a sweep: three beat frequencies x two body resolutions = six runs.
#   cargo wriggler run pipelines/examples/frequency-sweep.yaml --multirun
name: frequency-sweep
seed: 1
sweep:
  steps.gait.config.omega: [20.0, 31.4159, 40.0]
  steps.sim.config.solver.body.segments: "range(10, 14, 2)"
steps:
  gait:
    uses: gait/parametric
  sim:
    uses: solver/kinematic
    inputs: {gait: gait.gait}
    config:
      cycles: 1
