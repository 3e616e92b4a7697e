# The multi-fidelity loop in about a minute: a small LSTM clone trained on the committed dataset (as in
# clone-quick), then optimiser/trust-region with CMA-ES on the clone inside a trust region, each proposal and
# a sample around it confirmed in a coarse IB-LBM (24 cells per body length), the clone fine-tuned on every
# new CFD rollout; the start and the result run again at two resolutions.
# Too coarse to mean anything about swimming (see pipelines/paper/multi-fidelity.yaml); this shows the
# plumbing and serves the tests.
#   cargo wriggler run pipelines/examples/trust-region-quick.yaml
#   cargo wriggler query "SELECT iteration, radius, next_radius, proposal_clone, proposal_cfd, ratio, accepted, best_cfd, cfd_spent FROM trust_region"
name: trust-region-quick
description: trust-region search on a small clone, confirmed in a coarse IB-LBM, the clone refined as it goes
seed: 0
steps:
  gait:
    uses: gait/parametric
  lstm:
    uses: model/lstm
    config:
      dataset: datasets/larva-small
      layers: 1
      hidden: 32
      training:
        epochs: 20
        device: cpu
  search:
    uses: optimiser/trust-region
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      truth:
        uses: solver/ib-lbm
        config: &coarse
          grid:
            cells_per_length: 24
          time:
            max_lattice_speed: 0.08
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
      inner:
        uses: optimiser/cmaes
        budget: 16
      # The 8 gaits of the dataset, the start's check, then 2 iterations of a proposal and a sample.
      budget: 13
      samples: 1
      radius:
        initial: 0.1
      fine_tune:
        epochs: 5
      cycles: 1
      transient_cycles: 0
      search:
        vary: [p01, p02, p07, p08]
        bound: 0.2
  resolutions:
    uses: analysis/resolution-gain
    inputs:
      gait: gait.gait
      results: [search.gait]
    config:
      solver:
        uses: solver/ib-lbm
        config: *coarse
      cells_per_length: [24, 28]
      names: [trust-region]
      cycles: 1
      transient_cycles: 0
