# The clone as a solver against the CFD on gaits it never saw: a 3-layer LSTM trained on the CFD dataset, then
# solver/surrogate and solver/ib-lbm on the dataset's test gaits for 3 cycles from rest: displacement per cycle
# and heading after 1 and 3 cycles (poses interpolated at the cycle boundaries), the floor under them (the
# surrogate's stepping fed the CFD's recorded forces), and the wall time of one rollout of each, side by side.
#   cargo wriggler run pipelines/paper/clone-vs-cfd.yaml
#   cargo wriggler query "SELECT gait, quantity, cycles, cfd, surrogate, error, within FROM surrogate_accuracy"
# The clone's training settings are the best measured (README): whole sequences with the drift term at weight
# 30, the mirrored training gaits, batch 8, rate 2e-3 halved after 8 epochs without a better validation loss,
# 150 epochs. Without them (the paper's loss on 40-frame windows, `model/lstm`'s defaults) the paths were 2 to
# 3 times worse. Larger: three Latin hypercubes of 160 gaits (480; the first 160 are the 160-gait dataset, so
# that one's rollouts are reused; the 160 took 32 min of CFD on 2 cores, the 480 about two hours), then about
# 37 min of training:
#   cargo wriggler run pipelines/paper/clone-vs-cfd.yaml -s steps.dataset.config.sampling.samples=160 \
#     -s steps.dataset.config.sampling.batches=3
# That gave 3.1% mean displacement error in the first cycle and 6.6% (median 4.7%) in the third; with
# `-s steps.lstm.seed=1` to `4` instead, 5.1% to 7.3%; the five as an ensemble
# (pipelines/paper/clone-ensemble.yaml) 4.2%, and one clone distilled from them
# (pipelines/paper/clone-distilled.yaml) 4.3% and 4.8% for two seeds. Other options: `training.motion`,
# `training.weight_average`, `training.tbptt` (README).
name: clone-vs-cfd
description: solver/surrogate (LSTM clone) vs solver/ib-lbm on held-out gaits
seed: 0
include: dataset.yaml
steps:
  lstm:
    uses: model/lstm
    inputs:
      dataset: dataset.dataset
    config:
      layers: 3
      hidden: 128
      training:
        epochs: 150
        batch_size: 8
        learning_rate: 0.002
        learning_rate_decay: 0.5
        decay_patience: 8
        patience: 40
        tbptt: 0
        mirror: true
        loss:
          drift: 30
  compare:
    uses: analysis/clone-vs-cfd
    inputs:
      model: lstm.model
    config:
      cycles: 3
      tolerance: 0.05
