//! The force networks: LSTM and Elman RNN sequence models over the outline sequence, and a feed-forward
//! residual network that sees the current and the previous `history` frames. All map per-frame features
//! (see [`crate::norm`]) to the normalised force on every outline point.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt;
use tch::nn::{self, Module, RNN};
use tch::{Device, Kind, Tensor};

/// Which network, and its size.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Architecture {
    /// Stacked LSTM, then a linear head.
    Lstm {
        /// LSTM layers (1-8).
        layers: i64,
        /// Hidden units per layer.
        hidden: i64,
    },
    /// Stacked Elman RNN (tanh), then a linear head.
    Rnn {
        /// RNN layers (1-8).
        layers: i64,
        /// Hidden units per layer.
        hidden: i64,
    },
    /// Linear input layer on the current and previous `history` frames, residual blocks
    /// (h + W2 relu(W1 h)), then a linear head.
    Resnet {
        /// Residual blocks (1-8).
        layers: i64,
        /// Units per layer.
        width: i64,
        /// Previous frames seen besides the current one.
        history: i64,
    },
}

impl Architecture {
    /// `lstm`, `rnn` or `resnet`.
    pub fn kind(&self) -> &'static str {
        match self {
            Architecture::Lstm { .. } => "lstm",
            Architecture::Rnn { .. } => "rnn",
            Architecture::Resnet { .. } => "resnet",
        }
    }

    /// Depth (layers or blocks).
    pub fn layers(&self) -> i64 {
        match self {
            Architecture::Lstm { layers, .. }
            | Architecture::Rnn { layers, .. }
            | Architecture::Resnet { layers, .. } => *layers,
        }
    }

    /// Width (hidden units).
    pub fn width(&self) -> i64 {
        match self {
            Architecture::Lstm { hidden, .. } | Architecture::Rnn { hidden, .. } => *hidden,
            Architecture::Resnet { width, .. } => *width,
        }
    }

    /// Range checks: `(field, message)` on failure.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        if !(1..=8).contains(&self.layers()) {
            return Err(("layers", format!("must be in 1..=8, got {}", self.layers())));
        }
        let width_field = if matches!(self, Architecture::Resnet { .. }) {
            "width"
        } else {
            "hidden"
        };
        if !(1..=4096).contains(&self.width()) {
            return Err((
                width_field,
                format!("must be in 1..=4096, got {}", self.width()),
            ));
        }
        if let Architecture::Resnet { history, .. } = self
            && !(0..=16).contains(history)
        {
            return Err(("history", format!("must be in 0..=16, got {history}")));
        }
        Ok(())
    }
}

impl fmt::Display for Architecture {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Architecture::Resnet { history, .. } => write!(
                f,
                "{} {}x{} (history {history})",
                self.kind(),
                self.layers(),
                self.width()
            ),
            _ => write!(f, "{} {}x{}", self.kind(), self.layers(), self.width()),
        }
    }
}

/// A stacked Elman RNN on libtorch's fused `rnn_tanh`, initialised like PyTorch's `nn.RNN`.
#[derive(Debug)]
struct Elman {
    weights: Vec<Tensor>,
    layers: i64,
    hidden: i64,
}

impl Elman {
    fn new(p: &nn::Path, input: i64, hidden: i64, layers: i64) -> Self {
        let bound = 1.0 / (hidden as f64).sqrt();
        let init = nn::Init::Uniform {
            lo: -bound,
            up: bound,
        };
        let mut weights = Vec::new();
        for layer in 0..layers {
            let width = if layer == 0 { input } else { hidden };
            weights.push(p.var(&format!("weight_ih_l{layer}"), &[hidden, width], init));
            weights.push(p.var(&format!("weight_hh_l{layer}"), &[hidden, hidden], init));
            weights.push(p.var(&format!("bias_ih_l{layer}"), &[hidden], init));
            weights.push(p.var(&format!("bias_hh_l{layer}"), &[hidden], init));
        }
        Self {
            weights,
            layers,
            hidden,
        }
    }

    fn seq(&self, x: &Tensor, h: &Tensor) -> (Tensor, Tensor) {
        x.rnn_tanh(h, &self.weights, true, self.layers, 0.0, false, false, true)
    }
}

#[derive(Debug)]
enum Core {
    Lstm(nn::LSTM),
    Rnn(Elman),
    Resnet {
        input: nn::Linear,
        blocks: Vec<(nn::Linear, nn::Linear)>,
        history: i64,
    },
}

/// What a network carries from one chunk of frames to the next.
#[derive(Debug)]
pub enum State {
    /// LSTM hidden and cell state.
    Lstm(nn::LSTMState),
    /// RNN hidden state, `[layers, batch, hidden]`.
    Rnn(Tensor),
    /// The last `history` input frames, `[batch, history, features]` (None before the first frame: the first
    /// frame is then repeated).
    Resnet(Option<Tensor>),
}

impl State {
    /// The same state cut from the graph (truncated backpropagation through time).
    pub fn detach(&self) -> State {
        match self {
            State::Lstm(s) => State::Lstm(nn::LSTMState((s.0.0.detach(), s.0.1.detach()))),
            State::Rnn(h) => State::Rnn(h.detach()),
            State::Resnet(h) => State::Resnet(h.as_ref().map(Tensor::detach)),
        }
    }
}

/// A force network: per-frame features in, normalised per-point forces out.
#[derive(Debug)]
pub struct ForceNet {
    architecture: Architecture,
    core: Core,
    head: nn::Linear,
    device: Device,
}

fn lstm_config(layers: i64, hidden: i64) -> nn::RNNConfig {
    let bound = 1.0 / (hidden as f64).sqrt();
    let init = nn::Init::Uniform {
        lo: -bound,
        up: bound,
    };
    nn::RNNConfig {
        num_layers: layers,
        batch_first: true,
        w_ih_init: init,
        w_hh_init: init,
        b_ih_init: Some(init),
        b_hh_init: Some(init),
        ..Default::default()
    }
}

impl ForceNet {
    /// A freshly initialised network under `p` for `input` features and `output` values per frame.
    pub fn new(p: &nn::Path, architecture: &Architecture, input: i64, output: i64) -> Self {
        let (core, last) = match *architecture {
            Architecture::Lstm { layers, hidden } => (
                Core::Lstm(nn::lstm(
                    p / "lstm",
                    input,
                    hidden,
                    lstm_config(layers, hidden),
                )),
                hidden,
            ),
            Architecture::Rnn { layers, hidden } => (
                Core::Rnn(Elman::new(&(p / "rnn"), input, hidden, layers)),
                hidden,
            ),
            Architecture::Resnet {
                layers,
                width,
                history,
            } => {
                let input_layer = nn::linear(
                    p / "input",
                    input * (history + 1),
                    width,
                    Default::default(),
                );
                let blocks = (0..layers)
                    .map(|k| {
                        let b = p / format!("block{k}");
                        (
                            nn::linear(&b / "fc1", width, width, Default::default()),
                            nn::linear(&b / "fc2", width, width, Default::default()),
                        )
                    })
                    .collect();
                (
                    Core::Resnet {
                        input: input_layer,
                        blocks,
                        history,
                    },
                    width,
                )
            }
        };
        let head = nn::linear(p / "head", last, output, Default::default());
        Self {
            architecture: architecture.clone(),
            core,
            head,
            device: p.device(),
        }
    }

    /// The architecture.
    pub fn architecture(&self) -> &Architecture {
        &self.architecture
    }

    /// The state before the first frame, for `batch` sequences.
    pub fn zero_state(&self, batch: i64) -> State {
        match &self.core {
            Core::Lstm(l) => State::Lstm(l.zero_state(batch)),
            Core::Rnn(r) => State::Rnn(Tensor::zeros(
                [r.layers, batch, r.hidden],
                (Kind::Float, self.device),
            )),
            Core::Resnet { .. } => State::Resnet(None),
        }
    }

    /// Forces for the frames `x` (`[batch, time, features]`) following `state`; returns
    /// `[batch, time, outputs]` and the state after the last frame.
    pub fn forward(&self, x: &Tensor, state: &State) -> (Tensor, State) {
        let (features, next) = match (&self.core, state) {
            (Core::Lstm(l), State::Lstm(s)) => {
                let (out, s) = l.seq_init(x, s);
                (out, State::Lstm(s))
            }
            (Core::Rnn(r), State::Rnn(h)) => {
                let (out, h) = r.seq(x, h);
                (out, State::Rnn(h))
            }
            (
                Core::Resnet {
                    input,
                    blocks,
                    history,
                },
                State::Resnet(past),
            ) => {
                let (h, t) = (*history, x.size()[1]);
                let past = match past {
                    Some(p) => p.shallow_clone(),
                    None => x.narrow(1, 0, 1).repeat([1, h, 1]),
                };
                let padded = Tensor::cat(&[&past, x], 1);
                // Frame t sees frames t, t-1, ..., t-h.
                let windows: Vec<Tensor> = (0..=h).map(|k| padded.narrow(1, h - k, t)).collect();
                let mut z = input.forward(&Tensor::cat(&windows, 2)).relu();
                for (fc1, fc2) in blocks {
                    z = &z + fc2.forward(&fc1.forward(&z).relu());
                }
                let keep = padded.size()[1];
                (z, State::Resnet(Some(padded.narrow(1, keep - h, h))))
            }
            _ => panic!("state of another architecture passed to ForceNet::forward"),
        };
        (self.head.forward(&features), next)
    }
}

/// Number of trainable values in a variable store.
pub fn parameter_count(vs: &nn::VarStore) -> i64 {
    vs.trainable_variables()
        .iter()
        .map(Tensor::numel)
        .map(|n| n as i64)
        .sum()
}
