//! Grid refinement: a patch of the domain at twice the resolution inside a lattice that covers the whole
//! domain at the coarser one, coupled both ways every step.
//!
//! The ratio is 2 with acoustic scaling: the patch's spacing and time step are half the coarse ones, so both
//! lattices see the same lattice speeds, and the patch takes two steps for each coarse step. The same physical
//! viscosity then needs tau_c - 1/2 = (tau_f - 1/2) / 2.
//!
//! Layout: patch node (i, j) lies on coarse node (x0 + i/2, y0 + j/2) when i and j are even; the patch is
//! 2m + 1 by 2n + 1 nodes, so that its edges lie on coarse grid lines.
//!
//! The coupling carries a node's populations from one lattice to the other as the equilibrium of their
//! density and velocity plus their non-equilibrium part rescaled (Dupuis and Chopard, Phys. Rev. E 67,
//! 066707, 2003): a node's non-equilibrium populations are proportional to tau dt times the strain rate, and
//! the stored ones are after the collision, times (1 - 1/tau), so the patch's are the coarse ones times
//! (tau_f - 1) / (2 (tau_c - 1)).
//! - Coarse to fine: before each patch step, the patch's outermost ring of nodes (whose own update is never
//!   used: the next step overwrites it) gets the coarse lattice's state at the same time level, on coarse
//!   nodes as it is, between them by four-point (cubic) interpolation along the ring, and halfway through a
//!   coarse step as the mean of the coarse levels before and after it.
//! - Fine to coarse: after the patch's second step, the coarse nodes one inside the patch's edge get the
//!   patch's state at their nodes, and the coarse nodes on the edge stream from them in the next coarse
//!   step. The coarse nodes further inside are updated by the coarse lattice alone, unforced and unused,
//!   until [`Refinement::restrict_interior`] makes the coarse field the composite of both.
//!
//! The interface lies away from the immersed bodies (the solvers keep the bodies' kernel supports inside the
//! patch), where no force acts, so the stored momentum is the fluid's.

use super::stencil::{Q, equilibrium, raw_moments};
use super::{Lattice, LatticeError, Rates};

/// A node's stored (post-collision) populations carried from one lattice to the other: the equilibrium of
/// their density and velocity plus their non-equilibrium part times `factor`.
pub fn rescaled(f: &[f64; Q], factor: f64) -> [f64; Q] {
    let (rho, jx, jy) = raw_moments(f);
    let feq = equilibrium(rho, jx / rho, jy / rho);
    std::array::from_fn(|q| feq[q] + factor * (f[q] - feq[q]))
}

/// Coarse nodes and weights that give the state at patch coordinate `i` along one axis: the coarse node
/// itself for even `i`, the four-point interpolation (-1, 9, 9, -1) / 16 halfway between two coarse nodes.
fn axis_weights(origin: usize, i: usize) -> ([usize; 4], [f64; 4], usize) {
    let c = origin + i / 2;
    if i.is_multiple_of(2) {
        ([c, 0, 0, 0], [1.0, 0.0, 0.0, 0.0], 1)
    } else {
        let w = [-1.0 / 16.0, 9.0 / 16.0, 9.0 / 16.0, -1.0 / 16.0];
        ([c - 1, c, c + 1, c + 2], w, 4)
    }
}

/// A refined patch's coupling to the coarse lattice around it; see the module documentation.
#[derive(Clone, Debug)]
pub struct Refinement {
    coarse: Lattice,
    /// The coarse node that patch node (0, 0) lies on.
    origin: [usize; 2],
    /// The patch's nodes, 2m + 1 by 2n + 1.
    patch: [usize; 2],
    /// Factor from the coarse non-equilibrium populations to the patch's ([`patch_factor`]).
    to_patch: f64,
    /// The patch's outermost ring, in the order of `ring_before` and `ring_after`.
    ring: Vec<[usize; 2]>,
    /// The ring's state (in the patch's scaling) at the coarse time level the patch starts its steps from,
    /// and at the next one.
    ring_before: Vec<[f64; Q]>,
    ring_after: Vec<[f64; Q]>,
    /// Whether the patch is halfway through a coarse step (one of its two steps taken).
    halfway: bool,
}

/// How far from 1 both relaxation times must stay (see [`Refinement::new`]).
pub const TAU_ONE_MARGIN: f64 = 0.05;

/// The factor that carries the coarse lattice's non-equilibrium populations to a patch's. Before the
/// collision they are proportional to tau dt times the strain rate, and the stored ones after it carry
/// (1 - 1/tau) of that, so the factor is (tau_f - 1) / (2 (tau_c - 1)) with the viscous relaxation times. The
/// antisymmetric half gets the same factor (Dupuis and Chopard's rescaling, Phys. Rev. E 67, 066707, 2003):
/// on the decaying vortex of this module's tests at tau_c = 0.6, rescaling each half by its own relaxation
/// time left the patch 1.8 times less accurate (velocity error 1.9e-3 against 1.07e-3), and rebuilding the
/// populations from the momentum flux alone (the regularized interface) 7.8 times (8.4e-3).
fn patch_factor(patch: Rates, coarse: Rates) -> f64 {
    (1.0 / patch.plus - 1.0) / (2.0 * (1.0 / coarse.plus - 1.0))
}

/// The coarse relaxation time for a patch at relaxation time `tau_patch` under acoustic scaling: the same
/// physical viscosity at twice the spacing and time step.
pub fn coarse_tau(tau_patch: f64) -> f64 {
    0.5 + 0.5 * (tau_patch - 0.5)
}

impl Refinement {
    /// The coupling of `patch`, whose node (0, 0) lies on node `origin` of `coarse`, and fills the patch from
    /// the coarse state. The patch must be 2m + 1 by 2n + 1 nodes, lie two coarse nodes or more inside the
    /// coarse lattice's edges, relax at the rate the coarse one implies ([`coarse_tau`]), with neither relaxation time within
    /// [`TAU_ONE_MARGIN`] of 1, and carry no uniform
    /// body force (the interface's momentum is the fluid's).
    pub fn new(
        coarse: Lattice,
        origin: [usize; 2],
        patch: &mut Lattice,
    ) -> Result<Self, LatticeError> {
        let size = [patch.nx(), patch.ny()];
        let coarse_size = [coarse.nx(), coarse.ny()];
        for axis in 0..2 {
            let span = (size[axis] - 1) / 2;
            if size[axis] < 5 || size[axis].is_multiple_of(2) {
                return Err(LatticeError::Refinement(format!(
                    "the patch must be an odd number of nodes (5 or more) along each axis, got {} x {}",
                    size[0], size[1]
                )));
            }
            if origin[axis] < 2 || origin[axis] + span + 2 >= coarse_size[axis] {
                return Err(LatticeError::Refinement(format!(
                    "the patch (coarse nodes {}..={} along axis {axis}) must lie at least two nodes inside the \
                     coarse lattice's {} nodes",
                    origin[axis],
                    origin[axis] + span,
                    coarse_size[axis]
                )));
            }
        }
        let coarse_rates = coarse.rates();
        let tau_patch = 1.0 / patch.rates().plus;
        let tau_coarse = 1.0 / coarse_rates.plus;
        if (tau_coarse - coarse_tau(tau_patch)).abs() > 1e-12 {
            return Err(LatticeError::Refinement(format!(
                "the coarse lattice relaxes at tau = {tau_coarse}, the patch's tau = {tau_patch} needs {}",
                coarse_tau(tau_patch)
            )));
        }
        // The stored populations are after the collision, whose non-equilibrium part vanishes at tau = 1: there
        // the flux cannot be read back.
        if (tau_patch - 1.0).abs() < TAU_ONE_MARGIN || (tau_coarse - 1.0).abs() < TAU_ONE_MARGIN {
            return Err(LatticeError::Refinement(format!(
                "the patch's tau = {tau_patch} and the coarse tau = {tau_coarse} must both stay {TAU_ONE_MARGIN} \
                 or more away from 1 (the stored populations carry no strain rate at tau = 1)"
            )));
        }
        if coarse.body_force != [0.0, 0.0] || patch.body_force != [0.0, 0.0] {
            return Err(LatticeError::Refinement(
                "a refined lattice carries no uniform body force".into(),
            ));
        }
        let [nx, ny] = size;
        let mut ring = Vec::with_capacity(2 * (nx + ny));
        ring.extend((0..nx).map(|i| [i, 0]));
        ring.extend((0..nx).map(|i| [i, ny - 1]));
        ring.extend((1..ny - 1).map(|j| [0, j]));
        ring.extend((1..ny - 1).map(|j| [nx - 1, j]));
        let mut refinement = Self {
            coarse,
            origin,
            patch: size,
            to_patch: patch_factor(patch.rates(), coarse_rates),
            ring,
            ring_before: Vec::new(),
            ring_after: Vec::new(),
            halfway: false,
        };
        refinement.fill(patch, 0..nx, 0..ny);
        refinement.ring_before = refinement.sample_ring();
        Ok(refinement)
    }

    /// The coarse lattice; after [`Refinement::restrict_interior`] its nodes inside the patch hold the patch's
    /// state.
    pub fn coarse(&self) -> &Lattice {
        &self.coarse
    }

    /// Sets the coarse lattice's edges (the domain's: a scene ramps its inlets up through them).
    pub fn set_coarse_edges(&mut self, edges: super::Edges) -> Result<(), LatticeError> {
        self.coarse.set_edges(edges)
    }

    /// The coarse node patch node (0, 0) lies on.
    pub fn origin(&self) -> [usize; 2] {
        self.origin
    }

    /// The coarse cells the patch spans along x and y (its nodes are twice that plus one).
    pub fn span(&self) -> [usize; 2] {
        self.patch.map(|n| (n - 1) / 2)
    }

    /// Whether the patch is halfway through a coarse step.
    pub fn halfway(&self) -> bool {
        self.halfway
    }

    /// The coarse state at patch node (i, j), in the patch's scaling.
    fn coarse_state_at(&self, i: usize, j: usize) -> [f64; Q] {
        let (xs, wx, nx) = axis_weights(self.origin[0], i);
        let (ys, wy, ny) = axis_weights(self.origin[1], j);
        let mut state = [0.0; Q];
        for b in 0..ny {
            for a in 0..nx {
                let node = self.coarse.populations(xs[a], ys[b]);
                let weight = wx[a] * wy[b];
                for (v, n) in state.iter_mut().zip(node) {
                    *v += weight * n;
                }
            }
        }
        rescaled(&state, self.to_patch)
    }

    fn sample_ring(&self) -> Vec<[f64; Q]> {
        self.ring
            .iter()
            .map(|&[i, j]| self.coarse_state_at(i, j))
            .collect()
    }

    /// Sets the patch's nodes in `columns` x `rows` from the coarse state.
    fn fill(
        &self,
        patch: &mut Lattice,
        columns: std::ops::Range<usize>,
        rows: std::ops::Range<usize>,
    ) {
        for j in rows {
            for i in columns.clone() {
                patch.set_populations(i, j, self.coarse_state_at(i, j));
            }
        }
    }

    /// Before each patch step: sets the patch's ring from the coarse level the step starts from (on the first
    /// of a coarse step's two) or from the mean of the levels before and after it (on the second). Returns
    /// whether the coarse lattice must take its step ([`Refinement::step_coarse`]) before the second.
    pub fn set_ring(&self, patch: &mut Lattice) -> bool {
        for (k, &[i, j]) in self.ring.iter().enumerate() {
            let before = &self.ring_before[k];
            if self.halfway {
                let after = &self.ring_after[k];
                patch.set_populations(i, j, std::array::from_fn(|q| 0.5 * (before[q] + after[q])));
            } else {
                patch.set_populations(i, j, *before);
            }
        }
        !self.halfway
    }

    /// The coarse lattice's step, taken while the patch takes the first of its two, and the ring's state at
    /// the coarse level it reaches.
    pub fn step_coarse(&mut self) {
        self.coarse.step();
        self.ring_after = self.sample_ring();
    }

    /// [`Refinement::set_ring`] and, when due, [`Refinement::step_coarse`], one after the other.
    pub fn before_patch_step(&mut self, patch: &mut Lattice) {
        if self.set_ring(patch) {
            self.step_coarse();
        }
    }

    /// After each patch step: after the second of a coarse step's two, hands the patch's state to the coarse
    /// nodes inside it.
    pub fn after_patch_step(&mut self, patch: &Lattice) {
        if self.halfway {
            self.restrict(patch);
            std::mem::swap(&mut self.ring_before, &mut self.ring_after);
        }
        self.halfway = !self.halfway;
    }

    /// The patch's state at the coarse node `origin + (a, b)`, in the coarse scaling.
    fn restrict_at(&mut self, patch: &Lattice, a: usize, b: usize) {
        let state = rescaled(&patch.populations(2 * a, 2 * b), 1.0 / self.to_patch);
        (self.coarse).set_populations(self.origin[0] + a, self.origin[1] + b, state);
    }

    /// The patch's state at the coarse nodes one inside its edge, the only ones the coarse nodes outside it
    /// stream from.
    fn restrict(&mut self, patch: &Lattice) {
        let span = self.span();
        for a in 1..span[0] {
            self.restrict_at(patch, a, 1);
            self.restrict_at(patch, a, span[1] - 1);
        }
        for b in 2..span[1] - 1 {
            self.restrict_at(patch, 1, b);
            self.restrict_at(patch, span[0] - 1, b);
        }
    }

    /// The patch's state at every coarse node strictly inside it, so that the coarse lattice holds the
    /// composite of both. Between these calls the coarse nodes more than one inside the patch's edge hold the
    /// coarse lattice's own update, which nothing outside the patch streams from.
    pub fn restrict_interior(&mut self, patch: &Lattice) {
        let span = self.span();
        for b in 1..span[1] {
            for a in 1..span[0] {
                self.restrict_at(patch, a, b);
            }
        }
    }

    /// Shifts both lattices by (`sx`, `sy`) coarse cells (2 `sx`, 2 `sy`, patch cells) as
    /// [`Lattice::shift`] does, so that the patch stays where it is in the coarse lattice while both move with
    /// a travelling body, and fills the patch's uncovered nodes from the coarse state.
    ///
    /// # Panics
    /// Halfway through a coarse step.
    pub fn shift(&mut self, patch: &mut Lattice, sx: i64, sy: i64) {
        assert!(!self.halfway, "refined lattices shift between coarse steps");
        // The uncovered patch nodes interpolate from coarse nodes inside the patch too.
        self.restrict_interior(patch);
        self.coarse.shift(sx, sy);
        self.shift_patch(patch, sx, sy);
    }

    /// Moves the patch through the coarse lattice, which stays where it is, by (`sx`, `sy`) coarse cells (as
    /// far as it can while its edges stay two coarse nodes inside the coarse lattice's), so that it keeps up
    /// with a travelling body: the coarse nodes it leaves keep its state, the patch nodes it reaches start
    /// from the coarse state. Returns the move made.
    ///
    /// # Panics
    /// Halfway through a coarse step.
    pub fn move_patch(&mut self, patch: &mut Lattice, sx: i64, sy: i64) -> [i64; 2] {
        assert!(!self.halfway, "a refined patch moves between coarse steps");
        let span = self.span();
        let coarse = [self.coarse.nx(), self.coarse.ny()];
        let moved: [i64; 2] = std::array::from_fn(|axis| {
            let last = (coarse[axis] - 3 - span[axis]) as i64;
            let to = (self.origin[axis] as i64 + [sx, sy][axis]).clamp(2, last.max(2));
            to - self.origin[axis] as i64
        });
        if moved == [0, 0] {
            return moved;
        }
        // The coarse nodes the patch leaves, and those the nodes it reaches interpolate from, get its state.
        self.restrict_interior(patch);
        for (origin, by) in self.origin.iter_mut().zip(moved) {
            *origin = (*origin as i64 + by) as usize;
        }
        self.shift_patch(patch, moved[0], moved[1]);
        moved
    }

    /// Shifts the patch's field by (2 `sx`, 2 `sy`) of its cells, fills the nodes it uncovers from the coarse
    /// state and couples the two again: what [`Refinement::shift`] and [`Refinement::move_patch`] share once
    /// the coarse lattice and the patch's origin are where they go.
    fn shift_patch(&mut self, patch: &mut Lattice, sx: i64, sy: i64) {
        patch.shift(2 * sx, 2 * sy);
        let [nx, ny] = self.patch;
        let uncovered = |s: i64, n: usize| {
            let width = (2 * s.unsigned_abs() as usize).min(n);
            if s >= 0 { n - width..n } else { 0..width }
        };
        let (columns, rows) = (uncovered(sx, nx), uncovered(sy, ny));
        self.fill(patch, columns, 0..ny);
        self.fill(patch, 0..nx, rows);
        self.ring_before = self.sample_ring();
        self.restrict(patch);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lattice::{C, Edges, W};

    fn periodic() -> Edges {
        Edges::periodic()
    }

    /// A coarse periodic lattice and a patch over the middle of it at the matching relaxation time.
    fn pair(n: usize, patch_span: usize, tau_coarse: f64) -> (Lattice, Lattice, [usize; 2]) {
        let coarse = Lattice::new(n, n, periodic(), Rates::trt(tau_coarse, 0.25)).unwrap();
        let tau_patch = 0.5 + 2.0 * (tau_coarse - 0.5);
        let patch = Lattice::new(
            2 * patch_span + 1,
            2 * patch_span + 1,
            periodic(),
            Rates::trt(tau_patch, 0.25),
        )
        .unwrap();
        let start = (n - patch_span) / 2;
        (coarse, patch, [start, start])
    }

    #[test]
    fn rescaling_keeps_density_and_momentum_and_scales_the_non_equilibrium() {
        let feq = equilibrium(1.03, 0.04, -0.02);
        // A non-equilibrium part with no mass or momentum: a shear stress and a ghost mode.
        let mut f = feq;
        let (shear, ghost) = (2e-4, 3e-5);
        for (q, sign) in [(5, 1.0), (6, -1.0), (7, 1.0), (8, -1.0)] {
            f[q] += sign * shear + ghost;
        }
        for v in &mut f[1..5] {
            *v -= 2.0 * ghost;
        }
        f[0] += 4.0 * ghost;
        let (rho, jx, jy) = raw_moments(&f);
        assert!((rho - 1.03).abs() < 1e-15, "{rho}");
        assert!((jx - 1.03 * 0.04).abs() < 1e-15 && (jy + 1.03 * 0.02).abs() < 1e-15);
        let out = rescaled(&f, -0.4);
        let (rho2, jx2, jy2) = raw_moments(&out);
        assert!((rho2 - rho).abs() < 1e-15 && (jx2 - jx).abs() < 1e-15 && (jy2 - jy).abs() < 1e-15);
        for q in 0..Q {
            assert!(
                ((out[q] - feq[q]) + 0.4 * (f[q] - feq[q])).abs() < 1e-15,
                "{q}"
            );
        }
        let back = rescaled(&out, -2.5);
        assert!(f.iter().zip(&back).all(|(a, b)| (a - b).abs() < 1e-15));
    }

    #[test]
    fn a_uniform_flow_crosses_the_patch_unchanged() {
        let (mut coarse, mut patch, origin) = pair(24, 6, 0.56);
        coarse.fill_equilibrium(|_, _| (1.0, 0.03, 0.012));
        let mut refined = Refinement::new(coarse, origin, &mut patch).unwrap();
        for _ in 0..2 * 40 {
            refined.before_patch_step(&mut patch);
            patch.step();
            refined.after_patch_step(&patch);
        }
        let expected = equilibrium(1.0, 0.03, 0.012);
        let worst = |lattice: &Lattice| {
            let mut worst: f64 = 0.0;
            for y in 0..lattice.ny() {
                for x in 0..lattice.nx() {
                    let f = lattice.populations(x, y);
                    for q in 0..Q {
                        worst = worst.max((f[q] - expected[q]).abs());
                    }
                }
            }
            worst
        };
        assert!(
            worst(refined.coarse()) < 1e-14,
            "{}",
            worst(refined.coarse())
        );
        // The patch's ring is rebuilt before each step; everything else is the flow.
        assert!(worst(&patch) < 1e-14, "{}", worst(&patch));
    }

    #[test]
    fn a_relaxation_time_near_one_is_refused() {
        let (coarse, mut patch, origin) = pair(24, 6, 0.75);
        let error = Refinement::new(coarse, origin, &mut patch).unwrap_err();
        assert!(error.to_string().contains("away from 1"), "{error}");
    }

    /// The Taylor-Green vortex of amplitude `u0` on a periodic n x n lattice at lattice coordinates (x, y),
    /// decayed over time t: (rho, ux, uy).
    fn taylor_green(n: usize, u0: f64, nu: f64, t: f64, x: f64, y: f64) -> (f64, f64, f64) {
        let k = 2.0 * std::f64::consts::PI / n as f64;
        let decay = (-2.0 * nu * k * k * t).exp();
        let (ux, uy) = (
            -u0 * decay * (k * x).cos() * (k * y).sin(),
            u0 * decay * (k * x).sin() * (k * y).cos(),
        );
        let rho =
            1.0 - 0.75 * u0 * u0 * decay * decay * ((2.0 * k * x).cos() + (2.0 * k * y).cos());
        (rho, ux, uy)
    }

    /// The decayed vortex's stored state on a lattice at relaxation time `tau` whose spacing is `spacing`
    /// coarse spacings: its equilibrium plus the post-collision non-equilibrium flux of its strain rate,
    /// -2/3 rho (tau - 1) S (the strain in the lattice's own units).
    fn taylor_green_state(
        n: usize,
        u0: f64,
        nu: f64,
        tau: f64,
        spacing: f64,
        x: f64,
        y: f64,
    ) -> [f64; Q] {
        let (rho, ux, uy) = taylor_green(n, u0, nu, 0.0, x, y);
        let k = 2.0 * std::f64::consts::PI / n as f64;
        let strain = u0 * k * spacing * (k * x).sin() * (k * y).sin();
        let factor = -2.0 / 3.0 * rho * (tau - 1.0);
        // The second-order non-equilibrium part of that flux, w_q 9/2 (c_q c_q - I/3) : flux.
        let mut f = equilibrium(rho, ux, uy);
        for (q, v) in f.iter_mut().enumerate() {
            let (cx, cy) = (f64::from(C[q][0]), f64::from(C[q][1]));
            *v += W[q] * 4.5 * factor * strain * (cx * cx - cy * cy);
        }
        f
    }

    /// Relative L2 error of the velocity at `lattice`'s nodes, placed at `origin + node x spacing` in the
    /// coarse lattice's coordinates, against the decayed vortex.
    fn vortex_error(
        lattice: &Lattice,
        n: usize,
        (u0, nu, t): (f64, f64, f64),
        origin: [f64; 2],
        spacing: f64,
        margin: usize,
    ) -> f64 {
        let (mut error, mut norm) = (0.0, 0.0);
        for y in margin..lattice.ny() - margin {
            for x in margin..lattice.nx() - margin {
                let (px, py) = (
                    origin[0] + spacing * x as f64,
                    origin[1] + spacing * y as f64,
                );
                let (_, ux, uy) = taylor_green(n, u0, nu, t, px, py);
                let (_, vx, vy) = lattice.moments(x, y);
                error += (vx - ux).powi(2) + (vy - uy).powi(2);
                norm += ux * ux + uy * uy;
            }
        }
        (error / norm).sqrt()
    }

    #[test]
    fn a_decaying_vortex_through_the_patch_is_as_accurate_as_the_coarse_lattice_alone() {
        let (n, u0, tau_coarse, steps) = (32, 0.03, 0.6, 200);
        let nu = (tau_coarse - 0.5) / 3.0;
        let (mut coarse, mut patch, origin) = pair(n, 8, tau_coarse);
        for y in 0..n {
            for x in 0..n {
                let f = taylor_green_state(n, u0, nu, tau_coarse, 1.0, x as f64, y as f64);
                coarse.set_populations(x, y, f);
            }
        }
        let mut alone = coarse.clone();
        let mut refined = Refinement::new(coarse, origin, &mut patch).unwrap();
        for _ in 0..steps {
            alone.step();
            for _ in 0..2 {
                refined.before_patch_step(&mut patch);
                patch.step();
                refined.after_patch_step(&patch);
            }
        }
        let mut fine = Lattice::new(2 * n, 2 * n, periodic(), patch.rates()).unwrap();
        let tau_fine = 1.0 / fine.rates().plus;
        for y in 0..2 * n {
            for x in 0..2 * n {
                let (px, py) = (0.5 * x as f64, 0.5 * y as f64);
                fine.set_populations(x, y, taylor_green_state(n, u0, nu, tau_fine, 0.5, px, py));
            }
        }
        for _ in 0..2 * steps {
            fine.step();
        }
        let t = steps as f64;
        let vortex = (u0, nu, t);
        let err_alone = vortex_error(&alone, n, vortex, [0.0, 0.0], 1.0, 0);
        refined.restrict_interior(&patch);
        let err_composite = vortex_error(refined.coarse(), n, vortex, [0.0, 0.0], 1.0, 0);
        let o = [origin[0] as f64, origin[1] as f64];
        // The patch's ring holds its own (unused) update until the next step rebuilds it.
        let err_patch = vortex_error(&patch, n, vortex, o, 0.5, 1);
        let err_fine = vortex_error(&fine, n, vortex, [0.0, 0.0], 0.5, 0);
        // Inside the patch, away from its ring.
        let err_inside = vortex_error(&patch, n, vortex, o, 0.5, 4);
        // Measured: alone 1.71e-3, composite 1.61e-3, patch 1.07e-3 (4.3e-4 inside), fine lattice 5.95e-4.
        assert!(
            err_composite < err_alone,
            "{err_composite} against {err_alone}"
        );
        assert!(
            err_patch < 0.7 * err_alone,
            "{err_patch} against {err_alone}"
        );
        assert!(err_inside < err_fine, "{err_inside} against {err_fine}");
    }

    /// Shifts (`move_patch` false) or moves the patch of a coupled pair over a decaying vortex by (1, -2)
    /// coarse cells and checks the patch: the nodes still covered keep the state the move brought there, the
    /// uncovered ones hold the vortex at their new place, from the coarse state. Returns the coupling.
    fn moved_pair(move_patch: bool) -> Refinement {
        let (n, u0, tau_coarse) = (32, 0.03, 0.6);
        let nu = (tau_coarse - 0.5) / 3.0;
        let (mut coarse, mut patch, origin) = pair(n, 8, tau_coarse);
        coarse.fill_equilibrium(|x, y| taylor_green(n, u0, nu, 0.0, x as f64, y as f64));
        let mut refined = Refinement::new(coarse, origin, &mut patch).unwrap();
        let before = patch.clone();
        let (sx, sy) = (1, -2);
        if move_patch {
            assert_eq!(refined.move_patch(&mut patch, sx, sy), [sx, sy]);
            let moved = [
                (origin[0] as i64 + sx) as usize,
                (origin[1] as i64 + sy) as usize,
            ];
            assert_eq!(refined.origin(), moved);
        } else {
            refined.shift(&mut patch, sx, sy);
            assert_eq!(refined.origin(), origin);
        }
        let (nx, ny) = (patch.nx(), patch.ny());
        let mut worst: f64 = 0.0;
        for j in 0..ny {
            for i in 0..nx {
                let (from_x, from_y) = (i as i64 + 2 * sx, j as i64 + 2 * sy);
                let f = patch.populations(i, j);
                if (0..nx as i64).contains(&from_x) && (0..ny as i64).contains(&from_y) {
                    // Covered: the node the shift brought here, unchanged.
                    assert_eq!(
                        f,
                        before.populations(from_x as usize, from_y as usize),
                        "({i}, {j})"
                    );
                } else {
                    // Uncovered: the flow that is now there, from the coarse lattice.
                    let x = (origin[0] as i64 + sx) as f64 + 0.5 * i as f64;
                    let y = (origin[1] as i64 + sy) as f64 + 0.5 * j as f64;
                    let (rho, ux, uy) = taylor_green(n, u0, nu, 0.0, x, y);
                    let expected = equilibrium(rho, ux, uy);
                    for q in 0..Q {
                        worst = worst.max((f[q] - expected[q]).abs());
                    }
                }
            }
        }
        // Measured 6.5e-7: the four-point interpolation's error on this vortex (k h = 0.2 on the coarse
        // lattice), against populations of 0.01 around their weights.
        assert!(worst < 2e-6, "{worst}");
        assert!(!refined.halfway());
        refined
    }

    #[test]
    fn a_shift_moves_both_lattices_and_fills_the_uncovered_patch_nodes_from_the_coarse_state() {
        moved_pair(false);
    }

    #[test]
    fn a_moving_patch_leaves_the_coarse_lattice_in_place_and_stops_two_nodes_inside_it() {
        let (n, u0, tau_coarse) = (32, 0.03, 0.6);
        let nu = (tau_coarse - 0.5) / 3.0;
        let mut refined = moved_pair(true);
        // Away from the patch's old and new places the coarse lattice holds the vortex where it was.
        let at = |x: usize, y: usize| taylor_green(n, u0, nu, 0.0, x as f64, y as f64);
        for (x, y) in [(0, 0), (3, 30), (31, 5)] {
            let (rho, ux, uy) = at(x, y);
            assert_eq!(refined.coarse().populations(x, y), equilibrium(rho, ux, uy));
        }
        // The patch spans 8 coarse cells of 32: its origin ranges over 2..=21.
        let (_, mut patch, _) = pair(n, 8, tau_coarse);
        let origin = refined.origin();
        assert_eq!(
            refined.move_patch(&mut patch, 100, -100),
            [21 - origin[0] as i64, 2 - origin[1] as i64]
        );
        assert_eq!(refined.origin(), [21, 2]);
        assert_eq!(refined.move_patch(&mut patch, 1, -1), [0, 0]);
    }
}
