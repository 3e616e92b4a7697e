//! Single-frame inference in plain Rust (f32) from a trained network's weights.
//!
//! A surrogate rollout calls the network once per frame, one frame at a time: the arithmetic of a 3x128 LSTM
//! step is under a megaflop, and libtorch's per-call overhead (about 0.7 ms for the graph of small
//! operations) is what a step costs there. This evaluates the same layers directly: PyTorch's LSTM (gates
//! i, f, g, o; both bias vectors), the Elman RNN (tanh), and the residual network over the current and the
//! `history` previous frames (the first frame repeated before the sequence starts), then the linear head.

use crate::model::Architecture;
use std::collections::HashMap;
use tch::{Device, Kind, Tensor};

/// A dense layer `y = W x + b`, W row-major `[outputs][inputs]`.
#[derive(Clone, Debug)]
struct Dense {
    weight: Vec<f32>,
    bias: Vec<f32>,
    inputs: usize,
}

/// `sum_i a_i b_i` with eight independent partial sums, which the compiler keeps in vector registers.
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            lanes[k] += x[k] * y[k];
        }
    }
    let tail: f32 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    lanes.iter().sum::<f32>() + tail
}

impl Dense {
    fn outputs(&self) -> usize {
        self.bias.len()
    }

    /// `out = W x + b` (`out` resized).
    fn apply(&self, x: &[f32], out: &mut Vec<f32>) {
        out.clear();
        out.extend(
            self.weight
                .chunks_exact(self.inputs)
                .zip(&self.bias)
                .map(|(row, b)| b + dot(row, x)),
        );
    }

    /// `out += W x` (no bias).
    fn accumulate(&self, x: &[f32], out: &mut [f32]) {
        for (o, row) in out.iter_mut().zip(self.weight.chunks_exact(self.inputs)) {
            *o += dot(row, x);
        }
    }
}

#[derive(Clone, Debug)]
enum Core {
    /// Per layer: input weights (bias = b_ih + b_hh) and recurrent weights.
    Lstm(Vec<(Dense, Dense)>),
    /// Per layer: input weights (bias = b_ih + b_hh) and recurrent weights.
    Rnn(Vec<(Dense, Dense)>),
    Resnet {
        input: Dense,
        blocks: Vec<(Dense, Dense)>,
        history: usize,
    },
}

/// The network's weights as plain arrays.
#[derive(Clone, Debug)]
pub struct NativeNet {
    core: Core,
    head: Dense,
}

/// What a [`NativeNet`] carries from one frame to the next.
#[derive(Clone, Debug, Default)]
pub struct NativeState {
    hidden: Vec<Vec<f32>>,
    cell: Vec<Vec<f32>>,
    /// ResNet: the previous frames, most recent first.
    past: Vec<Vec<f32>>,
}

fn values(t: &Tensor) -> Vec<f32> {
    Vec::<f32>::try_from(t.to_device(Device::Cpu).to_kind(Kind::Float).flatten(0, -1))
        .expect("a float tensor converts to Vec<f32>")
}

impl NativeNet {
    /// The weights of a network of `architecture` from its variables (as `VarStore::variables` names them);
    /// errors name a missing variable.
    pub fn from_variables(
        architecture: &Architecture,
        vars: &HashMap<String, Tensor>,
    ) -> Result<Self, String> {
        let get = |name: &str| {
            vars.get(name)
                .ok_or_else(|| format!("the network has no variable `{name}`"))
        };
        let dense = |w: &str, b: &[&str]| -> Result<Dense, String> {
            let weight = get(w)?;
            let inputs = *weight.size().last().expect("a 2-d weight") as usize;
            let mut bias = vec![0.0f32; weight.size()[0] as usize];
            for name in b {
                for (acc, v) in bias.iter_mut().zip(values(get(name)?)) {
                    *acc += v;
                }
            }
            Ok(Dense {
                weight: values(weight),
                bias,
                inputs,
            })
        };
        let recurrent = |prefix: &str, layers: i64| -> Result<Vec<(Dense, Dense)>, String> {
            (0..layers)
                .map(|l| {
                    Ok((
                        dense(
                            &format!("{prefix}.weight_ih_l{l}"),
                            &[
                                &format!("{prefix}.bias_ih_l{l}"),
                                &format!("{prefix}.bias_hh_l{l}"),
                            ],
                        )?,
                        dense(&format!("{prefix}.weight_hh_l{l}"), &[])?,
                    ))
                })
                .collect()
        };
        let core = match *architecture {
            Architecture::Lstm { layers, .. } => Core::Lstm(recurrent("lstm", layers)?),
            Architecture::Rnn { layers, .. } => Core::Rnn(recurrent("rnn", layers)?),
            Architecture::Resnet {
                layers, history, ..
            } => Core::Resnet {
                input: dense("input.weight", &["input.bias"])?,
                blocks: (0..layers)
                    .map(|k| {
                        Ok((
                            dense(
                                &format!("block{k}.fc1.weight"),
                                &[&format!("block{k}.fc1.bias")],
                            )?,
                            dense(
                                &format!("block{k}.fc2.weight"),
                                &[&format!("block{k}.fc2.bias")],
                            )?,
                        ))
                    })
                    .collect::<Result<_, String>>()?,
                history: history as usize,
            },
        };
        Ok(Self {
            core,
            head: dense("head.weight", &["head.bias"])?,
        })
    }

    /// The state before the first frame.
    pub fn zero_state(&self) -> NativeState {
        match &self.core {
            Core::Lstm(layers) | Core::Rnn(layers) => NativeState {
                hidden: layers.iter().map(|(_, hh)| vec![0.0; hh.inputs]).collect(),
                cell: layers.iter().map(|(_, hh)| vec![0.0; hh.inputs]).collect(),
                past: Vec::new(),
            },
            Core::Resnet { .. } => NativeState::default(),
        }
    }

    /// The network's outputs for one frame of features `x`, after `state` (updated).
    pub fn step(&self, x: &[f32], state: &mut NativeState, out: &mut Vec<f32>) {
        let sigmoid = |v: f32| 1.0 / (1.0 + (-v).exp());
        let mut features = x.to_vec();
        let mut pre = Vec::new();
        match &self.core {
            Core::Lstm(layers) => {
                for (l, (ih, hh)) in layers.iter().enumerate() {
                    let n = hh.inputs;
                    ih.apply(&features, &mut pre);
                    hh.accumulate(&state.hidden[l], &mut pre);
                    let (h, c) = (&mut state.hidden[l], &mut state.cell[l]);
                    for k in 0..n {
                        let i = sigmoid(pre[k]);
                        let f = sigmoid(pre[n + k]);
                        let g = pre[2 * n + k].tanh();
                        let o = sigmoid(pre[3 * n + k]);
                        c[k] = f * c[k] + i * g;
                        h[k] = o * c[k].tanh();
                    }
                    features.clone_from(h);
                }
            }
            Core::Rnn(layers) => {
                for (l, (ih, hh)) in layers.iter().enumerate() {
                    ih.apply(&features, &mut pre);
                    hh.accumulate(&state.hidden[l], &mut pre);
                    let h = &mut state.hidden[l];
                    for (hk, p) in h.iter_mut().zip(&pre) {
                        *hk = p.tanh();
                    }
                    features.clone_from(h);
                }
            }
            Core::Resnet {
                input,
                blocks,
                history,
            } => {
                if state.past.is_empty() {
                    state.past = vec![x.to_vec(); *history];
                }
                let mut window = x.to_vec();
                for p in &state.past {
                    window.extend_from_slice(p);
                }
                input.apply(&window, &mut features);
                features.iter_mut().for_each(|v| *v = v.max(0.0));
                let mut mid = Vec::new();
                let mut delta = Vec::new();
                for (fc1, fc2) in blocks {
                    fc1.apply(&features, &mut mid);
                    mid.iter_mut().for_each(|v| *v = v.max(0.0));
                    fc2.apply(&mid, &mut delta);
                    for (z, d) in features.iter_mut().zip(&delta) {
                        *z += d;
                    }
                }
                if *history > 0 {
                    state.past.pop();
                    state.past.insert(0, x.to_vec());
                }
            }
        }
        debug_assert_eq!(self.head.inputs, features.len());
        self.head.apply(&features, out);
        debug_assert_eq!(out.len(), self.head.outputs());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::ForceNet;
    use tch::nn;

    /// Every architecture, random weights, 12 frames: the plain-Rust steps equal libtorch's whole-sequence
    /// forward to f32 rounding.
    #[test]
    fn native_steps_match_the_libtorch_network() {
        let architectures = [
            Architecture::Lstm {
                layers: 3,
                hidden: 24,
            },
            Architecture::Rnn {
                layers: 2,
                hidden: 20,
            },
            Architecture::Resnet {
                layers: 2,
                width: 32,
                history: 3,
            },
        ];
        for architecture in &architectures {
            tch::manual_seed(5);
            let vs = nn::VarStore::new(Device::Cpu);
            let (inputs, outputs, frames) = (37i64, 19i64, 12i64);
            let net = ForceNet::new(&vs.root(), architecture, inputs, outputs);
            let x = Tensor::randn([1, frames, inputs], (Kind::Float, Device::Cpu));
            let (whole, _) = tch::no_grad(|| net.forward(&x, &net.zero_state(1)));
            let native = NativeNet::from_variables(architecture, &vs.variables()).unwrap();
            let mut state = native.zero_state();
            let mut out = Vec::new();
            for t in 0..frames {
                let frame = values(&x.get(0).get(t));
                native.step(&frame, &mut state, &mut out);
                let want = values(&whole.get(0).get(t));
                let scale = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
                for (a, b) in out.iter().zip(&want) {
                    assert!(
                        (a - b).abs() <= 1e-5 * scale.max(1.0),
                        "{architecture}: frame {t}: {a} vs {b}"
                    );
                }
            }
        }
    }
}
