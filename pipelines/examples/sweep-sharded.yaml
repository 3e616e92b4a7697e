# A CFD sweep to spread over a cluster: 8 gaits (+-5% around the larva gait) through a coarse IB-LBM (40 cells
# per body length, one cycle each, about 3 s per rollout on one core), then a small LSTM trained on them. On one machine:
#   cargo wriggler run pipelines/examples/sweep-sharded.yaml
# On Slurm, the 8 rollouts dealt to 4 array tasks, the training after them (see the README's cluster section):
#   cargo wriggler submit pipelines/examples/sweep-sharded.yaml --slurm --array 4
# By hand, the same parts:
#   cargo wriggler run pipelines/examples/sweep-sharded.yaml --prepare-shards
#   cargo wriggler run pipelines/examples/sweep-sharded.yaml --shard 0/4     # ... up to 3/4, anywhere
#   cargo wriggler run pipelines/examples/sweep-sharded.yaml --after-shards 4
name: sweep-sharded
description: 8-gait coarse CFD sweep (shardable) and a small LSTM on it
seed: 3
steps:
  gait:
    uses: gait/parametric
  sweep:
    uses: dataset/cfd-sweep
    inputs:
      gait: gait.gait
    config:
      sampling:
        method: latin_hypercube
        samples: 8
        relative_range: 0.05
      split:
        validation: 0.125
        test: 0.125
      cycles: 1
      parallel: 1
      solver:
        uses: solver/ib-lbm
        config:
          grid:
            cells_per_length: 40
          record:
            frames_per_cycle: 20
            vorticity_per_cycle: 0
  lstm:
    uses: model/lstm
    inputs:
      dataset: sweep.dataset
    config:
      layers: 1
      hidden: 16
      training:
        epochs: 2
        device: cpu
