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

/// Partial sums per row of a matrix-vector product: enough independent accumulators to hide the latency
/// of vector additions (four rows at a time, each with this many lanes).
const LANES: usize = 16;

/// The sum of the partial sums, as a tree (halves added lane by lane, then again): four dependent additions
/// instead of fifteen in a row, which over the thousands of rows of a frame cost as much as the products.
#[inline(always)]
fn sum_lanes(lanes: &[f32; LANES]) -> f32 {
    const _: () = assert!(LANES == 16, "the last line adds four quarters");
    let mut half = [0.0f32; LANES / 2];
    for k in 0..LANES / 2 {
        half[k] = lanes[k] + lanes[k + LANES / 2];
    }
    let mut quarter = [0.0f32; LANES / 4];
    for k in 0..LANES / 4 {
        quarter[k] = half[k] + half[k + LANES / 4];
    }
    (quarter[0] + quarter[2]) + (quarter[1] + quarter[3])
}

/// `sum_k w_k x_k` over the part of the row beyond the last whole chunk of [`LANES`].
fn tail_dot(w: &[f32], x: &[f32]) -> f32 {
    let body = w.len() - w.len() % LANES;
    w[body..].iter().zip(&x[body..]).map(|(a, b)| a * b).sum()
}

/// `out[r] += sum_k W[r][k] x[k]` (W row-major, `x.len()` columns). Every row is summed in the same order
/// (per-lane partial sums over whole chunks, then the lanes, then the tail) whether it falls in a block of
/// four rows or not. The partial sums are fused multiply-adds (`mul_add`, one rounding), which are exactly
/// defined: the same values on a CPU with FMA instructions (x86-64 with AVX2 and FMA, every AArch64) as on
/// one that computes them in software, so results do not depend on the CPU; only the speed does.
#[inline(always)]
fn matvec_add_kernel(weight: &[f32], x: &[f32], out: &mut [f32]) {
    let inputs = x.len();
    let mut blocks = weight.chunks_exact(4 * inputs);
    let mut outs = out.chunks_exact_mut(4);
    for (rows, o) in (&mut blocks).zip(&mut outs) {
        let (w0, rest) = rows.split_at(inputs);
        let (w1, rest) = rest.split_at(inputs);
        let (w2, w3) = rest.split_at(inputs);
        let mut acc = [[0.0f32; LANES]; 4];
        for ((((xc, a), b), c), d) in x
            .chunks_exact(LANES)
            .zip(w0.chunks_exact(LANES))
            .zip(w1.chunks_exact(LANES))
            .zip(w2.chunks_exact(LANES))
            .zip(w3.chunks_exact(LANES))
        {
            for k in 0..LANES {
                acc[0][k] = a[k].mul_add(xc[k], acc[0][k]);
                acc[1][k] = b[k].mul_add(xc[k], acc[1][k]);
                acc[2][k] = c[k].mul_add(xc[k], acc[2][k]);
                acc[3][k] = d[k].mul_add(xc[k], acc[3][k]);
            }
        }
        for (o, (lanes, w)) in o.iter_mut().zip(acc.iter().zip([w0, w1, w2, w3])) {
            *o += sum_lanes(lanes) + tail_dot(w, x);
        }
    }
    for (o, w) in outs
        .into_remainder()
        .iter_mut()
        .zip(blocks.remainder().chunks_exact(inputs))
    {
        let mut lanes = [0.0f32; LANES];
        for (xc, a) in x.chunks_exact(LANES).zip(w.chunks_exact(LANES)) {
            for k in 0..LANES {
                lanes[k] = a[k].mul_add(xc[k], lanes[k]);
            }
        }
        *o += sum_lanes(&lanes) + tail_dot(w, x);
    }
}

/// Defines `fn $name(args)`, which runs `$kernel(args)` compiled for AVX2 and FMA (eight lanes per
/// instruction, fused multiply-adds in hardware) when the CPU has them, and as compiled for the baseline
/// otherwise: the same operations either way, so results do not depend on the CPU.
macro_rules! dispatch_avx2 {
    ($(#[$doc:meta])* fn $name:ident($($arg:ident: $ty:ty),*) => $kernel:ident) => {
        $(#[$doc])*
        fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2,fma")]
                fn avx2($($arg: $ty),*) {
                    $kernel($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    // The crate's one kind of unsafe call: a function compiled for AVX2 and FMA may only
                    // run on a CPU that has them.
                    #[allow(unsafe_code)]
                    // SAFETY: the CPU supports AVX2 and FMA, checked just above.
                    unsafe {
                        avx2($($arg),*)
                    };
                    return;
                }
            }
            $kernel($($arg),*)
        }
    };
}

dispatch_avx2! {
    /// `out += W x` ([`matvec_add_kernel`]), with the widest vector instructions the CPU has.
    fn matvec_add_dispatched(weight: &[f32], x: &[f32], out: &mut [f32]) => matvec_add_kernel
}

/// `out += W x`, with the widest vector instructions the CPU has.
fn matvec_add(weight: &[f32], x: &[f32], out: &mut [f32]) {
    debug_assert_eq!(weight.len(), x.len() * out.len());
    matvec_add_dispatched(weight, x, out)
}

impl Dense {
    fn outputs(&self) -> usize {
        self.bias.len()
    }

    /// `out = W x + b` (`out` resized).
    fn apply(&self, x: &[f32], out: &mut Vec<f32>) {
        out.clear();
        out.extend_from_slice(&self.bias);
        self.accumulate(x, out);
    }

    /// `out += W x` (no bias).
    fn accumulate(&self, x: &[f32], out: &mut [f32]) {
        debug_assert_eq!(x.len(), self.inputs);
        if self.inputs > 0 {
            matvec_add(&self.weight, x, out);
        }
    }

    /// `W x + b` for each of `inputs`, in blocks of [`PROJECTION_ROWS`] rows that stay in the L1 cache while
    /// every input passes through them, so the weights are read from memory once for all the inputs. Equal,
    /// value for value, to [`Dense::apply`] of each (the rows sum in the same order).
    fn apply_all(&self, inputs: &[Vec<f32>]) -> Vec<Vec<f32>> {
        let mut out: Vec<Vec<f32>> = inputs.iter().map(|_| self.bias.clone()).collect();
        if self.inputs == 0 {
            return out;
        }
        let rows = self.outputs();
        for r0 in (0..rows).step_by(PROJECTION_ROWS) {
            let r1 = (r0 + PROJECTION_ROWS).min(rows);
            let block = &self.weight[r0 * self.inputs..r1 * self.inputs];
            for (x, o) in inputs.iter().zip(&mut out) {
                debug_assert_eq!(x.len(), self.inputs);
                matvec_add(block, x, &mut o[r0..r1]);
            }
        }
        out
    }

    /// Columns `..at` (with the bias) and columns `at..` (without) as two layers whose sum is this one.
    fn split_columns(self, at: usize) -> (Dense, Dense) {
        let rows = self.outputs();
        let (mut first, mut rest) = (
            Vec::with_capacity(rows * at),
            Vec::with_capacity(rows * (self.inputs - at)),
        );
        for row in self.weight.chunks_exact(self.inputs) {
            first.extend_from_slice(&row[..at]);
            rest.extend_from_slice(&row[at..]);
        }
        (
            Dense {
                weight: first,
                bias: self.bias,
                inputs: at,
            },
            Dense {
                weight: rest,
                bias: vec![0.0; rows],
                inputs: self.inputs - at,
            },
        )
    }
}

/// Rows of a layer per block when many frames pass through it at once: a block (8 rows of the outline's 801
/// columns, 26 kB) stays in the L1 cache while every frame passes through it, so the layer's weights are
/// read from memory once per batch instead of once per frame.
const PROJECTION_ROWS: usize = 8;

/// Below this magnitude a value is set to 0 before it enters a product.
const NEGLIGIBLE: f32 = 1e-20;

/// `v`, or 0 where `|v| <` [`NEGLIGIBLE`]. A saturated gate (sigmoid of a large negative pre-activation)
/// leaves state values like 1e-30 whose products with the next matrix's weights are subnormal, and every
/// subnormal result takes a microcode assist of about a hundred cycles: about 25 such values per frame (of
/// a trained 3x128 LSTM's 768 state values) made its frame 1.8x slower than with random weights, because
/// each one is multiplied by every row of the next matrix. Their contribution to a pre-activation is far
/// below f32 resolution, so flushing them does not change the network's outputs.
#[inline(always)]
fn flush(v: f32) -> f32 {
    if v.abs() < NEGLIGIBLE { 0.0 } else { v }
}

/// The layers of an LSTM or Elman RNN. The first layer's input weights are split by columns: `layers[0].0`
/// sees the features known before the step (outline, frame interval), `live` the ones known only at the
/// step (the body's motion), so the first part can be computed for many frames at once.
#[derive(Clone, Debug)]
struct Recurrent {
    /// Per layer: input weights (bias = b_ih + b_hh) and recurrent weights.
    layers: Vec<(Dense, Dense)>,
    /// The first layer's weights of the live features.
    live: Dense,
}

/// `e^x` in f32 without a library call, so that the gate loops vectorise: `x = n ln 2 + r` with `|r| <=
/// ln 2 / 2` and Cephes' degree-7 polynomial for `e^r` (within 2 ulp of the correctly rounded value;
/// tested), `x` clamped to [-87, 88], where `e^x` stays a normal float. Branch-free and without a float to
/// integer conversion (Rust's `as i32` saturates, which keeps a loop from vectorising): `2^n` is built from
/// the bits of the rounding sum.
#[inline(always)]
fn exp(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // 1.5 x 2^23: adding and subtracting it rounds to the nearest integer without a rounding instruction,
    // and the sum's low mantissa bits are that integer.
    const ROUND: f32 = 12_582_912.0;
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.0, 88.0);
    let rounded = x * LOG2E + ROUND;
    let n = rounded - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.987_569_1e-4;
    let p = p * r + 1.398_199_9e-3;
    let p = p * r + 8.333_452e-3;
    let p = p * r + 4.166_579_6e-2;
    let p = p * r + 0.166_666_65;
    let p = p * r + 0.5;
    let e = p * r * r + r + 1.0;
    let n_bits = rounded.to_bits().wrapping_sub(ROUND.to_bits());
    e * f32::from_bits(n_bits.wrapping_add(127) << 23)
}

/// The LSTM cell update from the gate pre-activations `pre` (i, f, g, o blocks of `c.len()`).
#[inline(always)]
fn lstm_cell_kernel(pre: &[f32], c: &mut [f32], h: &mut [f32]) {
    let n = c.len();
    let (i, rest) = pre.split_at(n);
    let (f, rest) = rest.split_at(n);
    let (g, o) = rest.split_at(n);
    // Zipped slices rather than indices: no bounds checks, so the loop vectorises.
    for (((((c, h), i), f), g), o) in c.iter_mut().zip(h).zip(i).zip(f).zip(g).zip(o) {
        *c = flush(sigmoid(*f) * *c + sigmoid(*i) * tanh(*g));
        *h = flush(sigmoid(*o) * tanh(*c));
    }
}

dispatch_avx2! {
    /// The LSTM cell update ([`lstm_cell_kernel`]), with the widest vector instructions the CPU has.
    fn lstm_cell(pre: &[f32], c: &mut [f32], h: &mut [f32]) => lstm_cell_kernel
}

/// A recurrent layer's state update from its pre-activations `pre`: the LSTM cell, or the Elman RNN's tanh
/// (which has no cell state).
fn recurrent_update(lstm: bool, pre: &[f32], c: &mut [f32], h: &mut [f32]) {
    if lstm {
        lstm_cell(pre, c, h);
    } else {
        for (hk, p) in h.iter_mut().zip(pre) {
            *hk = flush(tanh(*p));
        }
    }
}

#[inline(always)]
fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + exp(-v))
}

/// `tanh v = 1 - 2 / (e^(2v) + 1)`: within 2e-7 of the true value (absolute; tested), which is what the
/// state needs.
#[inline(always)]
fn tanh(v: f32) -> f32 {
    1.0 - 2.0 / (exp(2.0 * v) + 1.0)
}

#[derive(Clone, Debug)]
enum Core {
    Lstm(Recurrent),
    Rnn(Recurrent),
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
#[derive(Clone, Debug, Default, PartialEq)]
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
    /// The weights of a network of `architecture` from its variables (as `VarStore::variables` names them),
    /// whose last `live_inputs` features are known only at the step (see [`NativeNet::project`]); errors
    /// name a missing variable.
    pub fn from_variables(
        architecture: &Architecture,
        vars: &HashMap<String, Tensor>,
        live_inputs: usize,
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
        let recurrent = |prefix: &str, layers: i64| -> Result<Recurrent, String> {
            let mut layers = (0..layers)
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
                .collect::<Result<Vec<_>, String>>()?;
            let first = &mut layers[0].0;
            let ahead = first.inputs.checked_sub(live_inputs).ok_or_else(|| {
                format!(
                    "{live_inputs} live inputs, but the first layer has {}",
                    first.inputs
                )
            })?;
            let (known, live) = std::mem::replace(
                first,
                Dense {
                    weight: Vec::new(),
                    bias: Vec::new(),
                    inputs: 0,
                },
            )
            .split_columns(ahead);
            *first = known;
            Ok(Recurrent { layers, live })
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
            Core::Lstm(net) | Core::Rnn(net) => NativeState {
                hidden: net
                    .layers
                    .iter()
                    .map(|(_, hh)| vec![0.0; hh.inputs])
                    .collect(),
                cell: net
                    .layers
                    .iter()
                    .map(|(_, hh)| vec![0.0; hh.inputs])
                    .collect(),
                past: Vec::new(),
            },
            Core::Resnet { .. } => NativeState::default(),
        }
    }

    fn recurrent(&self) -> Option<&Recurrent> {
        match &self.core {
            Core::Lstm(net) | Core::Rnn(net) => Some(net),
            Core::Resnet { .. } => None,
        }
    }

    /// Whether the network can take its first layer's projection of the known features computed ahead
    /// ([`NativeNet::project`], [`NativeNet::step_projected`]): the recurrent networks. The ResNet's first
    /// layer sees a window of frames and is evaluated at the step.
    pub fn projects_ahead(&self) -> bool {
        self.recurrent().is_some()
    }

    /// The first layer's input projection (bias included) of each frame's known features (all but the live
    /// ones), in one pass over the weights; None for a network that does not project ahead. Equal, value for
    /// value, to what [`NativeNet::step`] computes for the frame.
    pub fn project(&self, frames: &[&[f32]]) -> Option<Vec<Vec<f32>>> {
        let first = &self.recurrent()?.layers[0].0;
        let inputs: Vec<Vec<f32>> = frames
            .iter()
            .map(|f| f.iter().map(|&v| flush(v)).collect())
            .collect();
        Some(first.apply_all(&inputs))
    }

    /// Whole frames computed ahead: the outputs of a recurrent network without live features for the
    /// frames of known features `frames`, after `state`, each with the state after it; None for a network
    /// that has live features or is not recurrent. Computed layer by layer over all the frames, so that each
    /// input and head matrix is read once for the batch and each recurrent matrix (256 kB at 128 wide) stays
    /// in the cache while the frames pass through it, instead of the whole network (1.7 MB for a 3x128 LSTM
    /// of 400 points) being read for every frame. Equal, value for value, to [`NativeNet::step`] frame by
    /// frame: every product sums in the same order.
    pub fn run_ahead(
        &self,
        frames: &[&[f32]],
        state: &NativeState,
    ) -> Option<Vec<(Vec<f32>, NativeState)>> {
        let net = self.recurrent()?;
        if net.live.inputs > 0 {
            return None;
        }
        let lstm = matches!(self.core, Core::Lstm(_));
        let mut states: Vec<NativeState> = frames
            .iter()
            .map(|_| NativeState {
                hidden: Vec::with_capacity(net.layers.len()),
                cell: Vec::with_capacity(net.layers.len()),
                past: Vec::new(),
            })
            .collect();
        let mut features: Vec<Vec<f32>> = frames
            .iter()
            .map(|f| f.iter().map(|&v| flush(v)).collect())
            .collect();
        for (l, (ih, hh)) in net.layers.iter().enumerate() {
            let mut pre = ih.apply_all(&features);
            let (mut h, mut c) = (state.hidden[l].clone(), state.cell[l].clone());
            for ((p, x), s) in pre.iter_mut().zip(&mut features).zip(&mut states) {
                hh.accumulate(&h, p);
                recurrent_update(lstm, p, &mut c, &mut h);
                x.clone_from(&h);
                s.hidden.push(h.clone());
                s.cell.push(c.clone());
            }
        }
        Some(
            self.head
                .apply_all(&features)
                .into_iter()
                .zip(states)
                .collect(),
        )
    }

    /// The network's outputs for one frame of features `x`, after `state` (updated).
    pub fn step(&self, x: &[f32], state: &mut NativeState, out: &mut Vec<f32>) {
        if let Some(net) = self.recurrent() {
            let known = x.len() - net.live.inputs;
            let projected = self
                .project(&[&x[..known]])
                .expect("a recurrent network projects");
            self.step_projected(&projected[0], &x[known..], state, out);
            return;
        }
        let mut features: Vec<f32> = x.iter().map(|&v| flush(v)).collect();
        match &self.core {
            Core::Lstm(_) | Core::Rnn(_) => unreachable!("handled above"),
            Core::Resnet {
                input,
                blocks,
                history,
            } => {
                let current = features.clone();
                if state.past.is_empty() {
                    state.past = vec![current.clone(); *history];
                }
                let mut window = current.clone();
                for p in &state.past {
                    window.extend_from_slice(p);
                }
                input.apply(&window, &mut features);
                features.iter_mut().for_each(|v| *v = flush(v.max(0.0)));
                let mut mid = Vec::new();
                let mut delta = Vec::new();
                for (fc1, fc2) in blocks {
                    fc1.apply(&features, &mut mid);
                    mid.iter_mut().for_each(|v| *v = flush(v.max(0.0)));
                    fc2.apply(&mid, &mut delta);
                    for (z, d) in features.iter_mut().zip(&delta) {
                        *z = flush(*z + d);
                    }
                }
                if *history > 0 {
                    state.past.pop();
                    state.past.insert(0, current);
                }
            }
        }
        debug_assert_eq!(self.head.inputs, features.len());
        self.head.apply(&features, out);
        debug_assert_eq!(out.len(), self.head.outputs());
    }

    /// [`NativeNet::step`] of a recurrent network from the first layer's projection of the frame's known
    /// features ([`NativeNet::project`]) and its `live` features.
    ///
    /// # Panics
    /// For a network that does not project ahead.
    pub fn step_projected(
        &self,
        projected: &[f32],
        live: &[f32],
        state: &mut NativeState,
        out: &mut Vec<f32>,
    ) {
        let net = self
            .recurrent()
            .expect("step_projected needs a recurrent network");
        let lstm = matches!(self.core, Core::Lstm(_));
        let mut features = Vec::new();
        let mut pre = Vec::new();
        for (l, (ih, hh)) in net.layers.iter().enumerate() {
            if l == 0 {
                pre.clear();
                pre.extend_from_slice(projected);
                let live: Vec<f32> = live.iter().map(|&v| flush(v)).collect();
                net.live.accumulate(&live, &mut pre);
            } else {
                ih.apply(&features, &mut pre);
            }
            hh.accumulate(&state.hidden[l], &mut pre);
            let h = &mut state.hidden[l];
            recurrent_update(lstm, &pre, &mut state.cell[l], h);
            features.clone_from(h);
        }
        self.head.apply(&features, out);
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
        let _generator = crate::train::generator();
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
            // With the last 3 features live (as the body's motion is) and with none.
            for live in [0, 3] {
                let native =
                    NativeNet::from_variables(architecture, &vs.variables(), live).unwrap();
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
                            "{architecture}, {live} live: frame {t}: {a} vs {b}"
                        );
                    }
                }
            }
        }
    }

    /// The vectorisable exponential, sigmoid and tanh against the standard library's over the range a
    /// network's pre-activations take.
    #[test]
    fn the_gate_functions_match_the_standard_library() {
        let (mut exp_rel, mut sig_abs, mut tanh_abs) = (0.0f64, 0.0f64, 0.0f64);
        for k in -200_000..=200_000 {
            let x = k as f32 * 4e-4;
            let want = (x as f64).exp();
            exp_rel = exp_rel.max(((exp(x) as f64) - want).abs() / want);
            sig_abs = sig_abs.max((sigmoid(x) as f64 - 1.0 / (1.0 + (-x as f64).exp())).abs());
            tanh_abs = tanh_abs.max((tanh(x) as f64 - (x as f64).tanh()).abs());
        }
        eprintln!(
            "exp: {exp_rel:.2e} relative; sigmoid {sig_abs:.2e}, tanh {tanh_abs:.2e} absolute"
        );
        assert!(exp_rel < 2.5e-7, "exp off by {exp_rel}");
        assert!(sig_abs < 2e-7 && tanh_abs < 2e-7, "{sig_abs} {tanh_abs}");
        assert_eq!(exp(-200.0), exp(-87.0));
        assert!(exp(-87.0) > f32::MIN_POSITIVE && exp(88.0).is_finite());
    }

    /// The recurrent architectures, small.
    fn recurrent() -> [Architecture; 2] {
        [
            Architecture::Lstm {
                layers: 3,
                hidden: 24,
            },
            Architecture::Rnn {
                layers: 2,
                hidden: 20,
            },
        ]
    }

    /// `frames` frames of `inputs` standard-normal features (libtorch's generator, as seeded).
    fn random_frames(frames: usize, inputs: usize) -> Vec<Vec<f32>> {
        (0..frames)
            .map(|_| values(&Tensor::randn([inputs as i64], (Kind::Float, Device::Cpu))))
            .collect()
    }

    /// The first layer projected for all frames at once, then stepped with the live features, gives exactly
    /// (bit for bit) the outputs of stepping each frame whole.
    #[test]
    fn projecting_frames_ahead_changes_no_output() {
        let _generator = crate::train::generator();
        for architecture in recurrent() {
            tch::manual_seed(9);
            let vs = nn::VarStore::new(Device::Cpu);
            let (inputs, live, frames) = (45usize, 3usize, 11usize);
            let _net = ForceNet::new(&vs.root(), &architecture, inputs as i64, 17);
            let native = NativeNet::from_variables(&architecture, &vs.variables(), live).unwrap();
            assert!(native.projects_ahead());
            let x = random_frames(frames, inputs);
            let known: Vec<&[f32]> = x.iter().map(|f| &f[..inputs - live]).collect();
            let projected = native.project(&known).unwrap();
            let (mut whole, mut split) = (native.zero_state(), native.zero_state());
            let (mut a, mut b) = (Vec::new(), Vec::new());
            for (f, p) in x.iter().zip(&projected) {
                native.step(f, &mut whole, &mut a);
                native.step_projected(p, &f[inputs - live..], &mut split, &mut b);
                assert_eq!(a, b, "{architecture}");
            }
        }
        let resnet = Architecture::Resnet {
            layers: 1,
            width: 8,
            history: 3,
        };
        let vs = nn::VarStore::new(Device::Cpu);
        let _net = ForceNet::new(&vs.root(), &resnet, 10, 4);
        let native = NativeNet::from_variables(&resnet, &vs.variables(), 0).unwrap();
        assert!(!native.projects_ahead() && native.project(&[&[0.0; 10]]).is_none());
        assert!(
            native
                .run_ahead(&[&[0.0; 10]], &native.zero_state())
                .is_none()
        );
    }

    /// Frames run ahead layer by layer, from a state some frames in, give exactly (bit for bit) the outputs
    /// and states of stepping each frame whole; a network with live features does not run ahead.
    #[test]
    fn running_frames_ahead_changes_no_output() {
        let _generator = crate::train::generator();
        for architecture in recurrent() {
            tch::manual_seed(11);
            let vs = nn::VarStore::new(Device::Cpu);
            let (inputs, outputs, frames) = (45usize, 19i64, 13usize);
            let _net = ForceNet::new(&vs.root(), &architecture, inputs as i64, outputs);
            let native = NativeNet::from_variables(&architecture, &vs.variables(), 0).unwrap();
            let x = random_frames(frames, inputs);
            let mut state = native.zero_state();
            let mut out = Vec::new();
            for f in &x[..4] {
                native.step(f, &mut state, &mut out);
            }
            let later: Vec<&[f32]> = x[4..].iter().map(Vec::as_slice).collect();
            let ahead = native.run_ahead(&later, &state).unwrap();
            assert_eq!(ahead.len(), frames - 4);
            for (f, (outputs, after)) in later.iter().zip(&ahead) {
                native.step(f, &mut state, &mut out);
                assert_eq!(&out, outputs, "{architecture}");
                assert_eq!(&state, after, "{architecture}");
            }
            let live = NativeNet::from_variables(&architecture, &vs.variables(), 3).unwrap();
            assert!(live.run_ahead(&later, &live.zero_state()).is_none());
        }
    }
}
