//! Training of a force network on a dataset: Adam on minibatches of whole sequences, cut into windows for
//! truncated backpropagation through time (the state carries over, the gradient does not), global gradient
//! norm clipping, early stopping on the validation loss with the best weights kept, and the test metrics
//! on held-out gaits. Seeded: the initial weights (libtorch's generator) and the batch order (ChaCha8).

use crate::loss::{LossWeights, assemble, force_loss, net_load};
use crate::model::{Architecture, ForceNet, State};
use crate::norm::{Normalisation, frame_interval, motion_before};
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rand_chacha::rand_core::SeedableRng;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::time::Instant;
use tch::{Device, Kind, Tensor, nn, nn::OptimizerConfig};
use wriggler_dataset::{Dataset, Sequence, Split};

/// Where the tensors live.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum DeviceChoice {
    /// CUDA when available, else the CPU.
    #[default]
    Auto,
    /// The CPU.
    Cpu,
    /// CUDA (an error when unavailable).
    Cuda,
}

impl DeviceChoice {
    /// The libtorch device.
    pub fn device(self) -> Result<Device, String> {
        match self {
            DeviceChoice::Auto => Ok(Device::cuda_if_available()),
            DeviceChoice::Cpu => Ok(Device::Cpu),
            DeviceChoice::Cuda if tch::Cuda::is_available() => Ok(Device::Cuda(0)),
            DeviceChoice::Cuda => {
                Err("device `cuda` asked for, but libtorch sees no CUDA device".into())
            }
        }
    }
}

/// Training settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Maximum epochs. Default 300.
    pub epochs: usize,
    /// Sequences (gaits) per minibatch. Default 2.
    pub batch_size: usize,
    /// Adam learning rate. Default 1e-3.
    pub learning_rate: f64,
    /// Factor applied to the learning rate when the validation loss has not improved for
    /// `decay_patience` epochs (1 = constant rate). Default 1.
    pub learning_rate_decay: f64,
    /// Epochs without a better validation loss before the learning rate decays. Default 10.
    pub decay_patience: usize,
    /// Frames per window of truncated backpropagation through time; 0 = whole sequences. Default 40.
    pub tbptt: usize,
    /// Stop after this many epochs without a better validation loss. Default 50.
    pub patience: usize,
    /// Global gradient-norm clip. Default 1.
    pub grad_clip: f64,
    /// Loss weights.
    pub loss: LossWeights,
    /// CPU, CUDA, or CUDA when available (default).
    pub device: DeviceChoice,
    /// The model also sees the body's motion (body-frame velocity and heading rate at the start of each
    /// frame), so the surrogate's drag follows its own velocity. Default false: the outline only, as in the
    /// paper.
    pub motion: bool,
    /// Also train on every training gait mirrored about the body's axis ([`Sequence::mirrored`]: the CFD's
    /// answer to the negated gait, which a mirror-symmetric solver gives exactly), doubling the training
    /// data. Default false.
    pub mirror: bool,
    /// Keep an exponential moving average of the weights, updated after every optimiser step with this
    /// weight on the old average (e.g. 0.995: about the last 200 steps), and validate, keep and save the
    /// average instead of the last step's weights (Polyak averaging: it smooths the step-to-step noise of
    /// Adam). Default 0: off.
    #[serde(skip_serializing_if = "is_zero")]
    pub weight_average: f64,
}

// Off is left out of the settings' JSON, so that configurations written before `weight_average` keep their
// content hash (and their cached steps).
fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 300,
            batch_size: 2,
            learning_rate: 1e-3,
            learning_rate_decay: 1.0,
            decay_patience: 10,
            tbptt: 40,
            patience: 50,
            grad_clip: 1.0,
            loss: LossWeights::default(),
            device: DeviceChoice::Auto,
            motion: false,
            mirror: false,
            weight_average: 0.0,
        }
    }
}

impl TrainConfig {
    /// Range checks: `(field, message)` on failure.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if self.epochs == 0 || self.epochs > 1_000_000 {
            return Err((
                "epochs",
                format!("must be in 1..=1000000, got {}", self.epochs),
            ));
        }
        if self.batch_size == 0 {
            return Err(("batch_size", "must be at least 1".into()));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0) {
            return Err((
                "learning_rate",
                format!("must be positive, got {}", self.learning_rate),
            ));
        }
        if !(self.learning_rate_decay > 0.0 && self.learning_rate_decay <= 1.0) {
            return Err((
                "learning_rate_decay",
                format!("must be in (0, 1], got {}", self.learning_rate_decay),
            ));
        }
        if self.decay_patience == 0 {
            return Err(("decay_patience", "must be at least 1".into()));
        }
        if !(self.weight_average.is_finite() && (0.0..1.0).contains(&self.weight_average)) {
            return Err((
                "weight_average",
                format!("must be in [0, 1), got {}", self.weight_average),
            ));
        }
        if !(self.grad_clip.is_finite() && self.grad_clip > 0.0) {
            return Err((
                "grad_clip",
                format!("must be positive, got {}", self.grad_clip),
            ));
        }
        for (name, w) in [
            ("loss.cosine", self.loss.cosine),
            ("loss.net_load", self.loss.net_load),
            ("loss.drift", self.loss.drift),
        ] {
            if !(w.is_finite() && w >= 0.0) {
                return Err((name, format!("must be >= 0, got {w}")));
            }
        }
        Ok(())
    }
}

/// The tensors of a set of sequences, padded to the longest.
pub struct Batch {
    /// Features `[batch, time, inputs]`.
    pub x: Tensor,
    /// Normalised forces `[batch, time, 2 points]`.
    pub y: Tensor,
    /// Outline relative to the COM (m) `[batch, time, 2 points]`.
    pub outline: Tensor,
    /// Net force and torque over their RMS `[batch, time, 3]`.
    pub load: Tensor,
    /// 1 where a frame exists `[batch, time]`.
    pub mask: Tensor,
}

impl Batch {
    /// The batch of `sequences` under `norm`, on `device`.
    pub fn new(sequences: &[&Sequence], norm: &Normalisation, device: Device) -> Batch {
        let t_max = sequences.iter().map(|s| s.len()).max().unwrap_or(0);
        let (fi, fo) = (norm.input_width(), norm.output_width());
        let b = sequences.len();
        let mut x = vec![0.0f32; b * t_max * fi];
        let mut y = vec![0.0f32; b * t_max * fo];
        let mut outline = vec![0.0f32; b * t_max * fo];
        let mut load = vec![0.0f32; b * t_max * 3];
        let mut mask = vec![0.0f32; b * t_max];
        let mut row = Vec::with_capacity(fi);
        for (i, s) in sequences.iter().enumerate() {
            let interval = frame_interval(s);
            for k in 0..s.len() {
                let frame = i * t_max + k;
                let o = &s.outline[k * fo..(k + 1) * fo];
                row.clear();
                norm.push_features(o, interval, motion_before(s, k), &mut row);
                x[frame * fi..(frame + 1) * fi].copy_from_slice(&row);
                let inv = 1.0 / norm.force_scale;
                for (dst, f) in y[frame * fo..(frame + 1) * fo]
                    .iter_mut()
                    .zip(&s.forces[k * fo..(k + 1) * fo])
                {
                    *dst = f * inv;
                }
                outline[frame * fo..(frame + 1) * fo].copy_from_slice(o);
                let l = s.load[k];
                load[frame * 3] = (l[0] / norm.net_force_scale as f64) as f32;
                load[frame * 3 + 1] = (l[1] / norm.net_force_scale as f64) as f32;
                load[frame * 3 + 2] = (l[2] / norm.torque_scale as f64) as f32;
                mask[frame] = 1.0;
            }
        }
        let t = |v: Vec<f32>, shape: &[i64]| Tensor::from_slice(&v).view(shape).to_device(device);
        let (b, t_max) = (b as i64, t_max as i64);
        Batch {
            x: t(x, &[b, t_max, fi as i64]),
            y: t(y, &[b, t_max, fo as i64]),
            outline: t(outline, &[b, t_max, fo as i64]),
            load: t(load, &[b, t_max, 3]),
            mask: t(mask, &[b, t_max]),
        }
    }

    fn frames(&self) -> i64 {
        self.x.size()[1]
    }

    fn window(&self, start: i64, len: i64) -> Batch {
        Batch {
            x: self.x.narrow(1, start, len),
            y: self.y.narrow(1, start, len),
            outline: self.outline.narrow(1, start, len),
            load: self.load.narrow(1, start, len),
            mask: self.mask.narrow(1, start, len),
        }
    }
}

/// One epoch's losses.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochRow {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean training loss over the epoch's windows.
    pub train_loss: f64,
    /// Validation loss after the epoch (NaN without a validation split).
    pub validation_loss: f64,
    /// Test loss after the epoch (NaN without a test split).
    pub test_loss: f64,
    /// Seconds since training started.
    pub seconds: f64,
}

/// Accuracy on held-out gaits.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Loss (as trained).
    pub loss: f64,
    /// MSE of the normalised force components.
    pub mse: f64,
    /// MSE of the force components (N^2 per unit depth^2).
    pub mse_physical: f64,
    /// Mean cosine similarity of the per-point force vectors.
    pub cosine_similarity: f64,
    /// RMS error of the net force over the RMS net force.
    pub net_force_relative_error: f64,
    /// RMS error of the torque over the RMS torque.
    pub torque_relative_error: f64,
    /// Frames evaluated.
    pub frames: usize,
}

/// What training produced.
pub struct Trained {
    /// The variables (best validation epoch).
    pub vs: nn::VarStore,
    /// The network.
    pub net: ForceNet,
    /// The normalisation (training split).
    pub norm: Normalisation,
    /// Losses per epoch.
    pub history: Vec<EpochRow>,
    /// The epoch whose weights were kept.
    pub best_epoch: usize,
    /// Metrics on the test split (or the validation split when there is no test split).
    pub test: Metrics,
    /// Whether training stopped because the interrupt was raised.
    pub interrupted: bool,
}

/// The network's per-point forces (normalised, adding up to the head) and net-load head for the frames of
/// `batch` after `state`, and the state after them.
pub fn predict(
    net: &ForceNet,
    batch: &Batch,
    state: &State,
    norm: &Normalisation,
) -> (Tensor, Tensor, State) {
    let (raw, next) = net.forward(&batch.x, state);
    let (forces, head) = assemble(&raw, &batch.outline, norm);
    (forces, head, next)
}

/// Evaluates `net` on a whole batch (no gradient): the loss parts and the predictions.
pub fn evaluate(
    net: &ForceNet,
    batch: &Batch,
    norm: &Normalisation,
    weights: &LossWeights,
) -> (Metrics, Tensor) {
    tch::no_grad(|| {
        let size = batch.x.size()[0];
        let (pred, head, _) = predict(net, batch, &net.zero_state(size), norm);
        let parts = force_loss(&pred, &head, &batch.y, &batch.load, &batch.mask, weights);
        let frames = batch.mask.sum(Kind::Float).double_value(&[]).max(1.0);
        let net_pred = net_load(&pred, &batch.outline, norm);
        let masked_sq = |d: &Tensor| {
            (d.square().sum_dim_intlist(&[-1][..], false, Kind::Float) * &batch.mask)
                .sum(Kind::Float)
                .double_value(&[])
        };
        let force_err = masked_sq(&(net_pred.narrow(2, 0, 2) - batch.load.narrow(2, 0, 2)));
        let force_ref = masked_sq(&batch.load.narrow(2, 0, 2));
        let torque_err = masked_sq(&(net_pred.narrow(2, 2, 1) - batch.load.narrow(2, 2, 1)));
        let torque_ref = masked_sq(&batch.load.narrow(2, 2, 1));
        let mse = parts.mse.double_value(&[]);
        let metrics = Metrics {
            loss: parts.total.double_value(&[]),
            mse,
            mse_physical: mse * (norm.force_scale as f64).powi(2),
            cosine_similarity: 1.0 - parts.cosine.double_value(&[]),
            net_force_relative_error: (force_err / force_ref.max(f64::MIN_POSITIVE)).sqrt(),
            torque_relative_error: (torque_err / torque_ref.max(f64::MIN_POSITIVE)).sqrt(),
            frames: frames as usize,
        };
        (metrics, pred)
    })
}

fn snapshot(vs: &nn::VarStore) -> Vec<(String, Tensor)> {
    let mut vars: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .map(|(k, v)| (k, v.detach().copy()))
        .collect();
    vars.sort_by(|a, b| a.0.cmp(&b.0));
    vars
}

/// The moving average of the weights ([`TrainConfig::weight_average`]): each variable with its average.
struct WeightAverage {
    decay: f64,
    pairs: Vec<(String, Tensor, Tensor)>,
}

impl WeightAverage {
    /// Starts at the current weights.
    fn new(vs: &nn::VarStore, decay: f64) -> Self {
        let mut pairs: Vec<(String, Tensor, Tensor)> = vs
            .variables()
            .into_iter()
            .map(|(name, v)| {
                let average = v.detach().copy();
                (name, v, average)
            })
            .collect();
        pairs.sort_by(|a, b| a.0.cmp(&b.0));
        Self { decay, pairs }
    }

    /// `average = decay x average + (1 - decay) x weights`, after an optimiser step.
    fn update(&mut self) {
        let step = 1.0 - self.decay;
        tch::no_grad(|| {
            for (_, live, average) in &mut self.pairs {
                let _ = average.lerp_(live, step);
            }
        });
    }

    /// The averages, as [`snapshot`] gives weights.
    fn values(&self) -> Vec<(String, Tensor)> {
        self.pairs
            .iter()
            .map(|(name, _, average)| (name.clone(), average.shallow_clone()))
            .collect()
    }
}

/// Subnormal floats flushed to zero (results) and read as zero (operands) on this thread while the guard
/// lives, as `torch.set_flush_denormal(True)` does; the previous mode comes back on drop. As a network trains
/// its gates saturate, and the subnormal values they leave cost a microcode assist in every product: five
/// training steps of a 3x128 LSTM (the 160-gait clone's weights, 8 gaits of 121 frames) took 7.0 s with
/// subnormals and 0.9 s without, and epochs grew 6x slower over a training. Only values below 1.2e-38 change.
/// Threads the CPU's thread pool starts later inherit the mode; ones it started earlier keep theirs.
struct FlushSubnormals {
    #[cfg(target_arch = "x86_64")]
    saved: Option<u32>,
}

/// MXCSR bits: flush-to-zero (15) and denormals-are-zero (6).
#[cfg(target_arch = "x86_64")]
const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);

#[cfg(target_arch = "x86_64")]
fn mxcsr() -> u32 {
    let mut csr = 0u32;
    #[allow(unsafe_code)]
    // SAFETY: stmxcsr stores the SSE control register to the given 4-byte location, here a local.
    unsafe {
        std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack));
    }
    csr
}

#[cfg(target_arch = "x86_64")]
fn set_mxcsr(csr: u32) {
    #[allow(unsafe_code)]
    // SAFETY: ldmxcsr loads the SSE control register from a local; the values written differ from the
    // current ones only in the FTZ and DAZ bits, which change rounding of subnormals, not memory safety.
    unsafe {
        std::arch::asm!("ldmxcsr [{}]", in(reg) &csr, options(nostack, readonly));
    }
}

impl FlushSubnormals {
    /// On, for CPU training (a GPU has its own arithmetic).
    fn on(device: Device) -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            let saved = (device == Device::Cpu).then(|| {
                let csr = mxcsr();
                set_mxcsr(csr | FTZ_DAZ);
                csr
            });
            Self { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            let _ = device;
            Self {}
        }
    }
}

impl Drop for FlushSubnormals {
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        if let Some(csr) = self.saved {
            set_mxcsr(csr);
        }
    }
}

fn restore(vs: &nn::VarStore, saved: &[(String, Tensor)]) {
    let vars = vs.variables();
    tch::no_grad(|| {
        for (name, value) in saved {
            vars[name].shallow_clone().copy_(value);
        }
    });
}

/// Held while code of this crate seeds libtorch's process-wide generator or draws from it.
static GENERATOR: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The guard of libtorch's process-wide random generator: every draw from it in this crate (a network's
/// initial weights, a test's random inputs) happens while it is held, so that a training that seeds it gets
/// its own draws whatever else runs in the process. Not reentrant: code holding it must not call [`train`]
/// or [`crate::checkpoint::load`].
pub fn generator() -> std::sync::MutexGuard<'static, ()> {
    GENERATOR.lock().unwrap_or_else(|p| p.into_inner())
}

/// Trains `architecture` on `dataset`'s training split and every sequence of `more` (further training
/// gaits, e.g. a trained surrogate's answers to gaits no CFD ran: distillation), validated and tested on
/// `dataset`'s other splits. `on_epoch` sees every epoch's losses as they come; training stops early when
/// `stop()` turns true (the interrupt), keeping the best weights so far.
pub fn train(
    dataset: &Dataset,
    more: &[Dataset],
    architecture: &Architecture,
    config: &TrainConfig,
    seed: u64,
    on_epoch: impl FnMut(&EpochRow),
    stop: impl Fn() -> bool,
) -> Result<Trained, String> {
    let device = config.device.device()?;
    let _flush = FlushSubnormals::on(device);
    let points = dataset.manifest.points;
    if let Some(other) = more.iter().find(|d| d.manifest.points != points) {
        return Err(format!(
            "{}: {} outline points per frame, the dataset {} has {points}",
            other.dir.join(wriggler_dataset::store::MANIFEST).display(),
            other.manifest.points,
            dataset.dir.display()
        ));
    }
    let sets = TrainingSets::of(dataset, more, config.mirror)?;
    let train_set = sets.train();
    let norm = Normalisation::fit(&train_set, config.motion);
    let vs = nn::VarStore::new(device);
    let net = {
        // libtorch's generator is one per process: two trainings seeding and drawing their initial weights
        // at once would each get some of the other's draws. Nothing else in training draws from it.
        let _seeding = generator();
        tch::manual_seed(seed as i64);
        ForceNet::new(
            &vs.root(),
            architecture,
            norm.input_width() as i64,
            norm.network_outputs() as i64,
        )
    };
    fit(
        Fit {
            vs,
            net,
            norm,
            keep_best: true,
        },
        &sets,
        config,
        seed,
        on_epoch,
        stop,
    )
}

/// Goes on training `model` (warm start: its weights and its normalisation) on `dataset` for `config.epochs`
/// epochs with `config`'s other settings, keeping the last epoch's weights: a clone refined on gaits added to
/// its dataset (the trust-region loop's), whose held-out gaits lie where the dataset started rather than
/// where the new gaits are, so that the best epoch on them is not the one that learned the new gaits. The
/// losses are reported as [`train`] reports them.
pub fn fine_tune(
    model: crate::checkpoint::LoadedModel,
    dataset: &Dataset,
    config: &TrainConfig,
    seed: u64,
    on_epoch: impl FnMut(&EpochRow),
    stop: impl Fn() -> bool,
) -> Result<Trained, String> {
    let device = model.vs.device();
    let _flush = FlushSubnormals::on(device);
    if dataset.manifest.points as usize != model.meta.normalisation.points {
        return Err(format!(
            "{}: {} outline points per frame, the model {} has {}",
            dataset
                .dir
                .join(wriggler_dataset::store::MANIFEST)
                .display(),
            dataset.manifest.points,
            model.path.display(),
            model.meta.normalisation.points
        ));
    }
    let sets = TrainingSets::of(dataset, &[], config.mirror)?;
    fit(
        Fit {
            vs: model.vs,
            net: model.net,
            norm: model.meta.normalisation,
            keep_best: false,
        },
        &sets,
        config,
        seed,
        on_epoch,
        stop,
    )
}

/// The sequences one training sees: the dataset's training split (and its mirror images), `more`'s
/// sequences, and the dataset's held-out splits.
struct TrainingSets<'a> {
    own: Vec<&'a Sequence>,
    mirrored: Vec<Sequence>,
    more: Vec<&'a Sequence>,
    validation: Vec<&'a Sequence>,
    test: Vec<&'a Sequence>,
}

impl<'a> TrainingSets<'a> {
    fn of(dataset: &'a Dataset, more: &'a [Dataset], mirror: bool) -> Result<Self, String> {
        let own = dataset
            .nonempty_split(Split::Train)
            .map_err(|e| e.to_string())?;
        // Only the dataset's own gaits are mirrored: `more` is meant to cover the sampled range itself, and a
        // mirror image of one of its gaits lies outside that range.
        let mirrored = if mirror {
            own.iter().map(|s| s.mirrored()).collect()
        } else {
            Vec::new()
        };
        Ok(Self {
            own,
            mirrored,
            more: more.iter().flat_map(|d| &d.sequences).collect(),
            validation: dataset.split(Split::Validation),
            test: dataset.split(Split::Test),
        })
    }

    fn train(&self) -> Vec<&Sequence> {
        self.own
            .iter()
            .copied()
            .chain(&self.mirrored)
            .chain(self.more.iter().copied())
            .collect()
    }
}

/// A network about to be trained: its variables, its normalisation, and whether the best validation epoch's
/// weights (or the last epoch's) are kept.
struct Fit {
    vs: nn::VarStore,
    net: ForceNet,
    norm: Normalisation,
    keep_best: bool,
}

/// The training loop of [`train`] and [`fine_tune`].
fn fit(
    start: Fit,
    sets: &TrainingSets<'_>,
    config: &TrainConfig,
    seed: u64,
    mut on_epoch: impl FnMut(&EpochRow),
    stop: impl Fn() -> bool,
) -> Result<Trained, String> {
    let Fit {
        vs,
        net,
        norm,
        keep_best,
    } = start;
    let device = vs.device();
    let train_set = sets.train();
    let (validation, test) = (&sets.validation, &sets.test);
    let mut opt = nn::Adam::default()
        .build(&vs, config.learning_rate)
        .map_err(|e| format!("optimiser: {e}"))?;
    let validation_batch = (!validation.is_empty()).then(|| Batch::new(validation, &norm, device));
    let test_batch = (!test.is_empty()).then(|| Batch::new(test, &norm, device));
    let batches_per_epoch = train_set.len().div_ceil(config.batch_size);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let started = Instant::now();
    let mut history = Vec::new();
    let (mut best, mut best_epoch, mut best_weights) = (f64::INFINITY, 0, snapshot(&vs));
    let (mut learning_rate, mut decayed_at) = (config.learning_rate, 0);
    let mut average =
        (config.weight_average > 0.0).then(|| WeightAverage::new(&vs, config.weight_average));
    let mut interrupted = false;
    for epoch in 1..=config.epochs {
        if stop() {
            interrupted = true;
            break;
        }
        let mut order: Vec<usize> = (0..train_set.len()).collect();
        order.shuffle(&mut rng);
        let (mut loss_sum, mut windows) = (0.0, 0usize);
        for chunk in order.chunks(config.batch_size).take(batches_per_epoch) {
            let seqs: Vec<&Sequence> = chunk.iter().map(|&i| train_set[i]).collect();
            let batch = Batch::new(&seqs, &norm, device);
            let t = batch.frames();
            let window = if config.tbptt == 0 {
                t
            } else {
                config.tbptt as i64
            };
            let mut state: State = net.zero_state(seqs.len() as i64);
            let mut start = 0;
            while start < t {
                let len = window.min(t - start);
                let w = batch.window(start, len);
                let (pred, head, next) = predict(&net, &w, &state, &norm);
                let parts = force_loss(&pred, &head, &w.y, &w.load, &w.mask, &config.loss);
                opt.backward_step_clip_norm(&parts.total, config.grad_clip);
                if let Some(average) = &mut average {
                    average.update();
                }
                loss_sum += parts.total.double_value(&[]);
                windows += 1;
                state = next.detach();
                start += len;
            }
        }
        let train_loss = loss_sum / windows.max(1) as f64;
        if !train_loss.is_finite() {
            return Err(format!(
                "training loss became {train_loss} in epoch {epoch}: lower the learning rate"
            ));
        }
        // Held-out losses (and the weights kept) are the average's; training goes on from the live weights.
        let live = average.as_ref().map(|a| {
            let live = snapshot(&vs);
            restore(&vs, &a.values());
            live
        });
        let loss_of = |b: &Option<Batch>| {
            b.as_ref()
                .map_or(f64::NAN, |b| evaluate(&net, b, &norm, &config.loss).0.loss)
        };
        let row = EpochRow {
            epoch,
            train_loss,
            validation_loss: loss_of(&validation_batch),
            test_loss: loss_of(&test_batch),
            seconds: started.elapsed().as_secs_f64(),
        };
        on_epoch(&row);
        // Without a validation split, early stopping watches the training loss.
        let watched = if row.validation_loss.is_nan() {
            row.train_loss
        } else {
            row.validation_loss
        };
        if watched < best || !keep_best {
            best = watched;
            best_epoch = epoch;
            best_weights = snapshot(&vs);
        }
        if let Some(live) = &live {
            restore(&vs, live);
        }
        history.push(row);
        if keep_best && epoch - best_epoch >= config.patience {
            break;
        }
        if config.learning_rate_decay < 1.0
            && epoch - best_epoch.max(decayed_at) >= config.decay_patience
        {
            learning_rate *= config.learning_rate_decay;
            opt.set_lr(learning_rate);
            decayed_at = epoch;
        }
    }
    restore(&vs, &best_weights);
    let held_out = test_batch.as_ref().or(validation_batch.as_ref());
    let test = held_out
        .map(|b| evaluate(&net, b, &norm, &config.loss).0)
        .unwrap_or_default();
    Ok(Trained {
        vs,
        net,
        norm,
        history,
        best_epoch,
        test,
        interrupted,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Under the guard a product below the smallest normal float is 0; after it, subnormal again.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn subnormals_are_flushed_while_the_guard_lives() {
        let half_of_smallest =
            || std::hint::black_box(f32::MIN_POSITIVE) * std::hint::black_box(0.5);
        assert!(half_of_smallest() > 0.0);
        {
            let _flush = FlushSubnormals::on(Device::Cpu);
            assert_eq!(half_of_smallest(), 0.0);
        }
        assert!(half_of_smallest() > 0.0);
        let _gpu = FlushSubnormals::on(Device::Cuda(0));
        assert!(half_of_smallest() > 0.0, "no change for a GPU");
    }

    /// One update moves the average `1 - decay` of the way to the weights, for every variable.
    #[test]
    fn the_weight_average_moves_a_fraction_of_the_way() {
        let vs = nn::VarStore::new(Device::Cpu);
        let mut w = vs.root().zeros("w", &[3]);
        let mut b = vs.root().zeros("b", &[1]);
        let mut average = WeightAverage::new(&vs, 0.75);
        tch::no_grad(|| {
            w.copy_(&Tensor::from_slice(&[4.0f32, -8.0, 1.0]));
            b.copy_(&Tensor::from_slice(&[2.0f32]));
        });
        average.update();
        average.update();
        let values = average.values();
        let got = |name: &str| -> Vec<f32> {
            let t = &values.iter().find(|(n, _)| n == name).unwrap().1;
            Vec::<f32>::try_from(t.flatten(0, -1)).unwrap()
        };
        // From 0 towards x twice: x (1 - 0.75^2).
        let f = 1.0 - 0.75f32 * 0.75;
        assert_eq!(got("w"), vec![4.0 * f, -8.0 * f, 1.0 * f]);
        assert_eq!(got("b"), vec![2.0 * f]);
        // The live weights are untouched.
        assert_eq!(Vec::<f32>::try_from(&w).unwrap(), vec![4.0, -8.0, 1.0]);
    }
}
