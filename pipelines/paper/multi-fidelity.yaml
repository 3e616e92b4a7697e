# Multi-fidelity that pays off? Three routes from the larva gait to a better swimmer, in a search box of +-20%
# of each parameter's scale (four times the clone's training range), on one budget of CFD rollouts counted
# the same way for all (the shared 32-gait dataset's included):
#   - trust-region: optimiser/trust-region, CMA-ES on the clone (the 3x128 LSTM of compare-optimisers) inside
#     a trust region (initially +-10%) around the best gait the IB-LBM has confirmed, each proposal and 2 gaits
#     around it run in the IB-LBM, the radius resized by how well the clone predicted the IB-LBM's gain, the
#     clone fine-tuned on every new CFD rollout (20 epochs at a third of its training rate);
#   - cmaes-cfd: CMA-ES directly on the IB-LBM, the whole budget its own;
#   - cmaes-clone: CMA-ES on the fixed clone, each new best confirmed in the IB-LBM (4 checks): today's route.
# The objective is the displacement over the second cycle of a 2-cycle rollout from rest, in the IB-LBM at 128
# cells per body length on a refined patch; `resolutions` runs the start and the three results again at 128 and
# 192 cells per body length (README, "The paper pipelines' resolution").
# One run per seed (the dataset and the clone are shared with the other paper pipelines):
#   cargo wriggler run pipelines/paper/multi-fidelity.yaml --multirun
#   cargo wriggler report 'multi-fidelity-*' -o pipelines/paper/figures/multi-fidelity-128
#   cargo wriggler query "SELECT run, iteration, radius, proposal_clone, proposal_cfd, clone_error, accepted, best_cfd, cfd_spent FROM trust_region ORDER BY run, iteration"
# A budget of 45 CFD rollouts (13 beyond the dataset) takes about 30 minutes per seed on 2 cores (measured, seed
# 1 on an idle machine: trust-region 9 min, cmaes-cfd 14, the 192 cells/L check 5, cmaes-clone 2; seed 0 beside
# other work 73 min). A larger budget is `-s trust-region.budget=300 -s cmaes-cfd.budget=300` (hours per seed).
name: multi-fidelity
description: trust-region (CMA-ES on a clone refined in the IB-LBM) vs CMA-ES on the IB-LBM vs CMA-ES on the fixed clone, one CFD budget, +-20% box, over seeds
seed: 0
sweep:
  seed: "range(0, 3)"
include: dataset.yaml
steps:
  dataset:
    # The seeds a run with seed 0 derives for `dataset` and `lstm` (as in compare-optimisers): every run of
    # the sweep shares the dataset and the clone of the other paper pipelines.
    seed: 5053108074922798430
  lstm:
    uses: model/lstm
    seed: 8636995840535830271
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      hidden: 128
  cmaes-clone:
    uses: optimiser/cmaes
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      verify: &cfd
        uses: solver/ib-lbm
        config:
          grid:
            cells_per_length: 128
            refined_patch: [1.8, 1.6]
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
      verify_budget: 4
      cycles: 2
      transient_cycles: 1
      budget: 150
      search: &box
        bound: 0.2
  trust-region:
    uses: optimiser/trust-region
    inputs:
      gait: gait.gait
      model: lstm.model
      dataset: dataset.dataset
    config:
      truth: *cfd
      inner:
        uses: optimiser/cmaes
        budget: 100
      budget: 45
      samples: 2
      spread: 0.5
      radius:
        initial: 0.1
      fine_tune:
        epochs: 20
        learning_rate: 0.0003
      cycles: 2
      transient_cycles: 1
      search: *box
  cmaes-cfd:
    uses: optimiser/cmaes
    inputs:
      gait: gait.gait
    config:
      solver: *cfd
      cycles: 2
      transient_cycles: 1
      budget: 45
      search: *box
  compare:
    uses: analysis/optimiser-comparison
    inputs:
      results: [cmaes-clone.gait, trust-region.gait, cmaes-cfd.gait]
  resolutions:
    uses: analysis/resolution-gain
    inputs:
      gait: gait.gait
      results: [cmaes-clone.gait, trust-region.gait, cmaes-cfd.gait]
    config:
      solver: *cfd
      cells_per_length: [128, 192]
      names: [cmaes-clone, trust-region, cmaes-cfd]
      cycles: 2
      transient_cycles: 1
