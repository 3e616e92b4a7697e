# The small force dataset committed under datasets/larva-small for tests and quick clone experiments: 8 gaits
# (Latin hypercube, +-10% around the larva gait, omega fixed) through the IB-LBM at 48 cells per body length,
# 2 cycles each from rest, 40 frames per cycle; split 6 / 1 / 1 by gait. Regenerate (about 2 minutes) with
#   cargo wriggler run pipelines/datasets/larva-small.yaml
name: larva-small
description: small larva force dataset (IB-LBM, 48 cells/L, 8 gaits x 2 cycles) for tests
seed: 1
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
        relative_range: 0.1
      split:
        validation: 0.125
        test: 0.125
      cycles: 2
      solver:
        uses: solver/ib-lbm
        config:
          grid:
            cells_per_length: 48
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
      output: datasets/larva-small
