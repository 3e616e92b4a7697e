# Which optimiser belongs inside the trust region? The loop of multi-fidelity.yaml (the same +-20% box,
# budget of 45 CFD rollouts counting the shared 32-gait dataset's, radius, samples and fine-tuning) with the
# paper's two methods inside it instead of CMA-ES:
#   - trust-region-bgps: BGPS, PPO acting on the gait parameters (tangent actions, one per cycle, a unit
#     action a quarter of the trust radius) on the clone, 3 BGPS iterations of 6 updates per loop iteration,
#     each fitted step line-searched on the clone; the loop's CFD confirms;
#   - trust-region-hc: hill climbing, the paper's baseline.
# Both have 100 clone rollouts per loop iteration, as CMA-ES has in multi-fidelity.yaml (whose
# `trust-region` step is the CMA-ES row of this comparison). The clone is the shipped 3x128 LSTM
# (datasets/paper-128/lstm-3x128, the `lstm` step of multi-fidelity.yaml: same dataset, same seed), so this
# pipeline trains none. The truth is the IB-LBM at 128 cells per body length on a refined patch; `resolutions`
# runs the start and both results again at 128 and 192. The README's numbers were measured at 48 and 96 cells
# with the 48-cell clone (README, "The paper pipelines' resolution", for the overrides).
#   cargo wriggler run pipelines/paper/trust-region-inner.yaml --multirun -s 'seed=range(0,5)'   # README: seeds 0-4
#   cargo wriggler query "SELECT run, step, iteration, radius, proposal_clone, proposal_cfd, clone_error, accepted, best_cfd, cfd_spent FROM trust_region ORDER BY run, step, iteration"
# At 48 cells about 6-15 minutes per seed on 2 cores once the dataset is in the lake (pipelines/paper/dataset.yaml,
# 42 min; shared with every paper pipeline); at 128 cells each CFD rollout takes about 100 s on one core.
name: trust-region-inner
description: the trust-region loop of multi-fidelity.yaml with BGPS and with hill climbing inside, confirmed in the IB-LBM at 128 and 192 cells/L on a refined patch
seed: 0
sweep:
  seed: "range(0, 2)"
include: dataset.yaml
steps:
  dataset:
    # The seed a run with seed 0 derives for `dataset` (as in multi-fidelity.yaml): every run shares it.
    seed: 5053108074922798430
  trust-region-bgps:
    uses: optimiser/trust-region
    inputs:
      gait: gait.gait
      dataset: dataset.dataset
    config:
      clone: &clone
        uses: solver/surrogate
        config:
          model: datasets/paper-128/lstm-3x128
      truth: &cfd
        uses: solver/ib-lbm
        config:
          grid:
            cells_per_length: 128
            refined_patch: [1.8, 1.6]
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
      inner:
        uses: optimiser/bgps-ppo
        budget: 100
        algorithm:
          env:
            action: tangent
            decisions_per_cycle: 1
            tangent_step: 0.25
          ppo:
            n_steps: 6
            n_envs: 2
            batch_size: 12
            n_epochs: 10
            learning_rate: 0.003
            gamma: 1.0
            gae_lambda: 1.0
            log_std_init: -0.5
          iterations: 3
          updates_per_iteration: 6
          min_updates: 6
      budget: 45
      samples: 2
      spread: 0.5
      radius: &radius
        initial: 0.1
      fine_tune: &fine_tune
        epochs: 20
        learning_rate: 0.0003
      cycles: 2
      transient_cycles: 1
      search: &box
        bound: 0.2
  trust-region-hc:
    uses: optimiser/trust-region
    inputs:
      gait: gait.gait
      dataset: dataset.dataset
    config:
      clone: *clone
      truth: *cfd
      inner:
        uses: optimiser/hill-climb
        budget: 100
      budget: 45
      samples: 2
      spread: 0.5
      radius: *radius
      fine_tune: *fine_tune
      cycles: 2
      transient_cycles: 1
      search: *box
  resolutions:
    uses: analysis/resolution-gain
    inputs:
      gait: gait.gait
      results: [trust-region-bgps.gait, trust-region-hc.gait]
    config:
      solver: *cfd
      cells_per_length: [128, 192]
      names: [trust-region-bgps, trust-region-hc]
      cycles: 2
      transient_cycles: 1
