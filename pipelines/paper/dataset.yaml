# The CFD dataset every paper pipeline trains its clone on, defined once: the larva gait and 32 gaits around
# it in the IB-LBM. The other pipelines under pipelines/paper/ and pipelines/paper.yaml include this file
# (`include: dataset.yaml`) and add their steps; a value they set under `steps.dataset` overrides this one.
# The IB-LBM runs at 128 cells per body length on a refined patch (README, "The paper pipelines' resolution";
# the earlier 48 cells: -s 'steps.*.config.*.config.grid.cells_per_length=48' -s 'steps.*.config.*.config.grid.refined_patch=null').
# Run alone, it fills the lake with the dataset (42 min on 2 cores; every including pipeline reuses it):
#   cargo wriggler run pipelines/paper/dataset.yaml
name: paper-dataset
description: the paper pipelines' shared CFD dataset, 32 gaits around the larva gait at 128 cells/L on a refined patch
seed: 0
steps:
  gait:
    uses: gait/parametric
  dataset:
    uses: dataset/cfd-sweep
    description: 32 gaits within +-5% of the larva gait (Latin hypercube, omega fixed), 3 cycles each in the IB-LBM at 128 cells/L on a refined patch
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
            cells_per_length: 128
            refined_patch: [1.6, 1.4]
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
