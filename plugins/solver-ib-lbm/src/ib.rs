//! The immersed boundary: regularised delta kernels and multi-direct forcing of Lagrangian markers onto the
//! lattice.
//!
//! Multi-direct forcing (Wang, Fan & Luo, J. Comput. Phys. 227, 2008): interpolate the unforced velocity to
//! the markers, add the force density 2 rho (U_target - U_marker) that would correct it, spread that force
//! back and update the nodal velocity by F / (2 rho) (the half-force velocity of Guo's scheme), and repeat.
//! Marker weights are the arc length each marker stands for, so the forcing does not depend on the marker
//! spacing.

use crate::lattice::{Edge, Edges, FluidView, Lattice};
use rayon::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// Regularised delta functions (one-dimensional factors of the tensor-product kernel).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum Kernel {
    /// Peskin's 4-point function (support 4 x 4 nodes).
    #[default]
    Peskin4,
    /// Roma's 3-point function (support 3 x 3 nodes).
    Roma3,
}

impl Kernel {
    /// Half-width of the support (lattice units).
    pub fn radius(self) -> f64 {
        match self {
            Kernel::Peskin4 => 2.0,
            Kernel::Roma3 => 1.5,
        }
    }

    /// The first node of the support of a marker at coordinate `x` along one axis and the weights of the
    /// support's nodes `first, first + 1, ...` (`MAX_KERNEL_WIDTH` of them, those past the kernel's width
    /// zero): [`Kernel::weight`] of each node's distance. For Peskin's function the four distances 1 + d, d,
    /// 1 - d and 2 - d (d the offset from the node below) share one square root, sqrt(1 + 4 d - 4 d^2), so an
    /// axis costs one root instead of four.
    #[inline]
    pub fn weights(self, x: f64) -> (i64, [f64; MAX_KERNEL_WIDTH]) {
        match self {
            Kernel::Peskin4 => {
                let below = x.floor();
                let d = x - below;
                let root = (1.0 + 4.0 * d * (1.0 - d)).sqrt();
                let eighth = 0.125;
                (
                    self.first_node(x),
                    [
                        eighth * (3.0 - 2.0 * d - root),
                        eighth * (3.0 - 2.0 * d + root),
                        eighth * (1.0 + 2.0 * d + root),
                        eighth * (1.0 + 2.0 * d - root),
                    ],
                )
            }
            Kernel::Roma3 => {
                let first = self.first_node(x);
                let mut w = [0.0; MAX_KERNEL_WIDTH];
                for (k, w) in w.iter_mut().enumerate().take(3) {
                    *w = self.weight(x - (first + k as i64) as f64);
                }
                (first, w)
            }
        }
    }

    /// The first node of the support of a marker at coordinate `x` along one axis (as [`Kernel::weights`]
    /// gives it).
    #[inline]
    pub fn first_node(self, x: f64) -> i64 {
        match self {
            Kernel::Peskin4 => x.floor() as i64 - 1,
            Kernel::Roma3 => (x - self.radius()).floor() as i64 + 1,
        }
    }

    /// Nodes of the support along one axis.
    fn width(self) -> usize {
        match self {
            Kernel::Peskin4 => 4,
            Kernel::Roma3 => 3,
        }
    }

    /// phi(r).
    pub fn weight(self, r: f64) -> f64 {
        let r = r.abs();
        match self {
            Kernel::Peskin4 => {
                if r <= 1.0 {
                    (3.0 - 2.0 * r + (1.0 + 4.0 * r - 4.0 * r * r).sqrt()) / 8.0
                } else if r < 2.0 {
                    (5.0 - 2.0 * r - (-7.0 + 12.0 * r - 4.0 * r * r).max(0.0).sqrt()) / 8.0
                } else {
                    0.0
                }
            }
            Kernel::Roma3 => {
                if r <= 0.5 {
                    (1.0 + (1.0 - 3.0 * r * r).sqrt()) / 3.0
                } else if r < 1.5 {
                    let s = 1.0 - r;
                    (5.0 - 3.0 * r - (1.0 - 3.0 * s * s).max(0.0).sqrt()) / 6.0
                } else {
                    0.0
                }
            }
        }
    }
}

/// How the forcing's marker equations are solved.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ForcingMethod {
    /// Multi-direct forcing: Jacobi sweeps that add each marker's slip correction, 2 rho (U - u) times its
    /// weight, every iteration (Wang, Fan & Luo 2008).
    #[default]
    MultiDirect,
    /// The same marker equations (interpolated velocity of the spread forces = target) solved by
    /// preconditioned conjugate gradients, with the multi-direct correction as the preconditioner, started
    /// from the last step's marker forces (the final forcing from the predicted one's): an iteration costs
    /// what a sweep does, and the swimmer's final forcing reaches the tolerance in most steps in a few.
    ConjugateGradient,
}

impl ForcingMethod {
    fn is_default(&self) -> bool {
        *self == ForcingMethod::MultiDirect
    }
}

/// Settings of the immersed-boundary forcing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct IbConfig {
    /// Delta kernel. Default `peskin4`.
    pub kernel: Kernel,
    /// Most forcing iterations per time step. Default 5, at which the swimmer's forcing stops at the cap
    /// in every step without reaching `tolerance` (each rollout's solver setup records by how much).
    pub iterations: u32,
    /// Stop iterating when the largest marker slip is below this fraction of the reference speed. Default 1e-3.
    pub tolerance: f64,
    /// Place the markers of rigid cylinders this many lattice spacings inside the true surface, to offset
    /// the outward smearing of the kernel that makes the effective body larger (Breugem, J. Comput. Phys.
    /// 231, 2012, uses 0.3 with multi-direct forcing). Default 0.
    pub retraction: f64,
    /// The same for the swimmer's outline: each outline marker moves this many lattice spacings towards the
    /// opposite side of the body (along the chord to the marker at the same arc length on the other side),
    /// by at most a quarter of the body's thickness there. Default 0 (left out of the settings' hash then, so
    /// rollouts recorded before it existed stay cached).
    #[serde(skip_serializing_if = "is_zero")]
    pub swimmer_retraction: f64,
    /// Place the swimmer's markers along its outline this many lattice spacings apart (on average, resampled
    /// evenly along the outline's points when the body is added), instead of one marker per outline point;
    /// the force of each marker is shared among the outline points near it ([`share_resampled_forces`]), so
    /// the lake still gets one force per point. The 400 outline points are a quarter of a spacing apart at 48
    /// cells per body length and one spacing at 192: markers denser than the kernel resolves make the marker
    /// equations nearly singular, and a spacing that changes with resolution changes the discretisation.
    /// Default 0: every outline point is a marker (left out of the settings' hash then).
    #[serde(skip_serializing_if = "is_zero")]
    pub swimmer_marker_spacing: f64,
    /// How the marker equations are solved. Default `multi-direct` (left out of the settings' hash then).
    #[serde(skip_serializing_if = "ForcingMethod::is_default")]
    pub method: ForcingMethod,
    /// Spacing of the markers that fill a free body (the swimmer, a free cylinder), in lattice spacings, in
    /// [0.5, 2]: dense enough for the 4-point kernel to give a smooth force inside. Default 2 (left out of the
    /// settings' hash then), which costs a fraction of the outline's forcing; 1 brings the swimmer at 64
    /// cells per body length closer to 128 in the first and third cycles at 1.5 times the cost (README,
    /// "Validation"); 4 ran away in the first step at 128 cells.
    #[serde(skip_serializing_if = "is_default_interior_spacing")]
    pub interior_spacing: f64,
}

/// The default [`IbConfig::interior_spacing`] (lattice spacings).
pub const INTERIOR_SPACING: f64 = 2.0;

fn is_zero(value: &f64) -> bool {
    *value == 0.0
}

fn is_default_interior_spacing(value: &f64) -> bool {
    *value == INTERIOR_SPACING
}

impl Default for IbConfig {
    fn default() -> Self {
        Self {
            kernel: Kernel::Peskin4,
            iterations: 5,
            tolerance: 1e-3,
            retraction: 0.0,
            swimmer_retraction: 0.0,
            swimmer_marker_spacing: 0.0,
            method: ForcingMethod::MultiDirect,
            interior_spacing: INTERIOR_SPACING,
        }
    }
}

impl IbConfig {
    /// Checks the settings; the issue's path is relative to the settings (`iterations`, ...).
    pub fn check(&self) -> Result<(), wriggler_plugin::ConfigIssue> {
        use wriggler_plugin::ConfigIssue;
        if !(1..=100).contains(&self.iterations) {
            return Err(ConfigIssue::at(
                "iterations",
                format!("must be in 1..=100, got {}", self.iterations),
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0) {
            return Err(ConfigIssue::at(
                "tolerance",
                format!("must be positive, got {}", self.tolerance),
            ));
        }
        for (field, value, range) in [
            ("retraction", self.retraction, 0.0..=2.0),
            ("swimmer_retraction", self.swimmer_retraction, 0.0..=2.0),
            (
                "swimmer_marker_spacing",
                self.swimmer_marker_spacing,
                0.0..=4.0,
            ),
            ("interior_spacing", self.interior_spacing, 0.5..=2.0),
        ] {
            if !range.contains(&value) {
                return Err(ConfigIssue::at(
                    field,
                    format!(
                        "must be in [{}, {}] lattice spacings, got {value}",
                        range.start(),
                        range.end()
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// The Lagrangian markers of one body, in lattice units.
#[derive(Clone, Debug, Default)]
pub struct Markers {
    /// Positions (lattice coordinates: node (i, j) sits at (i, j)).
    pub position: Vec<[f64; 2]>,
    /// Velocity the fluid must have at each marker.
    pub velocity: Vec<[f64; 2]>,
    /// Arc length (surface markers) or area (interior markers) each marker stands for.
    pub weight: Vec<f64>,
    /// The first `surface` markers lie on the outline; the rest fill the inside.
    pub surface: usize,
}

impl Markers {
    /// Markers on a closed polygon, weighted by [`arc_weights`].
    pub fn closed_polygon(position: Vec<[f64; 2]>, velocity: Vec<[f64; 2]>) -> Self {
        let weight = arc_weights(&position);
        let surface = position.len();
        Self {
            position,
            velocity,
            weight,
            surface,
        }
    }

    /// Moves each outline marker `by` lattice units towards the opposite side of the body, along the chord to
    /// marker n - k (the chords of [`Markers::interior_layout`]), by at most a quarter of that chord, so that
    /// the kernel's smearing does not make a thin body thicker than it is. The tips (markers 0 and n / 2)
    /// stay. Only the surface markers move; call before adding the interior.
    pub fn retract_along_chords(&mut self, by: f64) {
        let n = self.surface;
        let original = self.position[..n].to_vec();
        for k in 1..n {
            let (p, q) = (original[k], original[n - k]);
            let (dx, dy) = (q[0] - p[0], q[1] - p[1]);
            let chord = dx.hypot(dy);
            if chord == 0.0 {
                continue;
            }
            let step = by.min(0.25 * chord) / chord;
            self.position[k] = [p[0] + step * dx, p[1] + step * dy];
        }
    }

    /// Where to put markers inside the outline, about `spacing` lattice units apart, so that the enclosed
    /// fluid moves with the body instead of lagging behind it by viscous diffusion (a free body's inertia is
    /// that fluid). Computed once per body and reused with [`Markers::add_interior`], so the marker set stays
    /// the same as the body moves.
    ///
    /// The outline is read as chords between markers k and n - k (for the swimmer: the two sides at the same
    /// arc length, for a cylinder: chords parallel to the y axis); markers go along every chord about
    /// `spacing` apart. Each stands for its share of the area.
    pub fn interior_layout(&self, spacing: f64) -> Vec<InteriorMarker> {
        let n = self.surface;
        if n < 8 {
            return Vec::new();
        }
        let perimeter: f64 = self.weight[..n].iter().sum();
        let stride = ((spacing / (perimeter / n as f64)).round() as usize).max(1);
        let chords: Vec<(usize, [f64; 2])> = (stride..n / 2)
            .step_by(stride)
            .map(|k| {
                let (a, b) = (self.position[k], self.position[n - k]);
                (k, [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])])
            })
            .collect();
        let gap = |i: usize, j: usize| {
            let (a, b) = (chords[i].1, chords[j].1);
            (a[0] - b[0]).hypot(a[1] - b[1])
        };
        let mut layout = Vec::new();
        for (c, &(k, _)) in chords.iter().enumerate() {
            let along = match (c, chords.len()) {
                (_, 1) => spacing,
                (0, _) => gap(0, 1),
                (c, len) if c == len - 1 => gap(c - 1, c),
                (c, _) => 0.5 * (gap(c - 1, c) + gap(c, c + 1)),
            };
            let (a, b) = (self.position[k], self.position[n - k]);
            let length = (b[0] - a[0]).hypot(b[1] - a[1]);
            let count = (length / spacing).floor() as usize;
            for i in 1..=count {
                layout.push(InteriorMarker {
                    chord: k,
                    fraction: i as f64 / (count + 1) as f64,
                    area: along * length / count as f64,
                });
            }
        }
        layout
    }

    /// Appends the interior markers of `layout`, their velocities interpolated linearly between the chord's
    /// ends ([`interior_values`]), which is exact for rigid motion and for the slices of the swimmer's
    /// deformation.
    pub fn add_interior(&mut self, layout: &[InteriorMarker]) {
        let n = self.surface;
        let position: Vec<[f64; 2]> = interior_values(layout, &self.position[..n]).collect();
        let velocity: Vec<[f64; 2]> = interior_values(layout, &self.velocity[..n]).collect();
        self.position.extend(position);
        self.velocity.extend(velocity);
        self.weight.extend(layout.iter().map(|m| m.area));
    }
}

/// A quantity given at the outline markers `surface` (positions, velocities) interpolated linearly along the
/// chords to the interior markers of `layout`.
pub fn interior_values<'a>(
    layout: &'a [InteriorMarker],
    surface: &'a [[f64; 2]],
) -> impl Iterator<Item = [f64; 2]> + 'a {
    let n = surface.len();
    layout.iter().map(move |m| {
        let (a, b) = (surface[m.chord], surface[n - m.chord]);
        let t = m.fraction;
        [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
    })
}

/// The arc length each vertex of the closed polygon `points` stands for: half the distance to each neighbour.
pub fn arc_weights(points: &[[f64; 2]]) -> Vec<f64> {
    let n = points.len();
    (0..n)
        .map(|i| {
            let (a, b, c) = (points[(i + n - 1) % n], points[i], points[(i + 1) % n]);
            // sqrt of the sum of squares, not hypot: lattice distances cannot overflow, and hypot's care
            // costs a tenth of a swimmer's step here.
            let length =
                |p: [f64; 2], q: [f64; 2]| ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
            0.5 * (length(a, b) + length(b, c))
        })
        .collect()
}

/// `count` points along the closed polygon `points`, evenly spaced in its index: point m sits at index
/// m n / count, linearly interpolated between its neighbours. The polygon's pairs k <-> n - k (its chords)
/// map to the resampled pairs m <-> count - m.
pub fn resample_closed(points: &[[f64; 2]], count: usize) -> Vec<[f64; 2]> {
    let n = points.len();
    (0..count)
        .map(|m| {
            let t = (m * n) as f64 / count as f64;
            let (k, fraction) = (t.floor() as usize, t.fract());
            let (a, b) = (points[k % n], points[(k + 1) % n]);
            [
                a[0] + fraction * (b[0] - a[0]),
                a[1] + fraction * (b[1] - a[1]),
            ]
        })
        .collect()
}

/// Shares the forces of markers resampled from a closed outline ([`resample_closed`]) among the outline's
/// points: marker m, at index t = m n / count, gives point k the hat weight 1 - |k - t| / r (r the larger of
/// one point and the markers' spacing in points) times the point's arc length `point_weight`, normalised
/// over the points it reaches, so the markers' total force is kept exactly. `out` gets one force per point.
pub fn share_resampled_forces(
    marker_force: &[[f64; 2]],
    point_weight: &[f64],
    out: &mut [[f64; 2]],
) {
    let (n, count) = (point_weight.len(), marker_force.len());
    out.iter_mut().for_each(|f| *f = [0.0, 0.0]);
    let reach = (n as f64 / count as f64).max(1.0);
    let mut shares: Vec<(usize, f64)> = Vec::new();
    for (m, force) in marker_force.iter().enumerate() {
        let t = (m * n) as f64 / count as f64;
        shares.clear();
        let first = (t - reach).floor() as i64 + 1;
        let last = (t + reach).ceil() as i64 - 1;
        for k in first..=last {
            let hat = 1.0 - (k as f64 - t).abs() / reach;
            if hat > 0.0 {
                let point = k.rem_euclid(n as i64) as usize;
                shares.push((point, hat * point_weight[point]));
            }
        }
        let norm: f64 = shares.iter().map(|(_, w)| w).sum();
        for &(point, w) in &shares {
            out[point][0] += w / norm * force[0];
            out[point][1] += w / norm * force[1];
        }
    }
}

/// One marker inside a body: on the chord between outline markers `chord` and n - `chord`, at `fraction` of
/// the way, standing for `area` (lattice units).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InteriorMarker {
    /// Index of the chord's first outline marker.
    pub chord: usize,
    /// Position along the chord, in (0, 1).
    pub fraction: f64,
    /// Area it stands for.
    pub area: f64,
}

/// What the forcing did in one step.
#[derive(Clone, Debug, Default)]
pub struct Forcing {
    /// Force on the fluid at each marker of each body (force density times weight, lattice units).
    pub marker_force: Vec<Vec<[f64; 2]>>,
    /// Iterations used.
    pub iterations: u32,
    /// Largest marker slip |U_target - U| left after the last iteration (lattice units).
    pub residual: f64,
}

/// The widest kernel support along one axis (Peskin's 4-point).
pub const MAX_KERNEL_WIDTH: usize = 4;

/// A marker's support: [`MAX_KERNEL_WIDTH`]^2 nodes, each weighted by the product of one weight per axis.
/// Fixed-size, so that the loops over it unroll; a narrower kernel's extra entries weigh zero and point at
/// the support's first node.
///
/// The support nodes' local slots follow memory order (row by row), so the nodes of one row of a support
/// sit at consecutive slots unless the row wraps around a periodic edge: such a support is `contiguous`,
/// and its loops read and write each row as one run of [`MAX_KERNEL_WIDTH`] slots from the row's first
/// (the slot arrays carry [`MAX_KERNEL_WIDTH`] of padding, so a narrower kernel's run stays in bounds; its
/// extra entries weigh zero). The sums are taken in the same order on either path.
#[derive(Clone, Copy, Debug, Default)]
struct Stencil {
    /// Local slot of support node (i, j), at `slot[MAX_KERNEL_WIDTH * j + i]`.
    slot: [u32; MAX_KERNEL_WIDTH * MAX_KERNEL_WIDTH],
    /// Whether each row's nodes are at consecutive slots from the row's first.
    contiguous: bool,
    /// Weights along x, of columns i.
    wx: [f64; MAX_KERNEL_WIDTH],
    /// Weights along y, of rows j.
    wy: [f64; MAX_KERNEL_WIDTH],
    /// Per entry: its weight times 0.5 / rho at its node, the velocity change of Guo's half-force shift per
    /// unit marker force, so that a forcing iteration spreads velocity only.
    half_weight: [f64; MAX_KERNEL_WIDTH * MAX_KERNEL_WIDTH],
}

/// The values at one row of a contiguous support.
#[inline(always)]
fn run<T>(values: &[T], first: u32) -> &[T; MAX_KERNEL_WIDTH] {
    let first = first as usize;
    (values[first..first + MAX_KERNEL_WIDTH])
        .try_into()
        .unwrap()
}

/// The same, to write.
#[inline(always)]
fn run_mut<T>(values: &mut [T], first: u32) -> &mut [T; MAX_KERNEL_WIDTH] {
    let first = first as usize;
    (&mut values[first..first + MAX_KERNEL_WIDTH])
        .try_into()
        .unwrap()
}

impl Stencil {
    /// The kernel-weighted sum over the support of the per-slot `values`. One partial sum per column, so
    /// that the sixteen products form four short dependency chains instead of one long one.
    #[inline(always)]
    fn interpolate(&self, values: &[[f64; 2]]) -> [f64; 2] {
        let mut column = [[0.0; 2]; MAX_KERNEL_WIDTH];
        if self.contiguous {
            for (j, &wy) in self.wy.iter().enumerate() {
                let row = run(values, self.slot[MAX_KERNEL_WIDTH * j]);
                for (sum, value) in column.iter_mut().zip(row) {
                    sum[0] += wy * value[0];
                    sum[1] += wy * value[1];
                }
            }
        } else {
            for (j, &wy) in self.wy.iter().enumerate() {
                for (i, sum) in column.iter_mut().enumerate() {
                    let value = values[self.slot[MAX_KERNEL_WIDTH * j + i] as usize];
                    sum[0] += wy * value[0];
                    sum[1] += wy * value[1];
                }
            }
        }
        let mut u = [0.0, 0.0];
        for (sum, &wx) in column.iter().zip(&self.wx) {
            u[0] += wx * sum[0];
            u[1] += wx * sum[1];
        }
        u
    }

    /// Adds the force density of the marker force `g` to `force` at every node of the support.
    #[inline(always)]
    fn spread_force(&self, g: [f64; 2], force: &mut [[f64; 2]]) {
        for (j, &wy) in self.wy.iter().enumerate() {
            let row = [wy * g[0], wy * g[1]];
            if self.contiguous {
                let nodes = run_mut(force, self.slot[MAX_KERNEL_WIDTH * j]);
                for (node, &wx) in nodes.iter_mut().zip(&self.wx) {
                    node[0] += wx * row[0];
                    node[1] += wx * row[1];
                }
            } else {
                for (i, &wx) in self.wx.iter().enumerate() {
                    let node = &mut force[self.slot[MAX_KERNEL_WIDTH * j + i] as usize];
                    node[0] += wx * row[0];
                    node[1] += wx * row[1];
                }
            }
        }
    }

    /// Adds the half-force velocity change of the marker force `g` to `velocity` at every node of the support.
    #[inline(always)]
    fn spread_velocity(&self, g: [f64; 2], velocity: &mut [[f64; 2]]) {
        if self.contiguous {
            let rows = self.half_weight.chunks_exact(MAX_KERNEL_WIDTH);
            for (j, h) in rows.enumerate() {
                let nodes = run_mut(velocity, self.slot[MAX_KERNEL_WIDTH * j]);
                for (node, &h) in nodes.iter_mut().zip(h) {
                    node[0] += h * g[0];
                    node[1] += h * g[1];
                }
            }
        } else {
            for (&slot, &h) in self.slot.iter().zip(&self.half_weight) {
                let node = &mut velocity[slot as usize];
                node[0] += h * g[0];
                node[1] += h * g[1];
            }
        }
    }
}

/// Scratch space of the forcing, reused across steps.
#[derive(Clone, Debug, Default)]
pub struct ImmersedBoundary {
    /// Node index -> local slot + 1 (0: not in any support).
    slot_of: Vec<u32>,
    /// The support nodes in memory order: local slot s is node `nodes[s]`.
    nodes: Vec<usize>,
    /// Per marker, between the two passes of [`Self::prepare`]: its support's wrapped columns and the first
    /// nodes of its rows.
    supports: Vec<([usize; MAX_KERNEL_WIDTH], [usize; MAX_KERNEL_WIDTH])>,
    /// The support nodes in the order the markers first touch them (scratch of [`Self::prepare`]).
    touched: Vec<usize>,
    /// Per slot: the fluid density, as (rho, 0).
    rho: Vec<[f64; 2]>,
    /// Per slot: 0.5 / rho, the velocity change per unit force density (Guo's half-force shift).
    half_inv_rho: Vec<f64>,
    /// Per marker (flattened): the fluid density interpolated to it, fixed during the iterations.
    marker_rho: Vec<f64>,
    /// Per support node, in slot order: the fluid's density and unforced velocity as read.
    fluid: Vec<(f64, f64, f64)>,
    /// Per slot: the unforced fluid velocity.
    base: Vec<[f64; 2]>,
    /// Per slot: the velocity the iterations have reached (the conjugate gradients: the velocity change of
    /// the spread search direction).
    velocity: Vec<[f64; 2]>,
    /// Per slot: the force density [`Self::commit`] writes into the lattice.
    force: Vec<[f64; 2]>,
    /// Per marker (all bodies, flattened): its support and weights.
    stencil: Vec<Stencil>,
}

/// A body whose support leaves a non-periodic domain.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "marker {marker} of body {body} at ({x:.2}, {y:.2}) lattice units is closer than the kernel's reach to a non-periodic edge of the {nx} x {ny} domain"
)]
pub struct OutsideDomain {
    /// Body index.
    pub body: usize,
    /// Marker index.
    pub marker: usize,
    /// Position x.
    pub x: f64,
    /// Position y.
    pub y: f64,
    /// Domain nodes x.
    pub nx: usize,
    /// Domain nodes y.
    pub ny: usize,
}

/// Whether node coordinates wrap along x and y.
fn periodic_axes(edges: &Edges) -> (bool, bool) {
    (edges.west == Edge::Periodic, edges.south == Edge::Periodic)
}

/// The rows of an `ny`-row domain that the supports of markers at `positions` cover (all rows if one wraps
/// around a periodic edge, or a position is not finite): where [`ImmersedBoundary::prepare`] and
/// [`ImmersedBoundary::commit`] will put force, known before the stencils are built.
pub fn support_rows(
    positions: &[&[[f64; 2]]],
    kernel: Kernel,
    edges: &Edges,
    ny: usize,
) -> std::ops::Range<usize> {
    let (_, wrap_y) = periodic_axes(edges);
    let width = kernel.width() as i64;
    let (mut first, mut last) = (i64::MAX, i64::MIN);
    for p in positions.iter().flat_map(|body| body.iter()) {
        if !p[1].is_finite() {
            return 0..ny;
        }
        let mut y0 = kernel.first_node(p[1]);
        if wrap_y {
            y0 = y0.rem_euclid(ny as i64);
        }
        first = first.min(y0);
        last = last.max(y0 + width);
    }
    if first > last {
        0..0
    } else if first < 0 || last > ny as i64 {
        0..ny
    } else {
        first as usize..last as usize
    }
}

impl ImmersedBoundary {
    /// Computes the forcing of `bodies` for the coming step, writes it into `lattice.force` (cleared first)
    /// and returns the force on the fluid at every marker: [`Self::prepare`], [`Self::solve`] with the fluid's
    /// velocity, [`Self::commit`].
    pub fn apply(
        &mut self,
        lattice: &mut Lattice,
        bodies: &[Markers],
        config: &IbConfig,
        reference_speed: f64,
    ) -> Result<Forcing, OutsideDomain> {
        let positions: Vec<&[[f64; 2]]> = bodies.iter().map(|b| &b.position[..]).collect();
        self.prepare(lattice.fluid(), &positions, config.kernel)?;
        let forcing = self.solve(bodies, config, reference_speed, true, None);
        self.commit(lattice, &forcing);
        Ok(forcing)
    }

    /// Builds every marker's stencil (support nodes and kernel weights) and reads the unforced velocity of the
    /// fluid at the support nodes.
    pub fn prepare(
        &mut self,
        fluid: FluidView<'_>,
        positions: &[&[[f64; 2]]],
        kernel: Kernel,
    ) -> Result<(), OutsideDomain> {
        let (nx, ny) = (fluid.nx(), fluid.ny());
        let (wrap_x, wrap_y) = periodic_axes(fluid.edges());
        let reach = kernel.radius();
        if self.slot_of.len() != nx * ny {
            self.slot_of = vec![0; nx * ny];
        }
        for &n in &self.nodes {
            self.slot_of[n] = 0;
        }
        self.nodes.clear();
        self.touched.clear();
        self.supports.clear();
        let width = kernel.width();
        // The wrapped columns and the first nodes of the rows of the support that starts at node (x0, y0).
        let support =
            |x0: i64, y0: i64| -> ([usize; MAX_KERNEL_WIDTH], [usize; MAX_KERNEL_WIDTH]) {
                // One division per axis: the support is narrower than the domain.
                let (x0, y0) = (
                    x0.rem_euclid(nx as i64) as usize,
                    y0.rem_euclid(ny as i64) as usize,
                );
                let wrap = |v: usize, n: usize| if v >= n { v - n } else { v };
                (
                    std::array::from_fn(|i| wrap(x0 + i, nx)),
                    std::array::from_fn(|j| wrap(y0 + j, ny) * nx),
                )
            };
        // First pass: the weights, and the support nodes marked in the order the markers touch them, with the
        // box of rows and columns they cover (of wrapped node coordinates).
        let (mut rows, mut columns) = ((usize::MAX, 0), (usize::MAX, 0));
        // Every field of a reused stencil is overwritten below, so the vector is only resized.
        let markers: usize = positions.iter().map(|body| body.len()).sum();
        self.stencil.resize(markers, Stencil::default());
        let mut next = 0;
        for (b, body) in positions.iter().enumerate() {
            for (m, p) in body.iter().enumerate() {
                let inside = |v: f64, n: usize, wraps: bool| {
                    wraps || (v - reach >= -0.5 && v + reach <= n as f64 - 0.5)
                };
                if !(p[0].is_finite()
                    && p[1].is_finite()
                    && inside(p[0], nx, wrap_x)
                    && inside(p[1], ny, wrap_y))
                {
                    // The next call clears the nodes marked so far.
                    std::mem::swap(&mut self.nodes, &mut self.touched);
                    return Err(OutsideDomain {
                        body: b,
                        marker: m,
                        x: p[0],
                        y: p[1],
                        nx,
                        ny,
                    });
                }
                let (x0, wx) = kernel.weights(p[0]);
                let (y0, wy) = kernel.weights(p[1]);
                let (column, row) = support(x0, y0);
                // Each column and row on its own: a support that wraps around a periodic edge spans the box.
                for &x in &column[..width] {
                    columns = (columns.0.min(x), columns.1.max(x + 1));
                }
                for &first in &row[..width] {
                    let y = first / nx;
                    rows = (rows.0.min(y), rows.1.max(y + 1));
                    for &x in &column[..width] {
                        let node = first + x;
                        if self.slot_of[node] == 0 {
                            self.slot_of[node] = 1;
                            self.touched.push(node);
                        }
                    }
                }
                self.supports.push((column, row));
                let stencil = &mut self.stencil[next];
                (stencil.wx, stencil.wy) = (wx, wy);
                next += 1;
            }
        }
        // The slots follow memory order, so that the nodes of a support's row are consecutive slots and the
        // fluid is read in the order it lies in: the reads are a third of the forcing's time at 128 cells per
        // body length (60 ns a node, the lines just written by the lattice update's other threads), and 15%
        // faster in this order than in the order the markers first touch the nodes. The nodes in order come
        // from a scan of the box the supports cover when it is small, else from a sort.
        let count = self.touched.len();
        let area = rows.1.saturating_sub(rows.0) * columns.1.saturating_sub(columns.0);
        if area <= 8 * count {
            for y in rows.0..rows.1 {
                let row = &self.slot_of[y * nx..(y + 1) * nx];
                let found = (columns.0..columns.1).filter(|&x| row[x] != 0);
                self.nodes.extend(found.map(|x| y * nx + x));
            }
        } else {
            self.touched.sort_unstable();
            std::mem::swap(&mut self.nodes, &mut self.touched);
        }
        debug_assert_eq!(self.nodes.len(), count);
        debug_assert!(
            count == 0 || {
                let band = support_rows(positions, kernel, fluid.edges(), ny);
                band.start <= rows.0 && rows.1 <= band.end
            },
            "the supports' rows lie in support_rows"
        );
        for (s, &node) in self.nodes.iter().enumerate() {
            self.slot_of[node] = s as u32 + 1;
        }
        // Second pass: each support's slots. Entries past a narrower kernel's width keep the first node's
        // slot and weigh zero.
        for (stencil, (column, row)) in self.stencil.iter_mut().zip(&self.supports) {
            let first = self.slot_of[row[0] + column[0]] - 1;
            stencil.slot = [first; MAX_KERNEL_WIDTH * MAX_KERNEL_WIDTH];
            let mut contiguous = true;
            for (j, &row) in row.iter().enumerate().take(width) {
                let slots = &mut stencil.slot[MAX_KERNEL_WIDTH * j..][..width];
                for (slot, &x) in slots.iter_mut().zip(column) {
                    *slot = self.slot_of[row + x] - 1;
                }
                contiguous &= slots
                    .iter()
                    .zip(slots[0]..)
                    .all(|(&slot, next)| slot == next);
            }
            stencil.contiguous = contiguous;
        }
        // Padding past the last slot, where a narrower kernel's contiguous rows may reach.
        let slots = count + MAX_KERNEL_WIDTH;
        // Per slot: the density (as a vector, to interpolate it like a velocity) and Guo's half-force shift
        // per unit force density, 0.5 / rho, once per node rather than per entry.
        self.rho.resize(slots, [1.0, 0.0]);
        self.half_inv_rho.resize(slots, 0.5);
        self.base.resize(slots, [0.0, 0.0]);
        // The reads wait on memory (the lines were just written by the lattice update's threads), so they
        // are spread over the threads, which are idle until the step's lattice rows begin.
        (self.nodes.par_iter().with_min_len(256))
            .map(|&node| fluid.unforced_velocity(node % nx, node / nx))
            .collect_into_vec(&mut self.fluid);
        for (s, &(rho, ux, uy)) in self.fluid.iter().enumerate() {
            self.rho[s] = [rho, 0.0];
            self.half_inv_rho[s] = 0.5 / rho;
            self.base[s] = [ux, uy];
        }
        self.rho[count..].fill([1.0, 0.0]);
        self.half_inv_rho[count..].fill(0.5);
        self.base[count..].fill([0.0, 0.0]);
        self.marker_rho.clear();
        for stencil in &mut self.stencil {
            self.marker_rho.push(stencil.interpolate(&self.rho)[0]);
            for (k, h) in stencil.half_weight.iter_mut().enumerate() {
                let (i, j) = (k % MAX_KERNEL_WIDTH, k / MAX_KERNEL_WIDTH);
                *h = stencil.wx[i] * stencil.wy[j] * self.half_inv_rho[stencil.slot[k] as usize];
            }
        }
        Ok(())
    }

    /// The slots the per-slot arrays hold: the support nodes and the padding of contiguous rows.
    fn slots(&self) -> usize {
        self.nodes.len() + MAX_KERNEL_WIDTH
    }

    /// Runs the forcing iterations for marker targets `bodies[b].velocity` (and weights) on the stencils of
    /// the last [`Self::prepare`]. With `with_fluid` the iterations start from the fluid's velocity; without
    /// it from rest, which gives the linear response of the forcing to the targets alone (used for the
    /// implicit body coupling; the sweeps' count is then fixed so that the map is exactly linear).
    /// [`ForcingMethod::ConjugateGradient`] starts from the marker forces `guess` when given (one per
    /// marker of every body, e.g. the last step's), so that it only solves for the change.
    pub fn solve(
        &mut self,
        bodies: &[Markers],
        config: &IbConfig,
        reference_speed: f64,
        with_fluid: bool,
        guess: Option<&[Vec<[f64; 2]>]>,
    ) -> Forcing {
        let mut marker_force: Vec<Vec<[f64; 2]>> = bodies
            .iter()
            .map(|b| vec![[0.0, 0.0]; b.position.len()])
            .collect();
        let scale = reference_speed.max(1e-12);
        match config.method {
            ForcingMethod::MultiDirect => {
                self.solve_multi_direct(bodies, config, scale, with_fluid, marker_force)
            }
            ForcingMethod::ConjugateGradient => {
                let guess = guess.filter(|g| {
                    g.len() == bodies.len()
                        && g.iter()
                            .zip(bodies)
                            .all(|(f, b)| f.len() == b.position.len())
                });
                if let Some(guess) = guess {
                    marker_force = guess.to_vec();
                }
                self.solve_conjugate_gradient(bodies, config, scale, with_fluid, marker_force)
            }
        }
    }

    /// [`ForcingMethod::MultiDirect`]: Jacobi sweeps that interpolate at every marker, then spread every
    /// correction. The result does not depend on the order of the markers, so mirrored or rotated bodies get
    /// mirrored or rotated forces.
    fn solve_multi_direct(
        &mut self,
        bodies: &[Markers],
        config: &IbConfig,
        scale: f64,
        with_fluid: bool,
        mut marker_force: Vec<Vec<[f64; 2]>>,
    ) -> Forcing {
        self.velocity.clear();
        if with_fluid {
            self.velocity.extend_from_slice(&self.base);
        } else {
            self.velocity.resize(self.slots(), [0.0, 0.0]);
        }
        let mut residual = f64::INFINITY;
        let mut iterations = 0;
        let mut correction: Vec<[f64; 2]> = Vec::with_capacity(self.stencil.len());
        // Local borrows: the hot loops keep their slices in registers instead of reloading them through self.
        let (stencils, marker_rho) = (&self.stencil[..], &self.marker_rho[..]);
        let velocity = &mut self.velocity[..];
        while iterations < config.iterations.max(1) {
            iterations += 1;
            residual = 0.0;
            correction.clear();
            let targets = bodies.iter().flat_map(|b| b.velocity.iter().zip(&b.weight));
            for (((target, weight), stencil), rho) in targets.zip(stencils).zip(marker_rho) {
                let [u, v] = stencil.interpolate(velocity);
                let (du, dv) = (target[0] - u, target[1] - v);
                residual = f64::max(residual, du * du + dv * dv);
                // Force density correcting the slip, times the arc length it acts on.
                correction.push([2.0 * rho * du * weight, 2.0 * rho * dv * weight]);
            }
            for (force, (&g, stencil)) in marker_force
                .iter_mut()
                .flatten()
                .zip(correction.iter().zip(stencils))
            {
                force[0] += g[0];
                force[1] += g[1];
                stencil.spread_velocity(g, velocity);
            }
            residual = residual.sqrt();
            if with_fluid && residual < config.tolerance * scale {
                break;
            }
        }
        Forcing {
            marker_force,
            iterations,
            residual,
        }
    }

    /// [`ForcingMethod::ConjugateGradient`]: the marker equations A g = U - E u0, with A = E S / (2 rho) the
    /// interpolated velocity change per spread force (symmetric, positive semi-definite) and u0 the fluid's
    /// velocity (or rest), solved by preconditioned conjugate gradients on x and y together (A acts on each
    /// alike), preconditioned by the multi-direct correction 2 rho w. The slip r = U - E u is updated
    /// with the iterate, so the stopping test is the same as the sweeps': the largest marker slip below
    /// `tolerance x scale` (from rest: `tolerance` x the largest target speed). Starts from `marker_force`
    /// (zero, or a guess).
    fn solve_conjugate_gradient(
        &mut self,
        bodies: &[Markers],
        config: &IbConfig,
        scale: f64,
        with_fluid: bool,
        mut marker_force: Vec<Vec<[f64; 2]>>,
    ) -> Forcing {
        let (stencils, marker_rho) = (&self.stencil[..], &self.marker_rho[..]);
        // Per marker: slip r, preconditioner 2 rho w, search direction p; per node: the velocity change
        // A p spreads.
        let mut slip: Vec<[f64; 2]> = Vec::with_capacity(marker_rho.len());
        let mut precondition: Vec<f64> = Vec::with_capacity(marker_rho.len());
        let base = &self.base[..];
        let mut largest_target: f64 = 0.0;
        let targets = bodies.iter().flat_map(|b| b.velocity.iter().zip(&b.weight));
        for (((target, weight), stencil), rho) in targets.zip(stencils).zip(marker_rho) {
            let u = if with_fluid {
                stencil.interpolate(base)
            } else {
                [0.0, 0.0]
            };
            slip.push([target[0] - u[0], target[1] - u[1]]);
            precondition.push(2.0 * rho * weight);
            largest_target = largest_target.max(target[0].hypot(target[1]));
        }
        let threshold = if with_fluid {
            config.tolerance * scale
        } else {
            config.tolerance * largest_target.max(1e-300)
        };
        let largest_slip = |slip: &[[f64; 2]]| {
            slip.iter()
                .map(|r| r[0] * r[0] + r[1] * r[1])
                .fold(0.0, f64::max)
                .sqrt()
        };
        // One scalar product over both components, so that the iterates do not depend on the axes: a
        // rotated body gets the rotated forces.
        let dot = |a: &[[f64; 2]], b: &[[f64; 2]]| {
            a.iter()
                .zip(b)
                .map(|(x, y)| x[0] * y[0] + x[1] * y[1])
                .sum::<f64>()
        };
        self.velocity.clear();
        self.velocity.resize(self.slots(), [0.0, 0.0]);
        let velocity = &mut self.velocity[..];
        if marker_force.iter().flatten().any(|f| *f != [0.0, 0.0]) {
            // The guess's velocity at the markers: spread its half-force velocity and interpolate it back.
            for (f, stencil) in marker_force.iter().flatten().zip(stencils) {
                stencil.spread_velocity(*f, velocity);
            }
            for (r, stencil) in slip.iter_mut().zip(stencils) {
                let u = stencil.interpolate(velocity);
                r[0] -= u[0];
                r[1] -= u[1];
            }
        }
        let mut direction: Vec<[f64; 2]> = slip
            .iter()
            .zip(&precondition)
            .map(|(r, p)| [p * r[0], p * r[1]])
            .collect();
        let mut rz = dot(&slip, &direction);
        let mut response = vec![[0.0, 0.0]; slip.len()];
        let mut residual = largest_slip(&slip);
        let mut iterations = 0;
        while residual >= threshold && iterations < config.iterations.max(1) {
            iterations += 1;
            velocity.fill([0.0, 0.0]);
            for (p, stencil) in direction.iter().zip(stencils) {
                stencil.spread_velocity(*p, velocity);
            }
            for (q, stencil) in response.iter_mut().zip(stencils) {
                *q = stencil.interpolate(velocity);
            }
            let curvature = dot(&direction, &response);
            if !(curvature > 0.0 && rz > 0.0) {
                break;
            }
            let alpha = rz / curvature;
            for (((force, p), q), r) in marker_force
                .iter_mut()
                .flatten()
                .zip(&direction)
                .zip(&response)
                .zip(slip.iter_mut())
            {
                force[0] += alpha * p[0];
                force[1] += alpha * p[1];
                r[0] -= alpha * q[0];
                r[1] -= alpha * q[1];
            }
            residual = largest_slip(&slip);
            let rz_next: f64 = slip
                .iter()
                .zip(&precondition)
                .map(|(r, p)| p * (r[0] * r[0] + r[1] * r[1]))
                .sum();
            let beta = rz_next / rz;
            for ((r, p), d) in slip.iter().zip(&precondition).zip(direction.iter_mut()) {
                d[0] = p * r[0] + beta * d[0];
                d[1] = p * r[1] + beta * d[1];
            }
            rz = rz_next;
        }
        Forcing {
            marker_force,
            iterations,
            residual,
        }
    }

    /// Spreads the marker forces of `forcing` (a [`Self::solve`] on the stencils of the last
    /// [`Self::prepare`]) and writes the force density into `lattice.force` (cleared first). Only the forcing
    /// the lattice takes is spread: the predicted and rigid-mode solves of a step need only their marker
    /// forces.
    pub fn commit(&mut self, lattice: &mut Lattice, forcing: &Forcing) {
        self.force.clear();
        self.force.resize(self.slots(), [0.0, 0.0]);
        for (g, stencil) in forcing.marker_force.iter().flatten().zip(&self.stencil) {
            stencil.spread_force(*g, &mut self.force);
        }
        let nx = lattice.nx();
        lattice.force.clear();
        for (&node, f) in self.nodes.iter().zip(&self.force) {
            lattice.force.add(node % nx, node / nx, f[0], f[1]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lattice::{Edges, Rates};

    #[test]
    fn kernels_are_normalised_and_have_zero_first_moment() {
        for kernel in [Kernel::Peskin4, Kernel::Roma3] {
            for offset in [0.0, 0.13, 0.5, 0.77] {
                let (mut sum, mut first) = (0.0, 0.0);
                for i in -3..=3 {
                    let r = i as f64 - offset;
                    let w = kernel.weight(r);
                    sum += w;
                    first += w * r;
                }
                assert!((sum - 1.0).abs() < 1e-14, "{kernel:?} {offset}: {sum}");
                assert!(first.abs() < 1e-14, "{kernel:?} {offset}: {first}");
            }
        }
    }

    #[test]
    fn one_axis_weights_are_the_kernel_at_each_support_node() {
        for kernel in [Kernel::Peskin4, Kernel::Roma3] {
            for x in [3.0, 3.13, 3.5, 3.77, -2.31, 0.999_999] {
                let (first, weights) = kernel.weights(x);
                // Every node within the kernel's reach is in the support, in order, with its weight.
                for (k, w) in weights.iter().enumerate() {
                    let r = x - (first + k as i64) as f64;
                    assert!(
                        (w - kernel.weight(r)).abs() < 1e-15,
                        "{kernel:?} x {x} node {k}: {w} against {}",
                        kernel.weight(r)
                    );
                }
                for outside in [first - 1, first + MAX_KERNEL_WIDTH as i64] {
                    assert_eq!(kernel.weight(x - outside as f64), 0.0, "{kernel:?} x {x}");
                }
            }
        }
    }

    #[test]
    fn forcing_moves_the_fluid_at_the_markers_to_the_target() {
        let mut lattice = Lattice::new(32, 32, Edges::periodic(), Rates::trt(0.8, 0.25)).unwrap();
        let mut ib = ImmersedBoundary::default();
        let n = 40;
        let (cx, cy, r) = (15.3, 16.1, 6.0);
        let position: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / n as f64;
                [cx + r * a.cos(), cy + r * a.sin()]
            })
            .collect();
        let markers = Markers::closed_polygon(position, vec![[0.01, -0.005]; n]);
        let config = IbConfig {
            iterations: 50,
            tolerance: 1e-6,
            ..IbConfig::default()
        };
        let forcing = ib
            .apply(&mut lattice, std::slice::from_ref(&markers), &config, 0.01)
            .unwrap();
        // Jacobi sweeps converge geometrically; 50 of them leave under 0.5% of the target speed.
        assert!(
            forcing.residual < 5e-3 * 0.01f64.hypot(0.005),
            "slip {}",
            forcing.residual
        );
        // The force spread to the nodes equals the sum of the marker forces.
        let spread: (f64, f64) = (0..32 * 32).fold((0.0, 0.0), |acc, i| {
            (acc.0 + lattice.force.fx[i], acc.1 + lattice.force.fy[i])
        });
        let total = forcing.marker_force[0]
            .iter()
            .fold((0.0, 0.0), |acc, f| (acc.0 + f[0], acc.1 + f[1]));
        let scale = total.0.hypot(total.1);
        assert!(
            (spread.0 - total.0).abs() < 1e-12 * scale
                && (spread.1 - total.1).abs() < 1e-12 * scale
        );
        assert!(total.0 > 0.0 && total.1 < 0.0);
    }

    #[test]
    fn conjugate_gradients_meet_the_slip_tolerance_the_sweeps_do_not() {
        // A disc at rest in still fluid told to translate and rotate: outline markers one spacing apart,
        // filled with interior markers, as a free body is.
        let (cx, cy, r, n) = (23.3, 24.1, 6.0, 38);
        let position: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / n as f64;
                [cx + r * a.cos(), cy + r * a.sin()]
            })
            .collect();
        let velocity = position
            .iter()
            .map(|p| [0.01 - 0.002 * (p[1] - cy), -0.004 + 0.002 * (p[0] - cx)])
            .collect();
        let mut markers = Markers::closed_polygon(position, velocity);
        markers.add_interior(&markers.interior_layout(2.0));
        let solve = |method: ForcingMethod| {
            let mut lattice =
                Lattice::new(48, 48, Edges::periodic(), Rates::trt(0.8, 0.25)).unwrap();
            let config = IbConfig {
                iterations: 100,
                tolerance: 1e-4,
                method,
                ..IbConfig::default()
            };
            let forcing = ImmersedBoundary::default()
                .apply(&mut lattice, std::slice::from_ref(&markers), &config, 0.01)
                .unwrap();
            // The slip recomputed from the force written to the lattice, not from the solver's own
            // bookkeeping: the half-force velocity F / (2 rho) at rest, interpolated with the kernel.
            let slip = markers
                .position
                .iter()
                .zip(&markers.velocity)
                .map(|(p, target)| {
                    let mut u = [0.0, 0.0];
                    for j in 0..48 {
                        for i in 0..48 {
                            let w = Kernel::Peskin4.weight(p[0] - i as f64)
                                * Kernel::Peskin4.weight(p[1] - j as f64);
                            u[0] += w * 0.5 * lattice.force.fx[j * 48 + i];
                            u[1] += w * 0.5 * lattice.force.fy[j * 48 + i];
                        }
                    }
                    (target[0] - u[0]).hypot(target[1] - u[1])
                })
                .fold(0.0, f64::max);
            (forcing.iterations, forcing.residual, slip)
        };
        let (iterations, residual, slip) = solve(ForcingMethod::ConjugateGradient);
        assert!(
            iterations < 100 && residual < 1e-6,
            "{iterations}: {residual}"
        );
        assert!(
            (slip - residual).abs() < 1e-8,
            "recomputed slip {slip} vs {residual}"
        );
        // The sweeps stall at a slip of a few percent of the target speed.
        let (sweeps, _, sweep_slip) = solve(ForcingMethod::MultiDirect);
        assert!(sweeps == 100 && sweep_slip > 100.0 * slip, "{sweep_slip}");
    }

    #[test]
    fn resampled_markers_keep_the_chords_and_share_their_forces_keeping_the_total() {
        // A slender ellipse of 40 points, read back at 24 (sparser) and 56 (denser) markers.
        let n = 40;
        let points: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / n as f64;
                [20.0 * t.cos(), 3.0 * t.sin()]
            })
            .collect();
        let arc: Vec<f64> = (0..n).map(|k| 1.0 + 0.5 * (k as f64 * 0.7).sin()).collect();
        for count in [24, 56] {
            let markers = resample_closed(&points, count);
            assert_eq!(markers[0], points[0]);
            for m in 1..count {
                // Marker m and count - m are mirror images, as points k and n - k are.
                let (a, b) = (markers[m], markers[count - m]);
                assert!((a[0] - b[0]).abs() < 1e-12 && (a[1] + b[1]).abs() < 1e-12);
            }
            let force: Vec<[f64; 2]> = (0..count)
                .map(|m| [1.0 + m as f64, -2.0 + 0.1 * m as f64])
                .collect();
            let mut out = vec![[9.0, 9.0]; n];
            share_resampled_forces(&force, &arc, &mut out);
            for c in 0..2 {
                let total: f64 = force.iter().map(|f| f[c]).sum();
                let shared: f64 = out.iter().map(|f| f[c]).sum();
                assert!(
                    (total - shared).abs() < 1e-10,
                    "{count}: {total} vs {shared}"
                );
            }
            assert!(out.iter().all(|f| f[0] > 0.0), "every point gets a share");
        }
        // Every other point, uniform force density on even arcs: stays uniform.
        let uniform = vec![[2.0, -1.0]; n / 2];
        let mut out = vec![[0.0; 2]; n];
        share_resampled_forces(&uniform, &vec![0.5; n], &mut out);
        assert!(
            out.iter()
                .all(|f| (f[0] - 1.0).abs() < 1e-12 && (f[1] + 0.5).abs() < 1e-12)
        );
    }

    #[test]
    fn interior_markers_cover_the_area_of_a_disc() {
        let r = 12.0;
        let n = 80;
        let position: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let a = std::f64::consts::TAU * k as f64 / n as f64;
                [r * a.cos(), r * a.sin()]
            })
            .collect();
        let velocity: Vec<[f64; 2]> = position
            .iter()
            .map(|p| [-0.01 * p[1], 0.01 * p[0]])
            .collect();
        let mut markers = Markers::closed_polygon(position, velocity);
        let layout = markers.interior_layout(2.0);
        markers.add_interior(&layout);
        let area: f64 = markers.weight[n..].iter().sum();
        let disc = std::f64::consts::PI * r * r;
        assert!((area - disc).abs() < 0.05 * disc, "{area} vs {disc}");
        // Rigid rotation: interpolated interior velocities are exact.
        for (p, v) in markers.position[n..].iter().zip(&markers.velocity[n..]) {
            assert!((v[0] + 0.01 * p[1]).abs() < 1e-12 && (v[1] - 0.01 * p[0]).abs() < 1e-12);
            assert!(p[0].hypot(p[1]) < r);
        }
    }

    #[test]
    fn retraction_thins_a_slender_body_by_twice_its_step_and_keeps_its_tips_and_midline() {
        // A slender ellipse, 40 x 6 lattice units: marker k and n - k are the two sides at one x.
        let (a, b, n) = (20.0, 3.0, 96);
        let position: Vec<[f64; 2]> = (0..n)
            .map(|k| {
                let t = std::f64::consts::TAU * k as f64 / n as f64;
                [a * t.cos(), b * t.sin()]
            })
            .collect();
        let mut markers = Markers::closed_polygon(position.clone(), vec![[0.0; 2]; n]);
        markers.retract_along_chords(0.5);
        for (k, (before, after)) in position.iter().zip(&markers.position).enumerate() {
            assert!(
                (before[0] - after[0]).abs() < 1e-12,
                "marker {k} moves across the body only"
            );
            let half = before[1].abs();
            let expected = half - 0.5f64.min(0.5 * half);
            assert!(
                (after[1].abs() - expected).abs() < 1e-12,
                "marker {k}: {after:?}"
            );
        }
        assert_eq!(markers.position[0], position[0]);
        assert_eq!(markers.position[n / 2], position[n / 2]);
    }

    #[test]
    fn a_body_across_a_periodic_edge_gets_the_forces_it_gets_inside() {
        // Fluid at rest is the same everywhere, so a disc whose supports wrap around the periodic corner
        // must get the same marker forces as the same disc in the middle, with either kernel (the 3-point
        // one's supports fill only part of the 4 x 4 block).
        for kernel in [Kernel::Peskin4, Kernel::Roma3] {
            let config = IbConfig {
                kernel,
                ..IbConfig::default()
            };
            check_periodic_corner(&config);
        }
    }

    fn check_periodic_corner(config: &IbConfig) {
        let forces = |cx: f64, cy: f64| {
            let mut lattice =
                Lattice::new(32, 24, Edges::periodic(), Rates::trt(0.8, 0.25)).unwrap();
            let n = 40;
            let position: Vec<[f64; 2]> = (0..n)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / n as f64;
                    [cx + 5.0 * a.cos(), cy + 5.0 * a.sin()]
                })
                .collect();
            let markers = Markers::closed_polygon(position, vec![[0.01, -0.005]; n]);
            let mut ib = ImmersedBoundary::default();
            let forcing = ib.apply(&mut lattice, &[markers], config, 0.01).unwrap();
            let contiguous = ib.stencil.iter().filter(|s| s.contiguous).count();
            (forcing.marker_force[0].clone(), contiguous)
        };
        let ((wrapped, contiguous_wrapped), (inside, contiguous_inside)) =
            (forces(0.3, 0.6), forces(16.3, 12.6));
        // Inside, every support's rows are runs of consecutive slots; across the periodic west/east edge
        // those of the markers near it are not, and take the general path.
        assert_eq!(contiguous_inside, 40);
        assert!(contiguous_wrapped < 40, "{contiguous_wrapped}");
        let scale = inside.iter().map(|f| f[0].hypot(f[1])).fold(0.0, f64::max);
        assert!(scale > 0.0);
        for (a, b) in wrapped.iter().zip(&inside) {
            assert!(
                (a[0] - b[0]).abs() < 1e-12 * scale && (a[1] - b[1]).abs() < 1e-12 * scale,
                "{:?}: {a:?} against {b:?}",
                config.kernel
            );
        }
    }

    #[test]
    fn markers_near_a_wall_are_rejected() {
        let wall = Edge::Wall {
            velocity: [0.0, 0.0],
        };
        let edges = Edges {
            west: Edge::Periodic,
            east: Edge::Periodic,
            south: wall.clone(),
            north: wall,
        };
        let mut lattice = Lattice::new(16, 16, edges, Rates::bgk(0.8)).unwrap();
        let markers =
            Markers::closed_polygon(vec![[5.0, 0.5], [6.0, 3.0], [4.0, 3.0]], vec![[0.0; 2]; 3]);
        let err = ImmersedBoundary::default()
            .apply(&mut lattice, &[markers], &IbConfig::default(), 0.01)
            .unwrap_err();
        assert_eq!(err.marker, 0);
        // A marker after the first is outside, so some support nodes were marked before the error: the next
        // forcing must not see them.
        let markers =
            Markers::closed_polygon(vec![[6.0, 8.0], [5.0, 0.5], [4.0, 8.0]], vec![[0.0; 2]; 3]);
        let mut reused = ImmersedBoundary::default();
        let err = reused
            .apply(&mut lattice, &[markers], &IbConfig::default(), 0.01)
            .unwrap_err();
        assert_eq!(err.marker, 1);
        let inside = Markers::closed_polygon(
            vec![[6.0, 8.0], [5.0, 10.0], [4.0, 8.0]],
            vec![[0.01, 0.0]; 3],
        );
        let config = IbConfig::default();
        let again = reused.apply(&mut lattice, std::slice::from_ref(&inside), &config, 0.01);
        let mut fresh = ImmersedBoundary::default();
        let first = fresh.apply(&mut lattice, &[inside], &config, 0.01);
        assert_eq!(again.unwrap().marker_force, first.unwrap().marker_force);
        assert_eq!(reused.nodes, fresh.nodes, "the supports' nodes only");
    }
}
