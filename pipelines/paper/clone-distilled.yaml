# Distilling the five-seed ensemble of clone-ensemble.yaml into one clone. The ensemble, stepped as a
# solver/surrogate, runs a sweep of its own over new gaits of the same range (`teacher`: gaits no CFD ran,
# sampled with another seed, so none of them is a held-out gait of the CFD dataset); one more clone with
# the members' settings (`student`) trains on the CFD dataset's training gaits plus all of the ensemble's
# answers (the `more_training` input), and is compared with the CFD alone, on the CFD dataset's held-out
# gaits, at one network per frame.
#   cargo wriggler run pipelines/paper/clone-distilled.yaml
# At the 480-gait size of clone-vs-cfd.yaml (dataset and members come from the cache of clone-ensemble.yaml):
#   cargo wriggler run pipelines/paper/clone-distilled.yaml -s steps.dataset.config.sampling.samples=160 \
#     -s steps.dataset.config.sampling.batches=3 -s steps.teacher.config.sampling.samples=160 \
#     -s steps.teacher.config.sampling.batches=3
# Measured there (93 held-out gaits): displacement error 2.6% in the first cycle and 4.8% in the third (64 of
# 93 within 5%); with `-s steps.student.seed=1` 2.7% and 4.3% (66 of 93); the members trained on the CFD data
# alone with the same two seeds: 6.6% and 7.3%. One rollout 1619x (1601x) faster than the CFD. The teacher's
# 480 rollouts took 135 s, the student about 50 min of training (18 s per epoch). At the default size (32
# CFD gaits) the teacher is poor (the ensemble's third cycle 16.4% on 6 held-out gaits) and the student worse
# (34.4%): distillation passes on the teacher's errors too.
name: clone-distilled
description: one LSTM clone trained on the CFD dataset and an ensemble's answers to new gaits, vs solver/ib-lbm on held-out gaits
seed: 0
include: dataset.yaml
steps:
  lstm:
    uses: model/lstm
    inputs:
      dataset: dataset.dataset
    config: &member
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
  lstm_seed1:
    uses: model/lstm
    seed: 1
    inputs:
      dataset: dataset.dataset
    config: *member
  lstm_seed2:
    uses: model/lstm
    seed: 2
    inputs:
      dataset: dataset.dataset
    config: *member
  lstm_seed3:
    uses: model/lstm
    seed: 3
    inputs:
      dataset: dataset.dataset
    config: *member
  lstm_seed4:
    uses: model/lstm
    seed: 4
    inputs:
      dataset: dataset.dataset
    config: *member
  teacher:
    uses: dataset/cfd-sweep
    description: the ensemble's answers to new gaits of the dataset's range (all for training)
    inputs:
      gait: gait.gait
      model: [lstm.model, lstm_seed1.model, lstm_seed2.model, lstm_seed3.model, lstm_seed4.model]
    config:
      sampling:
        method: latin_hypercube
        samples: 32
        relative_range: 0.05
      split:
        validation: 0
        test: 0
      cycles: 3
      solver:
        uses: solver/surrogate
  student:
    uses: model/lstm
    inputs:
      dataset: dataset.dataset
      more_training: teacher.dataset
    config: *member
  compare:
    uses: analysis/clone-vs-cfd
    inputs:
      model: student.model
    config:
      cycles: 3
      tolerance: 0.05
