//! Trained models on disk: a folder with `checkpoint.json` (format, version, architecture, normalisation,
//! the dataset it was trained on, training settings, test metrics) and `weights.safetensors`; loading checks
//! all of it against the architecture before a weight is used. [`SteppedClone`] runs a loaded model frame by frame
//! for the surrogate solver.

use crate::model::{Architecture, ForceNet, State};
use crate::native::{NativeNet, NativeState};
use crate::norm::Normalisation;
use crate::train::{Metrics, TrainConfig, Trained};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use tch::{Device, Kind, Tensor, nn};
use wriggler_dataset::Dataset;

/// The format this code writes and reads.
pub const FORMAT: &str = "wriggler-clone";
/// The version of [`FORMAT`].
pub const FORMAT_VERSION: u32 = 1;
/// Checkpoint description file.
pub const CHECKPOINT: &str = "checkpoint.json";
/// Weights file.
pub const WEIGHTS: &str = "weights.safetensors";

/// Why a checkpoint cannot be used.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct CheckpointError {
    /// The file.
    pub path: PathBuf,
    /// What is wrong.
    pub message: String,
}

fn error(path: &Path, message: impl Into<String>) -> CheckpointError {
    CheckpointError {
        path: path.to_path_buf(),
        message: message.into(),
    }
}

/// The dataset a model was trained on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetRef {
    /// Its folder.
    pub path: String,
    /// Content hash of its manifest.
    pub content_hash: String,
    /// The solver that produced it.
    pub solver: wriggler_plugin::SolverSpec,
    /// Frames per gait cycle (the clone's time step).
    pub frames_per_cycle: f64,
    /// The gait it is centred on.
    pub centre: wriggler_swimmer::GaitParams,
}

impl DatasetRef {
    /// The reference to `data`, found at `path`.
    pub fn of(data: &Dataset, path: &str) -> Self {
        Self {
            path: path.into(),
            content_hash: data.content_hash.clone(),
            solver: data.manifest.solver.clone(),
            frames_per_cycle: data.manifest.frames_per_cycle,
            centre: data.manifest.centre.clone(),
        }
    }
}

/// Everything about a trained model except its weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`FORMAT_VERSION`] when written.
    pub version: u32,
    /// The network.
    pub architecture: Architecture,
    /// Input and output statistics of the training split.
    pub normalisation: Normalisation,
    /// The training data.
    pub dataset: DatasetRef,
    /// Further training datasets, all of whose sequences trained (the `more_training` input).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub more_training: Vec<DatasetRef>,
    /// How it was trained.
    pub training: TrainConfig,
    /// The seed.
    pub seed: u64,
    /// Epochs run.
    pub epochs: usize,
    /// The epoch whose weights these are.
    pub best_epoch: usize,
    /// Trainable values.
    pub parameters: i64,
    /// Metrics on the held-out test gaits.
    pub test: Metrics,
    /// When it was written (RFC 3339).
    pub created_at: String,
}

impl CheckpointMeta {
    /// The description of `trained`, a network of `architecture` trained with `training` and `seed` on
    /// `data` (found at `dataset_path`), written now.
    pub fn of(
        trained: &Trained,
        architecture: &Architecture,
        data: &Dataset,
        dataset_path: &str,
        training: &TrainConfig,
        seed: u64,
    ) -> Self {
        Self {
            format: FORMAT.into(),
            version: FORMAT_VERSION,
            architecture: architecture.clone(),
            normalisation: trained.norm.clone(),
            dataset: DatasetRef::of(data, dataset_path),
            more_training: Vec::new(),
            training: training.clone(),
            seed,
            epochs: trained.history.len(),
            best_epoch: trained.best_epoch,
            parameters: crate::model::parameter_count(&trained.vs),
            test: trained.test.clone(),
            created_at: chrono::Utc::now().to_rfc3339(),
        }
    }
}

/// Writes `dir/weights.safetensors` and then `dir/checkpoint.json` (each atomically; the folder is created).
pub fn save(
    dir: &Path,
    meta: &CheckpointMeta,
    vs: &nn::VarStore,
) -> Result<PathBuf, CheckpointError> {
    std::fs::create_dir_all(dir).map_err(|e| error(dir, e.to_string()))?;
    let weights = dir.join(WEIGHTS);
    let tmp = dir.join(format!(".{WEIGHTS}.tmp.safetensors"));
    // Copy to the CPU by name so the file does not depend on the training device.
    let mut named: Vec<(String, Tensor)> = vs
        .variables()
        .into_iter()
        .map(|(k, v)| (k, v.detach().to_device(Device::Cpu)))
        .collect();
    named.sort_by(|a, b| a.0.cmp(&b.0));
    Tensor::write_safetensors(&named, &tmp).map_err(|e| error(&tmp, e.to_string()))?;
    std::fs::rename(&tmp, &weights).map_err(|e| error(&weights, e.to_string()))?;
    let path = dir.join(CHECKPOINT);
    wriggler_lake::Lake::write_json_atomic(&path, meta).map_err(|e| error(&path, e.to_string()))?;
    Ok(path)
}

/// A loaded model.
pub struct LoadedModel {
    /// The checkpoint file.
    pub path: PathBuf,
    /// Its description.
    pub meta: CheckpointMeta,
    /// Its variables.
    pub vs: nn::VarStore,
    /// The network.
    pub net: ForceNet,
}

/// The `checkpoint.json` of `path`, a checkpoint folder or that file itself.
pub fn checkpoint_file(path: &Path) -> PathBuf {
    if path.is_dir() {
        path.join(CHECKPOINT)
    } else {
        path.to_path_buf()
    }
}

/// Reads a checkpoint's description without its weights (what it was trained on, its architecture and
/// normalisation): checks the format, the version, the architecture and the normalisation's size. Returns
/// the checkpoint file and its description.
pub fn read_meta(path: &Path) -> Result<(PathBuf, CheckpointMeta), CheckpointError> {
    let file = checkpoint_file(path);
    let text = std::fs::read_to_string(&file).map_err(|e| error(&file, e.to_string()))?;
    let raw: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| error(&file, format!("not JSON: {e}")))?;
    if raw.get("format").and_then(|v| v.as_str()) != Some(FORMAT) {
        return Err(error(
            &file,
            format!("not a {FORMAT} checkpoint (field `format`)"),
        ));
    }
    let version = raw.get("version").and_then(|v| v.as_u64());
    if version != Some(FORMAT_VERSION as u64) {
        return Err(error(
            &file,
            format!(
                "checkpoint format version {version:?}, this wriggler reads version {FORMAT_VERSION}: retrain the model"
            ),
        ));
    }
    let meta: CheckpointMeta =
        serde_json::from_value(raw).map_err(|e| error(&file, format!("{e}")))?;
    if let Err((field, message)) = meta.architecture.check() {
        return Err(error(&file, format!("architecture.{field}: {message}")));
    }
    let norm = &meta.normalisation;
    if norm.outline_mean.len() != 2 * norm.points {
        return Err(error(
            &file,
            "normalisation.outline_mean does not have 2 x points values",
        ));
    }
    Ok((file, meta))
}

/// Loads a checkpoint onto `device`: [`read_meta`], then rebuilds the architecture and checks that the
/// weights file holds exactly its variables with their shapes before copying them in.
pub fn load(path: &Path, device: Device) -> Result<LoadedModel, CheckpointError> {
    let (file, meta) = read_meta(path)?;
    let norm = &meta.normalisation;
    let vs_owned = nn::VarStore::new(device);
    // Its random initial weights, overwritten below, are draws from libtorch's process-wide generator.
    let net = {
        let _generator = crate::train::generator();
        ForceNet::new(
            &vs_owned.root(),
            &meta.architecture,
            norm.input_width() as i64,
            norm.network_outputs() as i64,
        )
    };
    let weights = file.parent().unwrap_or(Path::new(".")).join(WEIGHTS);
    let stored = Tensor::read_safetensors(&weights).map_err(|e| error(&weights, e.to_string()))?;
    let vars = vs_owned.variables();
    let mut seen = 0;
    for (name, tensor) in &stored {
        let Some(var) = vars.get(name) else {
            return Err(error(
                &weights,
                format!(
                    "holds `{name}`, which a {} network does not have: the weights are of another architecture",
                    meta.architecture
                ),
            ));
        };
        if var.size() != tensor.size() {
            return Err(error(
                &weights,
                format!(
                    "`{name}` has shape {:?}, a {} network on {} points needs {:?}",
                    tensor.size(),
                    meta.architecture,
                    norm.points,
                    var.size()
                ),
            ));
        }
        seen += 1;
    }
    if seen != vars.len() {
        let missing: Vec<&String> = vars
            .keys()
            .filter(|k| !stored.iter().any(|(n, _)| n == *k))
            .collect();
        return Err(error(
            &weights,
            format!("misses {missing:?} of the {} network", meta.architecture),
        ));
    }
    tch::no_grad(|| {
        for (name, tensor) in &stored {
            vars[name].shallow_clone().copy_(&tensor.to_device(device));
        }
    });
    Ok(LoadedModel {
        path: file,
        meta,
        vs: vs_owned,
        net,
    })
}

/// A loaded model run one frame at a time: outline in, per-point forces out, state carried. On the CPU the
/// network is evaluated by [`crate::native`] (the same layers in plain Rust), elsewhere by libtorch.
pub struct SteppedClone {
    model: LoadedModel,
    state: State,
    native: Option<(NativeNet, NativeState)>,
    /// Frames prepared ahead ([`SteppedClone::prepare`]), oldest first: their known features and what is computed
    /// of them.
    ahead: VecDeque<(Vec<f32>, Ahead)>,
    features: Vec<f32>,
    flat: Vec<f32>,
    forces: Vec<[f64; 2]>,
}

/// `outline` as the network's f32 coordinates, x and y of each point in turn, into `flat` (replaced).
fn flatten(outline: &[[f64; 2]], flat: &mut Vec<f32>) {
    flat.clear();
    flat.extend(outline.iter().flat_map(|p| [p[0] as f32, p[1] as f32]));
}

/// What [`SteppedClone::prepare`] computes of a frame ahead.
enum Ahead {
    /// The first layer's projection of its known features (a network that also sees live features).
    Projection(Vec<f32>),
    /// The network's outputs and its state after the frame (a network that sees only known features).
    Frame(Vec<f32>, NativeState),
}

impl SteppedClone {
    /// Wraps a loaded model, at the state before the first frame.
    pub fn new(model: LoadedModel) -> Self {
        let state = model.net.zero_state(1);
        let native = (model.vs.device() == Device::Cpu)
            .then(|| {
                NativeNet::from_variables(
                    &model.meta.architecture,
                    &model.vs.variables(),
                    model.meta.normalisation.live_inputs(),
                )
            })
            .and_then(Result::ok)
            .map(|net| {
                let state = net.zero_state();
                (net, state)
            });
        Self {
            model,
            state,
            native,
            ahead: VecDeque::new(),
            features: Vec::new(),
            flat: Vec::new(),
            forces: Vec::new(),
        }
    }

    /// The model's description.
    pub fn meta(&self) -> &CheckpointMeta {
        &self.model.meta
    }

    /// Back to the state before the first frame.
    pub fn reset(&mut self) {
        self.state = self.model.net.zero_state(1);
        if let Some((net, state)) = &mut self.native {
            *state = net.zero_state();
        }
        self.ahead.clear();
    }

    /// How many frames prepared by [`SteppedClone::prepare`] wait to be stepped; None when this clone does not
    /// prepare frames (a ResNet, or a network evaluated by libtorch).
    pub fn prepared(&self) -> Option<usize> {
        self.native
            .as_ref()
            .filter(|(net, _)| net.projects_ahead())
            .map(|_| self.ahead.len())
    }

    /// Prepares the frames that will follow the ones already prepared, the outlines a surrogate knows from
    /// the gait before it steps (as for [`SteppedClone::step`], `interval` seconds apart). A network that sees
    /// only the outline and interval is run over all of them layer by layer ([`NativeNet::run_ahead`]);
    /// one that also sees the body's motion gets the first layer's projection of all of them in one pass
    /// over its weights ([`NativeNet::project`]), the largest part of its frame. [`SteppedClone::step`] uses a
    /// prepared frame when its outline and interval are the ones prepared and drops the rest otherwise, so
    /// a wrong guess costs time, never a different result.
    pub fn prepare(&mut self, outlines: &[Vec<[f64; 2]>], interval: f64) {
        let Some((net, state)) = self.native.as_ref().filter(|(net, _)| net.projects_ahead())
        else {
            return;
        };
        let norm = &self.model.meta.normalisation;
        let known: Vec<Vec<f32>> = outlines
            .iter()
            .map(|outline| {
                let mut flat = Vec::new();
                flatten(outline, &mut flat);
                let mut features = Vec::with_capacity(norm.input_width());
                norm.push_known_features(&flat, interval, &mut features);
                features
            })
            .collect();
        let slices: Vec<&[f32]> = known.iter().map(Vec::as_slice).collect();
        let after_queued = match self.ahead.back() {
            Some((_, Ahead::Frame(_, after))) => after,
            _ => state,
        };
        let prepared: Vec<Ahead> = match net.run_ahead(&slices, after_queued) {
            Some(frames) => frames
                .into_iter()
                .map(|(out, after)| Ahead::Frame(out, after))
                .collect(),
            None => net
                .project(&slices)
                .expect("checked: the network projects")
                .into_iter()
                .map(Ahead::Projection)
                .collect(),
        };
        self.ahead.extend(known.into_iter().zip(prepared));
    }

    /// Forces (N per unit depth, same frame as the outline) on each point of `outline` (m from the COM, in
    /// the body frame), for a frame `interval` seconds after the previous one, the body moving as `motion`
    /// ([`crate::norm::body_motion`]) at the start of that interval. The per-point forces add up
    /// to the network's net-load head: the same completion as in training ([`crate::loss::assemble`]), done
    /// here in f64 by [`wriggler_swimmer::loads::rigid_mode_completion`] without a batch of tensor operations.
    pub fn step(&mut self, outline: &[[f64; 2]], interval: f64, motion: [f64; 3]) -> Vec<[f64; 2]> {
        let norm = &self.model.meta.normalisation;
        flatten(outline, &mut self.flat);
        self.features.clear();
        norm.push_features(&self.flat, interval, motion, &mut self.features);
        let values: Vec<f32> = match &mut self.native {
            Some((net, state)) => {
                let mut out = Vec::new();
                let known = self.features.len() - norm.live_inputs();
                let ready =
                    matches!(self.ahead.front(), Some((f, _)) if f[..] == self.features[..known]);
                if ready {
                    match self.ahead.pop_front().expect("checked: one is ready").1 {
                        Ahead::Projection(projected) => {
                            net.step_projected(&projected, &self.features[known..], state, &mut out)
                        }
                        Ahead::Frame(outputs, after) => {
                            out = outputs;
                            *state = after;
                        }
                    }
                } else {
                    self.ahead.clear();
                    net.step(&self.features, state, &mut out);
                }
                out
            }
            None => {
                let device = self.model.vs.device();
                let (raw, next) = tch::no_grad(|| {
                    let x = Tensor::from_slice(&self.features)
                        .view([1, 1, norm.input_width() as i64])
                        .to_device(device);
                    self.model.net.forward(&x, &self.state)
                });
                self.state = next;
                Vec::try_from(
                    raw.to_kind(Kind::Float)
                        .to_device(Device::Cpu)
                        .flatten(0, -1),
                )
                .expect("a float tensor converts to Vec<f32>")
            }
        };
        let scale = norm.force_scale as f64;
        let width = norm.output_width();
        self.forces.clear();
        self.forces.extend(
            values[..width]
                .chunks(2)
                .map(|c| [c[0] as f64 * scale, c[1] as f64 * scale]),
        );
        let head = &values[width..width + 3];
        let net = [
            head[0] as f64 * norm.net_force_scale as f64,
            head[1] as f64 * norm.net_force_scale as f64,
        ];
        let torque = head[2] as f64 * norm.torque_scale as f64;
        wriggler_swimmer::loads::rigid_mode_completion(outline, &self.forces, net, torque).0
    }
}
