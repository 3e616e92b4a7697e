# The paper's experiments end to end, ending with the report (figures as PNG + SVG, and report.md):
#   1. the CFD validation ladder (Taylor-Green, Poiseuille, DFG 2D-1 at D = 10 and 20 cells with markers on and
#      retracted into the surface, towed cylinder);
#   2. a CFD dataset of 32 gaits around the larva gait, and the clone comparison LSTM vs RNN vs ResNet;
#   3. the LSTM depth study (1, 2, 3, 5 and 8 layers);
#   4. the clone against the CFD on a held-out gait (trajectory error, speed-up);
#   5. hill climbing, CMA-ES and BGPS-PPO (joint residuals and gait coordinates) on the clone, gains confirmed
#      in the CFD;
#   6. the larva gait in the CFD with vorticity (the outline and wake figures);
#   7. analysis/report over all of it.
# Steps share their configuration (and so the step and rollout caches) with pipelines/paper/*.yaml and
# pipelines/quickstart.yaml: whatever those already computed is reused.
#   cargo wriggler run pipelines/paper.yaml          # small scale; hours on 2 cores from an empty lake (the dataset alone 42 min)
#   ls lake/runs/paper-*/reports/report/             # report.md and the figures
# At the paper's scale, e.g.:
#   -s dataset.sampling.samples=256
#   -s lstm.training.epochs=2000 -s dfg.cells_per_diameter=[10,20,40] -s dfg-retracted.cells_per_diameter=[10,20,40]
#   -s bgps-tangent.iterations=20 -s bgps-joints.iterations=20
name: paper
description: the paper's experiments (validation, clone models and depth, clone vs CFD, optimisers) and the report
seed: 0
include: paper/dataset.yaml
steps:
  # 1. CFD validation
  taylor-green:
    uses: analysis/lbm-validation
    config:
      case: taylor-green
      resolutions: [32, 64, 128]
      tau: 0.8
      reynolds: 10
      decay_fraction: 0.5
  poiseuille:
    uses: analysis/lbm-validation
    config:
      case: poiseuille
      ny: 32
      taus: [0.6, 0.8, 1.0, 1.5]
      magic: 0.1875
      max_velocity: 0.05
  dfg:
    uses: analysis/lbm-validation
    config:
      case: dfg-2d-1
      cells_per_diameter: [10, 20]
      max_velocity: 0.075
      tolerance: 1.0e-5
      max_time: 150
  dfg-retracted:
    uses: analysis/lbm-validation
    description: markers 0.5 lattice spacings inside the surface (effective-diameter correction)
    config:
      case: dfg-2d-1
      cells_per_diameter: [10, 20]
      max_velocity: 0.075
      tolerance: 1.0e-5
      max_time: 150
      ib:
        retraction: 0.5
  towed-cylinder:
    uses: analysis/lbm-validation
    config:
      case: towed-cylinder
      cells_per_diameter: 20
      reynolds: 30
      velocity: 0.04
      domain: [8, 4]
      duration: 4
      tolerance: 0.03

  # 2. clone models (as pipelines/paper/clone-models.yaml) on the dataset of paper/dataset.yaml, included above
  lstm:
    uses: model/lstm
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      hidden: 128
  rnn:
    uses: model/rnn
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      hidden: 128
  resnet:
    uses: model/resnet
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      width: 256
      history: 3
  clone-models:
    uses: analysis/clone-report
    inputs:
      models: [lstm.model, rnn.model, resnet.model]

  # 3. LSTM depth (as pipelines/paper/clone-depth.yaml, whose `lstm` step seed these share)
  depth-1:
    uses: model/lstm
    seed: 8636995840535830271
    inputs:
      dataset: dataset.dataset
    config:
      layers: 1
      hidden: 64
      training:
        epochs: 150
        patience: 30
  depth-2:
    uses: model/lstm
    seed: 8636995840535830271
    inputs:
      dataset: dataset.dataset
    config:
      layers: 2
      hidden: 64
      training:
        epochs: 150
        patience: 30
  depth-3:
    uses: model/lstm
    seed: 8636995840535830271
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      hidden: 64
      training:
        epochs: 150
        patience: 30
  depth-5:
    uses: model/lstm
    seed: 8636995840535830271
    inputs:
      dataset: dataset.dataset
    config:
      layers: 5
      hidden: 64
      training:
        epochs: 150
        patience: 30
  depth-8:
    uses: model/lstm
    seed: 8636995840535830271
    inputs:
      dataset: dataset.dataset
    config:
      layers: 8
      hidden: 64
      training:
        epochs: 150
        patience: 30
  clone-depth:
    uses: analysis/clone-report
    inputs:
      models: [depth-1.model, depth-2.model, depth-3.model, depth-5.model, depth-8.model]

  # 4. the clone against the CFD
  clone-vs-cfd:
    uses: analysis/clone-vs-cfd
    inputs:
      model: lstm.model
    config:
      cycles: 3
      tolerance: 0.05

  # 5. optimisers (as pipelines/paper/compare-optimisers.yaml with seed 0)
  hill-climb:
    uses: optimiser/hill-climb
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      verify:
        uses: solver/ib-lbm
        config:
          grid:
            cells_per_length: 128
            refined_patch: [1.8, 1.6]
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
      verify_budget: 4
      cycles: 3
      transient_cycles: 1
      budget: 150
      search:
        bound: 0.05
  cmaes:
    uses: optimiser/cmaes
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      verify:
        uses: solver/ib-lbm
        config:
          grid:
            cells_per_length: 128
            refined_patch: [1.8, 1.6]
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
      verify_budget: 4
      cycles: 3
      transient_cycles: 1
      budget: 150
      search:
        bound: 0.05
  bgps-tangent:
    uses: optimiser/bgps-ppo
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      verify:
        uses: solver/ib-lbm
        config:
          grid:
            cells_per_length: 128
            refined_patch: [1.8, 1.6]
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
      verify_budget: 4
      search:
        bound: 0.05
      env:
        action: tangent
        cycles: 3
        transient_cycles: 1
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
      iterations: 8
      updates_per_iteration: 6
      min_updates: 6
  bgps-joints:
    uses: optimiser/bgps-ppo
    inputs:
      gait: gait.gait
      model: lstm.model
    config:
      solver:
        uses: solver/surrogate
      verify:
        uses: solver/ib-lbm
        config:
          grid:
            cells_per_length: 128
            refined_patch: [1.8, 1.6]
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
      verify_budget: 4
      search:
        bound: 0.05
      env:
        action: joints
        cycles: 3
        transient_cycles: 1
        control_steps_per_cycle: 10
        residual_scale: 0.04
      ppo:
        n_steps: 60
        n_envs: 2
        batch_size: 120
        n_epochs: 10
        learning_rate: 0.003
        gamma: 1.0
        gae_lambda: 1.0
        log_std_init: -0.5
      iterations: 8
      updates_per_iteration: 6
      min_updates: 6
  optimisers:
    uses: analysis/optimiser-comparison
    inputs:
      results: [hill-climb.gait, cmaes.gait, bgps-tangent.gait, bgps-joints.gait]

  # 6. the larva gait in the CFD with vorticity (as pipelines/quickstart.yaml)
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

  # 7. the report
  report:
    uses: analysis/report
    inputs:
      after:
        - taylor-green.report
        - poiseuille.report
        - dfg.report
        - dfg-retracted.report
        - towed-cylinder.report
        - clone-models.report
        - clone-depth.report
        - clone-vs-cfd.report
        - optimisers.report
        - summary.report
