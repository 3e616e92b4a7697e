//! Tests of the loss, training, and checkpoints on the committed dataset `datasets/larva-small`.

use crate::checkpoint::{self, CheckpointMeta};
use crate::loss::{LossWeights, assemble, force_loss, net_load};
use crate::model::Architecture;
use crate::norm::Normalisation;
use crate::train::{Batch, DeviceChoice, TrainConfig, evaluate, train};
use std::path::Path;
use tch::{Device, Kind, Tensor};
use wriggler_dataset::{Dataset, Split};

fn committed() -> Dataset {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../datasets/larva-small");
    Dataset::open(&dir).expect("the committed dataset opens")
}

/// The first `gaits` training sequences cut to `frames` frames, the first `train` as training, the rest
/// validation.
fn tiny_split(gaits: usize, train: usize, frames: usize) -> Dataset {
    let mut data = committed();
    let width = 2 * data.manifest.points as usize;
    let mut keep: Vec<_> = data
        .split(Split::Train)
        .into_iter()
        .take(gaits)
        .cloned()
        .collect();
    for (i, s) in keep.iter_mut().enumerate() {
        s.split = if i < train {
            Split::Train
        } else {
            Split::Validation
        };
        s.time.truncate(frames);
        s.state.truncate(frames);
        s.load.truncate(frames);
        s.outline.truncate(frames * width);
        s.forces.truncate(frames * width);
    }
    data.sequences = keep;
    data
}

fn tiny(gaits: usize, frames: usize) -> Dataset {
    tiny_split(gaits, 1, frames)
}

fn quick(epochs: usize) -> TrainConfig {
    TrainConfig {
        epochs,
        patience: epochs,
        device: DeviceChoice::Cpu,
        ..TrainConfig::default()
    }
}

#[test]
fn the_loss_is_zero_for_the_truth_and_its_net_load_is_the_sum_over_points() {
    let _generator = crate::train::generator();
    let data = tiny(2, 6);
    let seqs = data.split(Split::Train);
    let norm = Normalisation::fit(&seqs, false);
    let batch = Batch::new(&seqs, &norm, Device::Cpu);
    let weights = LossWeights::default();
    let exact = force_loss(
        &batch.y,
        &batch.load,
        &batch.y,
        &batch.load,
        &batch.mask,
        &weights,
    );
    assert!(exact.mse.double_value(&[]) == 0.0);
    assert!(exact.cosine.double_value(&[]).abs() < 1e-6);
    assert!(exact.net_load.double_value(&[]) == 0.0);
    assert!(exact.drift.double_value(&[]) == 0.0);
    // Drift: a constant net-load error e counts e^2, as in the net-load term; one that alternates in sign
    // from frame to frame, as large, counts far less (running means 1, 0, 1/3, 0, 1/5, 0 of e).
    let e = 0.1;
    let biased = force_loss(
        &batch.y,
        &(&batch.load + e),
        &batch.y,
        &batch.load,
        &batch.mask,
        &weights,
    );
    assert!((biased.drift.double_value(&[]) - e * e).abs() < 1e-6);
    assert!((biased.net_load.double_value(&[]) - e * e).abs() < 1e-6);
    let sign = Tensor::from_slice(&[1.0f32, -1.0, 1.0, -1.0, 1.0, -1.0]).view([1, 6, 1]);
    let alternating = force_loss(
        &batch.y,
        &(&batch.load + sign * e),
        &batch.y,
        &batch.load,
        &batch.mask,
        &weights,
    );
    let want = e * e * (1.0 + 1.0 / 9.0 + 1.0 / 25.0) / 6.0;
    assert!((alternating.drift.double_value(&[]) - want).abs() < 1e-6);
    assert!((alternating.net_load.double_value(&[]) - e * e).abs() < 1e-6);
    // The targets add up to the recorded load (the dataset's rigid-mode completion).
    let sums = net_load(&batch.y, &batch.outline, &norm);
    let off = (&sums - &batch.load).abs().max().double_value(&[]);
    assert!(off < 1e-3, "targets miss the load by {off} RMS");
    // Assembled forces add up to the net-load head, whatever the per-point part.
    tch::manual_seed(0);
    let raw = Tensor::randn(
        [1, 6, norm.network_outputs() as i64],
        (Kind::Float, Device::Cpu),
    );
    let (forces, head) = assemble(&raw, &batch.outline.narrow(0, 0, 1), &norm);
    let off = (net_load(&forces, &batch.outline.narrow(0, 0, 1), &norm) - &head)
        .abs()
        .max()
        .double_value(&[]);
    assert!(off < 1e-3, "assembled forces miss the head by {off} RMS");
    // Reversed forces: cosine 1 - (-1) = 2 everywhere, MSE = 4 x mean square.
    let reversed = batch.y.neg();
    let parts = force_loss(
        &reversed,
        &batch.load.neg(),
        &batch.y,
        &batch.load,
        &batch.mask,
        &weights,
    );
    assert!((parts.cosine.double_value(&[]) - 2.0).abs() < 1e-5);
    let mean_square = batch.y.square().mean(Kind::Float).double_value(&[]);
    assert!((parts.mse.double_value(&[]) - 4.0 * mean_square).abs() < 1e-5 * mean_square);
    // The net load by hand for frame 3.
    let s = seqs[0];
    let w = 2 * norm.points;
    let (mut fx, mut tz) = (0.0f64, 0.0f64);
    for p in 0..norm.points {
        let (rx, ry) = (
            s.outline[3 * w + 2 * p] as f64,
            s.outline[3 * w + 2 * p + 1] as f64,
        );
        let (gx, gy) = (
            s.forces[3 * w + 2 * p] as f64,
            s.forces[3 * w + 2 * p + 1] as f64,
        );
        fx += gx;
        tz += rx * gy - ry * gx;
    }
    let net = net_load(&batch.y, &batch.outline, &norm);
    let got_fx = net.double_value(&[0, 3, 0]) * norm.net_force_scale as f64;
    let got_tz = net.double_value(&[0, 3, 2]) * norm.torque_scale as f64;
    assert!(
        (got_fx - fx).abs() < 1e-4 * norm.net_force_scale as f64,
        "{got_fx} vs {fx}"
    );
    assert!(
        (got_tz - tz).abs() < 1e-4 * norm.torque_scale as f64,
        "{got_tz} vs {tz}"
    );
    // Padded frames do not count.
    let short = tiny(2, 4);
    let mut both = short.sequences.clone();
    both[1].time.truncate(2);
    let refs: Vec<_> = both.iter().collect();
    let padded = Batch::new(&refs, &norm, Device::Cpu);
    assert_eq!(padded.mask.sum(Kind::Float).double_value(&[]), 6.0);
}

#[test]
fn every_architecture_overfits_a_tiny_dataset() {
    // Two gaits, both for training: early stopping watches the training loss.
    let data = tiny_split(2, 2, 12);
    for (architecture, epochs, learning_rate) in [
        (
            Architecture::Lstm {
                layers: 1,
                hidden: 64,
            },
            800,
            3e-3,
        ),
        (
            Architecture::Rnn {
                layers: 1,
                hidden: 64,
            },
            1500,
            3e-3,
        ),
        (
            Architecture::Resnet {
                layers: 1,
                width: 64,
                history: 3,
            },
            1500,
            1e-3,
        ),
    ] {
        let config = TrainConfig {
            learning_rate,
            tbptt: 0,
            batch_size: 1,
            ..quick(epochs)
        };
        let trained = train(&data, &[], &architecture, &config, 7, |_| {}, || false).unwrap();
        let train_set = data.split(Split::Train);
        let batch = Batch::new(&train_set, &trained.norm, Device::Cpu);
        let (fit, _) = evaluate(&trained.net, &batch, &trained.norm, &config.loss);
        let first = trained.history[0].train_loss;
        assert!(
            fit.mse < 0.05 && fit.cosine_similarity > 0.99 && fit.loss < 0.01 * first,
            "{architecture}: mse {} cosine {} net force {} loss {} (first epoch {first})",
            fit.mse,
            fit.cosine_similarity,
            fit.net_force_relative_error,
            fit.loss
        );
    }
}

#[test]
fn checkpoints_round_trip_and_refuse_other_architectures_and_versions() {
    let data = tiny(2, 8);
    let architecture = Architecture::Lstm {
        layers: 2,
        hidden: 16,
    };
    // With the body's motion among the inputs, so that the frame-by-frame path below feeds it as training
    // did, and mirrored training gaits.
    let config = TrainConfig {
        motion: true,
        mirror: true,
        ..quick(3)
    };
    let trained = train(&data, &[], &architecture, &config, 1, |_| {}, || false).unwrap();
    assert_eq!(
        trained.norm.input_width(),
        2 * trained.norm.points + 4,
        "outline, interval, motion"
    );
    // A training set with every gait and its mirror image has a mirror-symmetric mean outline.
    let (mean, n) = (&trained.norm.outline_mean, trained.norm.points);
    for k in 0..n {
        let j = (n - k) % n;
        assert!((mean[2 * k] - mean[2 * j]).abs() < 1e-7, "x of point {k}");
        assert!(
            (mean[2 * k + 1] + mean[2 * j + 1]).abs() < 1e-7,
            "y of point {k}"
        );
    }
    let meta = CheckpointMeta::of(
        &trained,
        &architecture,
        &data,
        &data.dir.display().to_string(),
        &config,
        1,
    );
    assert_eq!(meta.epochs, 3);
    let dir = tempfile::tempdir().unwrap();
    let file = checkpoint::save(dir.path(), &meta, &trained.vs).unwrap();
    let loaded = checkpoint::load(dir.path(), Device::Cpu).unwrap();
    assert_eq!(loaded.meta, meta);
    let seqs = data.split(Split::Validation);
    let batch = Batch::new(&seqs, &trained.norm, Device::Cpu);
    let (_, a) = evaluate(&trained.net, &batch, &trained.norm, &config.loss);
    let (_, b) = evaluate(
        &loaded.net,
        &batch,
        &loaded.meta.normalisation,
        &config.loss,
    );
    assert_eq!(f64::try_from((a - b).abs().max()).unwrap(), 0.0);

    // The frame-by-frame clone gives what the whole-sequence network gives.
    let mut clone = checkpoint::SteppedClone::new(checkpoint::load(&file, Device::Cpu).unwrap());
    let (_, whole) = evaluate(
        &loaded.net,
        &batch,
        &loaded.meta.normalisation,
        &config.loss,
    );
    let s = seqs[0];
    let w = 2 * meta.normalisation.points;
    let interval = crate::norm::frame_interval(s);
    for k in 0..s.len() {
        let outline: Vec<[f64; 2]> = s.outline[k * w..(k + 1) * w]
            .chunks(2)
            .map(|c| [c[0] as f64, c[1] as f64])
            .collect();
        let forces = clone.step(&outline, interval, crate::norm::motion_before(s, k));
        let expected =
            whole.double_value(&[0, k as i64, 5]) * meta.normalisation.force_scale as f64;
        assert!((forces[2][1] - expected).abs() <= 1e-5 * meta.normalisation.force_scale as f64);
    }

    // Another architecture in the description than in the weights.
    let text = std::fs::read_to_string(&file).unwrap();
    let mut other: serde_json::Value = serde_json::from_str(&text).unwrap();
    other["architecture"]["hidden"] = 32.into();
    std::fs::write(&file, serde_json::to_string(&other).unwrap()).unwrap();
    let err = checkpoint::load(&file, Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("weights.safetensors") && err.contains("shape"),
        "{err}"
    );
    other["architecture"] = serde_json::json!({"kind": "rnn", "layers": 2, "hidden": 16});
    std::fs::write(&file, serde_json::to_string(&other).unwrap()).unwrap();
    let err = checkpoint::load(&file, Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("another architecture"), "{err}");
    other["version"] = 99.into();
    std::fs::write(&file, serde_json::to_string(&other).unwrap()).unwrap();
    let err = checkpoint::load(&file, Device::Cpu)
        .err()
        .unwrap()
        .to_string();
    assert!(
        err.contains("checkpoint.json") && err.contains("version"),
        "{err}"
    );
}

#[test]
fn training_is_reproducible_for_a_seed() {
    let data = tiny(2, 8);
    let architecture = Architecture::Resnet {
        layers: 1,
        width: 32,
        history: 3,
    };
    let run = |seed| {
        train(&data, &[], &architecture, &quick(4), seed, |_| {}, || false)
            .unwrap()
            .history
    };
    let losses = |h: Vec<crate::train::EpochRow>| -> Vec<[f64; 2]> {
        h.iter()
            .map(|r| [r.train_loss, r.validation_loss])
            .collect()
    };
    let (a, b, c) = (losses(run(3)), losses(run(3)), losses(run(4)));
    assert_eq!(a, b);
    assert_ne!(a, c);
}

/// Trainings running at once in one process get the weights each would get alone: libtorch's generator is
/// process-wide, and the initial weights are drawn under a lock.
#[test]
fn concurrent_trainings_are_seeded_as_if_alone() {
    let data = tiny(2, 8);
    let architecture = Architecture::Lstm {
        layers: 1,
        hidden: 16,
    };
    let run = |seed| {
        train(&data, &[], &architecture, &quick(2), seed, |_| {}, || false)
            .unwrap()
            .history
            .iter()
            .map(|r| r.train_loss)
            .collect::<Vec<_>>()
    };
    let alone = [run(5), run(6)];
    for _ in 0..3 {
        let together = std::thread::scope(|scope| {
            let a = scope.spawn(|| run(5));
            let b = scope.spawn(|| run(6));
            [a.join().unwrap(), b.join().unwrap()]
        });
        assert_eq!(together, alone);
    }
}

/// Fine-tuning starts from the checkpoint's weights and normalisation (its first epoch's loss is the trained
/// model's, not a fresh network's), trains every epoch asked for, and lowers the loss on gaits the checkpoint
/// never saw once they join the training split.
#[test]
fn fine_tuning_warm_starts_and_learns_the_added_gaits() {
    let base = tiny_split(3, 2, 24);
    let architecture = Architecture::Lstm {
        layers: 1,
        hidden: 16,
    };
    let trained = train(&base, &[], &architecture, &quick(15), 3, |_| {}, || false).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let meta = crate::checkpoint::CheckpointMeta::of(
        &trained,
        &architecture,
        &base,
        "tiny",
        &quick(15),
        3,
    );
    let file = crate::checkpoint::save(tmp.path(), &meta, &trained.vs).unwrap();
    // The held-out gait joins the training split; the loss on it before and after.
    let mut grown = base.clone();
    for s in &mut grown.sequences {
        s.split = Split::Train;
    }
    let added: Vec<&wriggler_dataset::Sequence> = grown.sequences[2..].iter().collect();
    let loss_on = |net: &crate::ForceNet, norm: &crate::norm::Normalisation| {
        let batch = crate::train::Batch::new(&added, norm, Device::Cpu);
        crate::train::evaluate(net, &batch, norm, &quick(1).loss)
            .0
            .loss
    };
    let model = crate::checkpoint::load(&file, Device::Cpu).unwrap();
    let before = loss_on(&model.net, &model.meta.normalisation);
    let mut first_train_loss = None;
    let tuned = crate::train::fine_tune(
        model,
        &grown,
        &quick(10),
        4,
        |row| {
            first_train_loss.get_or_insert(row.train_loss);
        },
        || false,
    )
    .unwrap();
    assert_eq!(tuned.history.len(), 10, "every epoch runs: no early stop");
    assert_eq!(tuned.best_epoch, 10, "the last epoch's weights are kept");
    assert_eq!(
        tuned.norm, trained.norm,
        "the checkpoint's normalisation is kept"
    );
    let after = loss_on(&tuned.net, &tuned.norm);
    assert!(after < before, "loss on the added gait {before} -> {after}");
    // A fresh network starts far above the trained one's loss.
    let fresh = train(&grown, &[], &architecture, &quick(1), 4, |_| {}, || false).unwrap();
    let trained_final = trained.history.last().unwrap().train_loss;
    assert!(
        first_train_loss.unwrap() < fresh.history[0].train_loss,
        "warm start {} (the checkpoint ended training at {trained_final}) vs fresh {}",
        first_train_loss.unwrap(),
        fresh.history[0].train_loss
    );
}

#[test]
fn training_settings_out_of_range_name_their_field() {
    let field = |config: TrainConfig| config.check().err().map(|(field, _)| field);
    assert_eq!(field(TrainConfig::default()), None);
    assert_eq!(
        field(TrainConfig {
            learning_rate_decay: 0.0,
            ..TrainConfig::default()
        }),
        Some("learning_rate_decay")
    );
    assert_eq!(
        field(TrainConfig {
            learning_rate_decay: 1.5,
            ..TrainConfig::default()
        }),
        Some("learning_rate_decay")
    );
    assert_eq!(
        field(TrainConfig {
            decay_patience: 0,
            ..TrainConfig::default()
        }),
        Some("decay_patience")
    );
    let mut config = TrainConfig::default();
    config.loss.drift = -1.0;
    assert_eq!(field(config), Some("loss.drift"));
    assert_eq!(
        field(TrainConfig {
            weight_average: 1.0,
            ..TrainConfig::default()
        }),
        Some("weight_average")
    );
    // Off, the average is left out of the settings (their hash is what it was before the option).
    let json = serde_json::to_value(TrainConfig::default()).unwrap();
    assert!(json.get("weight_average").is_none());
}

/// With the weight average the held-out losses are the average's: seeded like the rest, and not those
/// of the last step's weights.
#[test]
fn training_with_a_weight_average_is_seeded_and_validates_the_average() {
    let data = tiny_split(3, 2, 8);
    let architecture = Architecture::Lstm {
        layers: 1,
        hidden: 16,
    };
    let run = |weight_average| {
        let config = TrainConfig {
            weight_average,
            ..quick(3)
        };
        train(&data, &[], &architecture, &config, 2, |_| {}, || false)
            .unwrap()
            .history
            .iter()
            .map(|r| [r.train_loss, r.validation_loss])
            .collect::<Vec<_>>()
    };
    let (plain, averaged) = (run(0.0), run(0.9));
    assert_eq!(averaged, run(0.9));
    // The same steps (the average does not feed back), so the same training losses...
    assert_eq!(
        plain.iter().map(|r| r[0]).collect::<Vec<_>>(),
        averaged.iter().map(|r| r[0]).collect::<Vec<_>>()
    );
    // ... but other validation losses.
    assert!(
        plain.iter().zip(&averaged).all(|(a, b)| a[1] != b[1]),
        "{plain:?} {averaged:?}"
    );
}

#[test]
fn more_training_gaits_train_whatever_their_split_and_only_the_dataset_is_mirrored() {
    let data = tiny_split(3, 1, 8);
    // Other gaits of the committed dataset, in a "dataset" of its own, marked validation: they train anyway.
    let mut more = committed();
    more.sequences = committed()
        .split(Split::Train)
        .into_iter()
        .skip(3)
        .take(2)
        .cloned()
        .map(|mut s| {
            s.split = Split::Validation;
            s
        })
        .collect();
    assert_eq!(more.sequences.len(), 2);
    let architecture = Architecture::Lstm {
        layers: 1,
        hidden: 8,
    };
    let config = TrainConfig {
        mirror: true,
        ..quick(1)
    };
    let trained = train(
        &data,
        std::slice::from_ref(&more),
        &architecture,
        &config,
        0,
        |_| {},
        || false,
    )
    .unwrap();
    let own = data.split(Split::Train);
    let mirrored: Vec<_> = own.iter().map(|s| s.mirrored()).collect();
    let expected: Vec<_> = own
        .into_iter()
        .chain(&mirrored)
        .chain(&more.sequences)
        .collect();
    assert_eq!(trained.norm, Normalisation::fit(&expected, false));

    // A dataset of another outline cannot train the same network: the error names its manifest.
    more.manifest.points = 200;
    let err = train(&data, &[more], &architecture, &config, 0, |_| {}, || false)
        .err()
        .expect("a dataset of 200 points is refused");
    assert!(
        err.contains("manifest.json") && err.contains("200 outline points"),
        "{err}"
    );
}
