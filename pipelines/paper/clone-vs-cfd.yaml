# The clone as a solver against the CFD on gaits it never saw: a 3-layer LSTM trained on the CFD dataset, then
# solver/surrogate and solver/ib-lbm on the dataset's test gaits for 3 cycles from rest: displacement per cycle
# and heading after 1 and 3 cycles (poses interpolated at the cycle boundaries), the floor under them (the
# surrogate's stepping fed the CFD's recorded forces), and the wall time of one rollout of each, side by side.
#   cargo wriggler run pipelines/paper/clone-vs-cfd.yaml
#   cargo wriggler query "SELECT gait, quantity, cycles, cfd, surrogate, error, within FROM surrogate_accuracy"
# Larger: three Latin hypercubes of 160 gaits (480; the first 160 are the 160-gait dataset, so that one's
# rollouts are reused; the 160 took 32 min of CFD on 2 cores, the 480 about two hours), then about 30 min of training:
#   cargo wriggler run pipelines/paper/clone-vs-cfd.yaml -s steps.dataset.config.sampling.samples=160 \
#     -s steps.dataset.config.sampling.batches=3 -s steps.lstm.config.training.batch_size=8 \
#     -s steps.lstm.config.training.learning_rate=0.002 -s steps.lstm.config.training.learning_rate_decay=0.5 \
#     -s steps.lstm.config.training.decay_patience=8 -s steps.lstm.config.training.epochs=200 \
#     -s steps.lstm.config.training.patience=30
# With `-s steps.lstm.config.training.loss.drift=30` (and epochs=250) this gave the best paths measured: 2.6%
# mean displacement error in the first cycle, 7.5% in the third (README). Whole sequences
# (`-s steps.lstm.config.training.tbptt=0`) took the third cycle from 11.0% to 8.7% on 160 gaits and from 7.5%
# to 7.0% on 480; with `-s steps.lstm.config.training.mirror=true` as well (epochs=150, about 37 min of training)
# 6.6% (median 4.7%) and 0.10 rad of heading after 3 cycles; with `-s steps.lstm.seed=1` to `4` instead,
# 5.1% to 7.3%, and the five as an ensemble (pipelines/paper/clone-ensemble.yaml) 4.2%. Add
# `-s steps.lstm.config.training.weight_average=0.995` to keep the moving average of the weights; the other
# clone options beyond the paper are `training.motion` and `training.mirror`.
name: clone-vs-cfd
description: solver/surrogate (LSTM clone) vs solver/ib-lbm on held-out gaits
seed: 0
steps:
  gait:
    uses: gait/parametric
  dataset:
    uses: dataset/cfd-sweep
    description: 32 gaits within +-5% of the larva gait (Latin hypercube, omega fixed), 3 cycles each in the IB-LBM at 48 cells/L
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
            cells_per_length: 48
          record:
            frames_per_cycle: 40
            vorticity_per_cycle: 0
  lstm:
    uses: model/lstm
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      hidden: 128
  compare:
    uses: analysis/clone-vs-cfd
    inputs:
      model: lstm.model
    config:
      cycles: 3
      tolerance: 0.05
