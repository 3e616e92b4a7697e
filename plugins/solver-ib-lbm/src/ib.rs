//! The immersed boundary: regularised delta kernels and multi-direct forcing of Lagrangian markers onto the
//! lattice.
//!
//! Multi-direct forcing (Wang, Fan & Luo, J. Comput. Phys. 227, 2008): interpolate the unforced velocity to
//! the markers, add the force density 2 rho (U_target - U_marker) that would correct it, spread that force
//! back and update the nodal velocity by F / (2 rho) (the half-force velocity of Guo's scheme), and repeat.
//! Marker weights are the arc length each marker stands for, so the forcing does not depend on the marker
//! spacing.

use crate::lattice::{Edge, Lattice};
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
}

fn is_zero(value: &f64) -> bool {
    *value == 0.0
}

impl Default for IbConfig {
    fn default() -> Self {
        Self {
            kernel: Kernel::Peskin4,
            iterations: 5,
            tolerance: 1e-3,
            retraction: 0.0,
            swimmer_retraction: 0.0,
        }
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
    /// Markers on a closed polygon: weight = half the distance to each neighbour.
    pub fn closed_polygon(position: Vec<[f64; 2]>, velocity: Vec<[f64; 2]>) -> Self {
        let n = position.len();
        let weight = (0..n)
            .map(|i| {
                let (a, b, c) = (
                    position[(i + n - 1) % n],
                    position[i],
                    position[(i + 1) % n],
                );
                0.5 * ((b[0] - a[0]).hypot(b[1] - a[1]) + (c[0] - b[0]).hypot(c[1] - b[1]))
            })
            .collect();
        Self {
            position,
            velocity,
            weight,
            surface: n,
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
    /// ends, which is exact for rigid motion and for the slices of the swimmer's deformation.
    pub fn add_interior(&mut self, layout: &[InteriorMarker]) {
        let n = self.surface;
        for m in layout {
            let (a, b) = (self.position[m.chord], self.position[n - m.chord]);
            let (va, vb) = (self.velocity[m.chord], self.velocity[n - m.chord]);
            let t = m.fraction;
            self.position
                .push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
            self.velocity
                .push([va[0] + t * (vb[0] - va[0]), va[1] + t * (vb[1] - va[1])]);
            self.weight.push(m.area);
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
const MAX_KERNEL_WIDTH: usize = 4;

/// Scratch space of the forcing, reused across steps.
#[derive(Clone, Debug, Default)]
pub struct ImmersedBoundary {
    /// Node index -> local slot + 1 (0: not in any support).
    slot_of: Vec<u32>,
    nodes: Vec<usize>,
    rho: Vec<f64>,
    /// 0.5 / rho per support node: the velocity change per unit force density (Guo's half-force shift).
    half_inv_rho: Vec<f64>,
    /// Per marker (flattened): the fluid density interpolated to it, fixed during the iterations.
    marker_rho: Vec<f64>,
    base_ux: Vec<f64>,
    base_uy: Vec<f64>,
    /// Per support node: the velocity the iterations have reached and the force density spread so far,
    /// `[ux, uy, fx, fy]`, side by side so that a marker's spread touches one cache line per node.
    nodal: Vec<[f64; 4]>,
    /// Per marker (all bodies, flattened): start of its stencil in `stencil`.
    stencil_start: Vec<usize>,
    stencil: Vec<(u32, f64)>,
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
fn periodic_axes(lattice: &Lattice) -> (bool, bool) {
    let e = lattice.edges();
    (e.west == Edge::Periodic, e.south == Edge::Periodic)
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
        self.prepare(lattice, &positions, config.kernel)?;
        let forcing = self.solve(bodies, config, reference_speed, true);
        self.commit(lattice);
        Ok(forcing)
    }

    /// Builds every marker's stencil (support nodes and kernel weights) and reads the unforced velocity of the
    /// fluid at the support nodes.
    pub fn prepare(
        &mut self,
        lattice: &Lattice,
        positions: &[&[[f64; 2]]],
        kernel: Kernel,
    ) -> Result<(), OutsideDomain> {
        let (nx, ny) = (lattice.nx(), lattice.ny());
        let (wrap_x, wrap_y) = periodic_axes(lattice);
        let reach = kernel.radius();
        if self.slot_of.len() != nx * ny {
            self.slot_of = vec![0; nx * ny];
        }
        for &n in &self.nodes {
            self.slot_of[n] = 0;
        }
        self.nodes.clear();
        self.stencil.clear();
        self.stencil_start.clear();
        for (b, body) in positions.iter().enumerate() {
            for (m, p) in body.iter().enumerate() {
                self.stencil_start.push(self.stencil.len());
                let inside = |v: f64, n: usize, wraps: bool| {
                    wraps || (v - reach >= -0.5 && v + reach <= n as f64 - 0.5)
                };
                if !(p[0].is_finite()
                    && p[1].is_finite()
                    && inside(p[0], nx, wrap_x)
                    && inside(p[1], ny, wrap_y))
                {
                    return Err(OutsideDomain {
                        body: b,
                        marker: m,
                        x: p[0],
                        y: p[1],
                        nx,
                        ny,
                    });
                }
                let (x0, y0) = (
                    (p[0] - reach).floor() as i64 + 1,
                    (p[1] - reach).floor() as i64 + 1,
                );
                let width = (2.0 * reach).ceil() as i64;
                // The kernel is a product of one weight per axis: four evaluations per axis, not sixteen.
                let mut wx = [0.0; MAX_KERNEL_WIDTH];
                for (k, w) in wx.iter_mut().enumerate().take(width as usize) {
                    *w = kernel.weight(p[0] - (x0 + k as i64) as f64);
                }
                for j in y0..y0 + width {
                    let wy = kernel.weight(p[1] - j as f64);
                    let yy = j.rem_euclid(ny as i64) as usize;
                    for i in x0..x0 + width {
                        let w = wy * wx[(i - x0) as usize];
                        if w == 0.0 {
                            continue;
                        }
                        let xx = i.rem_euclid(nx as i64) as usize;
                        let node = yy * nx + xx;
                        if self.slot_of[node] == 0 {
                            self.nodes.push(node);
                            self.slot_of[node] = self.nodes.len() as u32;
                        }
                        self.stencil.push((self.slot_of[node] - 1, w));
                    }
                }
            }
        }
        self.stencil_start.push(self.stencil.len());
        let count = self.nodes.len();
        self.rho.resize(count, 0.0);
        self.half_inv_rho.resize(count, 0.0);
        self.base_ux.resize(count, 0.0);
        self.base_uy.resize(count, 0.0);
        for (s, &node) in self.nodes.iter().enumerate() {
            let (rho, ux, uy) = lattice.unforced_velocity(node % nx, node / nx);
            self.rho[s] = rho;
            self.half_inv_rho[s] = 0.5 / rho;
            self.base_ux[s] = ux;
            self.base_uy[s] = uy;
        }
        Ok(())
    }

    /// Runs the forcing iterations for marker targets `bodies[b].velocity` (and weights) on the stencils of
    /// the last [`Self::prepare`]. With `with_fluid` the iterations start from the fluid's velocity; without
    /// it from rest, which gives the linear response of the forcing to the targets alone (used for the
    /// implicit body coupling; the iteration count is then fixed so that the map is exactly linear).
    pub fn solve(
        &mut self,
        bodies: &[Markers],
        config: &IbConfig,
        reference_speed: f64,
        with_fluid: bool,
    ) -> Forcing {
        let count = self.nodes.len();
        self.nodal.clear();
        if with_fluid {
            let base = self.base_ux.iter().zip(&self.base_uy);
            self.nodal.extend(base.map(|(&ux, &uy)| [ux, uy, 0.0, 0.0]));
        } else {
            self.nodal.resize(count, [0.0; 4]);
        }
        let mut marker_force: Vec<Vec<[f64; 2]>> = bodies
            .iter()
            .map(|b| vec![[0.0, 0.0]; b.position.len()])
            .collect();
        let scale = reference_speed.max(1e-12);
        let mut residual = f64::INFINITY;
        let mut iterations = 0;
        // Jacobi sweeps: interpolate at every marker, then spread every correction. The result does not
        // depend on the order of the markers, so mirrored or rotated bodies get mirrored or rotated forces.
        let mut correction: Vec<[f64; 2]> = Vec::with_capacity(self.stencil_start.len());
        self.marker_rho.clear();
        for window in self.stencil_start.windows(2) {
            let stencil = &self.stencil[window[0]..window[1]];
            let rho: f64 = stencil.iter().map(|&(s, w)| w * self.rho[s as usize]).sum();
            self.marker_rho.push(rho);
        }
        // Local borrows: the hot loops keep their slices in registers instead of reloading them through self.
        let (stencil_all, starts) = (&self.stencil[..], &self.stencil_start[..]);
        let (marker_rho, half_inv_rho) = (&self.marker_rho[..], &self.half_inv_rho[..]);
        let nodal = &mut self.nodal[..];
        while iterations < config.iterations.max(1) {
            iterations += 1;
            residual = 0.0;
            correction.clear();
            let mut flat = 0;
            for body in bodies {
                for (target, weight) in body.velocity.iter().zip(&body.weight) {
                    let stencil = &stencil_all[starts[flat]..starts[flat + 1]];
                    let rho = marker_rho[flat];
                    flat += 1;
                    let mut u = 0.0;
                    let mut v = 0.0;
                    for &(s, w) in stencil {
                        let node = &nodal[s as usize];
                        u += w * node[0];
                        v += w * node[1];
                    }
                    let (du, dv) = (target[0] - u, target[1] - v);
                    residual = f64::max(residual, du * du + dv * dv);
                    // Force density correcting the slip, times the arc length it acts on.
                    correction.push([2.0 * rho * du * weight, 2.0 * rho * dv * weight]);
                }
            }
            let mut flat = 0;
            for forces in marker_force.iter_mut() {
                for force in forces.iter_mut() {
                    let [gx, gy] = correction[flat];
                    let stencil = &stencil_all[starts[flat]..starts[flat + 1]];
                    flat += 1;
                    force[0] += gx;
                    force[1] += gy;
                    for &(s, w) in stencil {
                        let s = s as usize;
                        let half = w * half_inv_rho[s];
                        let node = &mut nodal[s];
                        node[2] += w * gx;
                        node[3] += w * gy;
                        node[0] += half * gx;
                        node[1] += half * gy;
                    }
                }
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

    /// Writes the nodal force of the last [`Self::solve`] into `lattice.force` (cleared first).
    pub fn commit(&self, lattice: &mut Lattice) {
        let nx = lattice.nx();
        lattice.force.clear();
        for (s, &node) in self.nodes.iter().enumerate() {
            lattice
                .force
                .add(node % nx, node / nx, self.nodal[s][2], self.nodal[s][3]);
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
    }
}
