//! The D2Q9 lattice: populations in a row-major structure-of-arrays layout, the fused pull stream-collide
//! step (TRT or BGK collision, Guo forcing) with its branch-free interior loop, the domain-edge boundary
//! rules, and the macroscopic moments.
//!
//! Layout: `f[(y * 9 + q) * nx + x]`, i.e. each row holds nine contiguous arrays of `nx` values, one per
//! direction. A row of the output depends on three rows of the input only, so rayon splits the output into
//! rows and every thread streams through contiguous memory. The arrays hold post-collision populations;
//! one step pulls each population from its upstream neighbour, collides, and writes the other array.
//!
//! Everything here is in lattice units: dx = dt = 1, reference density 1, c_s^2 = 1/3.

use rayon::prelude::*;

/// Number of discrete velocities.
pub const Q: usize = 9;
/// Discrete velocities c_q: rest, the four axes (E, N, W, S), then the diagonals (NE, NW, SW, SE).
pub const C: [[i32; 2]; Q] = [
    [0, 0],
    [1, 0],
    [0, 1],
    [-1, 0],
    [0, -1],
    [1, 1],
    [-1, 1],
    [-1, -1],
    [1, -1],
];
/// Lattice weights.
pub const W: [f64; Q] = [
    4.0 / 9.0,
    1.0 / 9.0,
    1.0 / 9.0,
    1.0 / 9.0,
    1.0 / 9.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
];
/// Index of -c_q.
pub const OPPOSITE: [usize; Q] = [0, 3, 4, 1, 2, 7, 8, 5, 6];
/// Bytes moved per cell update by a two-array D2Q9 f64 scheme: nine loads and nine stores of 8 bytes.
pub const BYTES_PER_CELL_UPDATE: f64 = 144.0;

/// Second-order equilibrium populations at density `rho` and velocity (ux, uy).
#[inline(always)]
pub fn equilibrium(rho: f64, ux: f64, uy: f64) -> [f64; Q] {
    let usq = 1.5 * (ux * ux + uy * uy);
    let mut feq = [0.0; Q];
    for q in 0..Q {
        let cu = f64::from(C[q][0]) * ux + f64::from(C[q][1]) * uy;
        feq[q] = W[q] * rho * (1.0 + 3.0 * cu + 4.5 * cu * cu - usq);
    }
    feq
}

/// The equilibrium population of direction `q` alone.
#[inline(always)]
pub fn equilibrium_q(q: usize, rho: f64, ux: f64, uy: f64) -> f64 {
    let cu = f64::from(C[q][0]) * ux + f64::from(C[q][1]) * uy;
    W[q] * rho * (1.0 + 3.0 * cu + 4.5 * cu * cu - 1.5 * (ux * ux + uy * uy))
}

/// Density and momentum (sum f, sum f c) of a set of populations.
#[inline(always)]
pub fn raw_moments(f: &[f64; Q]) -> (f64, f64, f64) {
    let rho = f[0] + f[1] + f[2] + f[3] + f[4] + f[5] + f[6] + f[7] + f[8];
    let jx = f[1] - f[3] + f[5] - f[6] - f[7] + f[8];
    let jy = f[2] - f[4] + f[5] + f[6] - f[7] - f[8];
    (rho, jx, jy)
}

/// Relaxation rates of the collision.
///
/// TRT relaxes the symmetric (even) part of the non-equilibrium at omega+ = 1/tau, which sets the viscosity
/// nu = (tau - 1/2)/3, and the antisymmetric part at omega- chosen from the "magic" parameter
/// Lambda = (1/omega+ - 1/2)(1/omega- - 1/2). BGK is the special case omega- = omega+.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rates {
    /// omega+ = 1/tau.
    pub plus: f64,
    /// omega-.
    pub minus: f64,
}

impl Rates {
    /// TRT with relaxation time `tau` and magic parameter `magic` (3/16 puts a bounce-back wall exactly halfway
    /// for Poiseuille flow; 1/4 is the most stable).
    pub fn trt(tau: f64, magic: f64) -> Self {
        let plus = 1.0 / tau;
        let minus = 1.0 / (magic / (tau - 0.5) + 0.5);
        Self { plus, minus }
    }

    /// Single relaxation time.
    pub fn bgk(tau: f64) -> Self {
        Self {
            plus: 1.0 / tau,
            minus: 1.0 / tau,
        }
    }

    /// Kinematic viscosity in lattice units.
    pub fn viscosity(&self) -> f64 {
        (1.0 / self.plus - 0.5) / 3.0
    }
}

/// TRT collision with Guo forcing of one cell, from pre-collision populations `f` and force density
/// (fx, fy); returns the post-collision populations. The velocity includes the half-force correction
/// u = (sum f c + F/2) / rho.
#[inline(always)]
pub fn collide(f: [f64; Q], fx: f64, fy: f64, rates: Rates) -> [f64; Q] {
    let (rho, jx, jy) = raw_moments(&f);
    let inv_rho = 1.0 / rho;
    let ux = (jx + 0.5 * fx) * inv_rho;
    let uy = (jy + 0.5 * fy) * inv_rho;
    let usq = 1.5 * (ux * ux + uy * uy);
    let uf = ux * fx + uy * fy;
    let (wp, wm) = (rates.plus, rates.minus);
    let (ap, am) = (1.0 - 0.5 * wp, 1.0 - 0.5 * wm);
    let mut out = [0.0; Q];
    // Rest population: symmetric only.
    let eq0 = W[0] * rho * (1.0 - usq);
    out[0] = f[0] - wp * (f[0] - eq0) - ap * W[0] * 3.0 * uf;
    // Pairs (q, opposite q) with q in {1, 2, 5, 6}.
    let pair = |q: usize, o: usize, cu: f64, cf: f64, w: f64, out: &mut [f64; Q]| {
        let eq_sym = w * rho * (1.0 + 4.5 * cu * cu - usq);
        let eq_anti = w * rho * 3.0 * cu;
        let sym = 0.5 * (f[q] + f[o]);
        let anti = 0.5 * (f[q] - f[o]);
        let sym_new = sym - wp * (sym - eq_sym) + ap * w * (9.0 * cu * cf - 3.0 * uf);
        let anti_new = anti - wm * (anti - eq_anti) + am * w * 3.0 * cf;
        out[q] = sym_new + anti_new;
        out[o] = sym_new - anti_new;
    };
    pair(1, 3, ux, fx, W[1], &mut out);
    pair(2, 4, uy, fy, W[2], &mut out);
    pair(5, 7, ux + uy, fx + fy, W[5], &mut out);
    pair(6, 8, uy - ux, fy - fx, W[6], &mut out);
    out
}

/// What lies beyond one edge of the domain.
#[derive(Clone, Debug, PartialEq)]
pub enum Edge {
    /// The opposite edge (must be periodic too).
    Periodic,
    /// No-slip wall halfway between the edge nodes and the ghost nodes, moving tangentially at `velocity`
    /// (halfway bounce-back with the moving-wall correction).
    Wall {
        /// Wall velocity (lattice units).
        velocity: [f64; 2],
    },
    /// Prescribed velocity, per edge node, imposed halfway outside by velocity bounce-back (Ladd).
    Inlet {
        /// Velocity at each node along the edge (lattice units), in edge order (x for south/north, y for
        /// west/east).
        velocity: Vec<[f64; 2]>,
    },
    /// Open edge at reference density 1: the ghost populations are the equilibrium at density 1 and the
    /// edge node's velocity plus the edge node's non-equilibrium part (Guo's non-equilibrium extrapolation).
    Outflow,
}

/// The four edges of the domain.
#[derive(Clone, Debug, PartialEq)]
pub struct Edges {
    /// x = 0 side.
    pub west: Edge,
    /// x = nx - 1 side.
    pub east: Edge,
    /// y = 0 side.
    pub south: Edge,
    /// y = ny - 1 side.
    pub north: Edge,
}

impl Edges {
    /// Fully periodic.
    pub fn periodic() -> Self {
        Self {
            west: Edge::Periodic,
            east: Edge::Periodic,
            south: Edge::Periodic,
            north: Edge::Periodic,
        }
    }

    fn y_periodic(&self) -> bool {
        self.south == Edge::Periodic
    }
}

/// A lattice problem that cannot be set up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LatticeError {
    /// Fewer than 3 nodes in a direction.
    #[error("the lattice needs at least 3 x 3 nodes, got {nx} x {ny}")]
    TooSmall {
        /// Nodes along x.
        nx: usize,
        /// Nodes along y.
        ny: usize,
    },
    /// One edge periodic and its opposite not.
    #[error("{axis} edges: periodic on one side needs periodic on the other")]
    UnpairedPeriodic {
        /// "west/east" or "south/north".
        axis: &'static str,
    },
    /// An inlet velocity list whose length is not the edge's node count.
    #[error("{edge} inlet: {got} velocities for an edge of {expected} nodes")]
    InletLength {
        /// Which edge.
        edge: &'static str,
        /// Values given.
        got: usize,
        /// Nodes on the edge.
        expected: usize,
    },
}

/// Sparse per-node force density (lattice units), nonzero only in a band of rows near the immersed bodies.
#[derive(Clone, Debug)]
pub struct ForceField {
    nx: usize,
    /// Force x per node, full domain.
    pub fx: Vec<f64>,
    /// Force y per node, full domain.
    pub fy: Vec<f64>,
    /// Rows [start, end) that may hold nonzero force; other rows are exactly zero.
    rows: std::ops::Range<usize>,
}

impl ForceField {
    /// An all-zero field.
    pub fn new(nx: usize, ny: usize) -> Self {
        Self {
            nx,
            fx: vec![0.0; nx * ny],
            fy: vec![0.0; nx * ny],
            rows: 0..0,
        }
    }

    /// Zeros the active band.
    pub fn clear(&mut self) {
        let span = self.rows.start * self.nx..self.rows.end * self.nx;
        self.fx[span.clone()].fill(0.0);
        self.fy[span].fill(0.0);
        self.rows = 0..0;
    }

    /// Adds `(fx, fy)` at node (x, y) and widens the active band to include row y.
    #[inline]
    pub fn add(&mut self, x: usize, y: usize, fx: f64, fy: f64) {
        let i = y * self.nx + x;
        self.fx[i] += fx;
        self.fy[i] += fy;
        if self.rows.is_empty() {
            self.rows = y..y + 1;
        } else {
            self.rows.start = self.rows.start.min(y);
            self.rows.end = self.rows.end.max(y + 1);
        }
    }

    /// Force at node (x, y).
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> (f64, f64) {
        if self.rows.contains(&y) {
            let i = y * self.nx + x;
            (self.fx[i], self.fy[i])
        } else {
            (0.0, 0.0)
        }
    }

    /// Rows that may carry force.
    pub fn rows(&self) -> std::ops::Range<usize> {
        self.rows.clone()
    }
}

/// The populations of a rectangular D2Q9 domain and how to advance them.
#[derive(Clone, Debug)]
pub struct Lattice {
    nx: usize,
    ny: usize,
    f: Vec<f64>,
    spare: Vec<f64>,
    edges: Edges,
    rates: Rates,
    /// Uniform body force density added at every node (lattice units).
    pub body_force: [f64; 2],
    /// Per-node force of the immersed boundaries for the next step (and, after it, the force that step used).
    pub force: ForceField,
}

/// The read-only view one output row needs.
struct RowSources<'a> {
    below: &'a [f64],
    here: &'a [f64],
    above: &'a [f64],
}

impl Lattice {
    /// A domain of `nx` x `ny` nodes at rest at density 1.
    pub fn new(nx: usize, ny: usize, edges: Edges, rates: Rates) -> Result<Self, LatticeError> {
        if nx < 3 || ny < 3 {
            return Err(LatticeError::TooSmall { nx, ny });
        }
        if (edges.west == Edge::Periodic) != (edges.east == Edge::Periodic) {
            return Err(LatticeError::UnpairedPeriodic { axis: "west/east" });
        }
        if (edges.south == Edge::Periodic) != (edges.north == Edge::Periodic) {
            return Err(LatticeError::UnpairedPeriodic {
                axis: "south/north",
            });
        }
        for (name, edge, expected) in [
            ("west", &edges.west, ny),
            ("east", &edges.east, ny),
            ("south", &edges.south, nx),
            ("north", &edges.north, nx),
        ] {
            if let Edge::Inlet { velocity } = edge
                && velocity.len() != expected
            {
                return Err(LatticeError::InletLength {
                    edge: name,
                    got: velocity.len(),
                    expected,
                });
            }
        }
        let mut lattice = Self {
            nx,
            ny,
            f: vec![0.0; nx * ny * Q],
            spare: vec![0.0; nx * ny * Q],
            edges,
            rates,
            body_force: [0.0, 0.0],
            force: ForceField::new(nx, ny),
        };
        lattice.fill_equilibrium(|_, _| (1.0, 0.0, 0.0));
        Ok(lattice)
    }

    /// Nodes along x.
    pub fn nx(&self) -> usize {
        self.nx
    }

    /// Nodes along y.
    pub fn ny(&self) -> usize {
        self.ny
    }

    /// The collision's relaxation rates.
    pub fn rates(&self) -> Rates {
        self.rates
    }

    /// The domain edges.
    pub fn edges(&self) -> &Edges {
        &self.edges
    }

    #[inline(always)]
    fn index(&self, x: usize, y: usize, q: usize) -> usize {
        (y * Q + q) * self.nx + x
    }

    /// Sets every node to the equilibrium of `init(x, y) = (rho, ux, uy)`.
    pub fn fill_equilibrium(&mut self, init: impl Fn(usize, usize) -> (f64, f64, f64)) {
        for y in 0..self.ny {
            for x in 0..self.nx {
                let (rho, ux, uy) = init(x, y);
                let feq = equilibrium(rho, ux, uy);
                for (q, v) in feq.iter().enumerate() {
                    let i = self.index(x, y, q);
                    self.f[i] = *v;
                }
            }
        }
    }

    /// The stored (post-collision) populations at a node.
    #[inline]
    pub fn populations(&self, x: usize, y: usize) -> [f64; Q] {
        std::array::from_fn(|q| self.f[self.index(x, y, q)])
    }

    /// Density and velocity at a node at the current time, from the stored post-collision populations and the
    /// force of the step that produced them: u = (sum f* c - F/2) / rho, which equals the half-force-corrected
    /// pre-collision velocity.
    pub fn moments(&self, x: usize, y: usize) -> (f64, f64, f64) {
        let (rho, jx, jy) = raw_moments(&self.populations(x, y));
        let (fx, fy) = self.total_force(x, y);
        (rho, (jx - 0.5 * fx) / rho, (jy - 0.5 * fy) / rho)
    }

    /// Body force plus immersed-boundary force at a node.
    #[inline]
    pub fn total_force(&self, x: usize, y: usize) -> (f64, f64) {
        let (fx, fy) = self.force.at(x, y);
        (fx + self.body_force[0], fy + self.body_force[1])
    }

    /// Total mass and momentum of the fluid (sum over nodes of rho and of rho u).
    pub fn totals(&self) -> (f64, f64, f64) {
        let mut sums = (0.0, 0.0, 0.0);
        for y in 0..self.ny {
            for x in 0..self.nx {
                let (rho, ux, uy) = self.moments(x, y);
                sums.0 += rho;
                sums.1 += rho * ux;
                sums.2 += rho * uy;
            }
        }
        sums
    }

    /// Sum over nodes of the stored populations' momentum, sum f c: each step changes it by exactly the total
    /// force it applied (Guo forcing), so it is the balance to check momentum conservation against.
    pub fn raw_momentum(&self) -> [f64; 2] {
        let mut sums = [0.0, 0.0];
        for y in 0..self.ny {
            for x in 0..self.nx {
                let (_, jx, jy) = raw_moments(&self.populations(x, y));
                sums[0] += jx;
                sums[1] += jy;
            }
        }
        sums
    }

    /// The populations that stream into node (x, y) in the next step (the pre-collision state of the next
    /// time level), with the edge rules applied. This is the general path; the step uses a branch-free copy
    /// of it for interior nodes.
    pub fn gather(&self, x: usize, y: usize) -> [f64; Q] {
        gather(&self.f, self.nx, self.ny, &self.edges, x, y)
    }

    /// Velocity the next step's collision would see at (x, y) without any immersed-boundary force: the
    /// streamed populations plus half of the uniform body force.
    pub fn unforced_velocity(&self, x: usize, y: usize) -> (f64, f64, f64) {
        let (rho, jx, jy) = raw_moments(&self.gather(x, y));
        (
            rho,
            (jx + 0.5 * self.body_force[0]) / rho,
            (jy + 0.5 * self.body_force[1]) / rho,
        )
    }

    /// One time step: stream (pull) and collide every node with the body force and the immersed-boundary
    /// force, in parallel over rows.
    pub fn step(&mut self) {
        let (nx, ny) = (self.nx, self.ny);
        let src = &self.f;
        let edges = &self.edges;
        let rates = self.rates;
        let force = &self.force;
        let body_force = self.body_force;
        let forced_rows = force.rows();
        let y_periodic = edges.y_periodic();
        let isa = simd::Isa::detect();
        self.spare
            .par_chunks_mut(Q * nx)
            .enumerate()
            .with_min_len(4)
            .for_each(|(y, out)| {
                let edge_row = !y_periodic && (y == 0 || y == ny - 1);
                if edge_row {
                    for x in 0..nx {
                        let f = gather(src, nx, ny, edges, x, y);
                        let (fx, fy) = force_at(force, body_force, x, y);
                        store(out, nx, x, collide(f, fx, fy, rates));
                    }
                    return;
                }
                let row = |r: usize| &src[r * Q * nx..(r + 1) * Q * nx];
                let sources = RowSources {
                    below: row((y + ny - 1) % ny),
                    here: row(y),
                    above: row((y + 1) % ny),
                };
                if forced_rows.contains(&y) {
                    let span = y * nx..(y + 1) * nx;
                    simd::interior_row::<true>(
                        isa,
                        &sources,
                        out,
                        nx,
                        rates,
                        body_force,
                        &force.fx[span.clone()],
                        &force.fy[span],
                    );
                } else {
                    simd::interior_row::<false>(
                        isa,
                        &sources,
                        out,
                        nx,
                        rates,
                        body_force,
                        &[],
                        &[],
                    );
                }
                for x in [0, nx - 1] {
                    let f = gather(src, nx, ny, edges, x, y);
                    let (fx, fy) = force_at(force, body_force, x, y);
                    store(out, nx, x, collide(f, fx, fy, rates));
                }
            });
        std::mem::swap(&mut self.f, &mut self.spare);
    }

    /// Shifts the whole flow field by whole cells so that what was at node (x + sx, y + sy) is now at (x, y);
    /// nodes uncovered at the edges copy their nearest neighbour (zero gradient). Used to keep a travelling
    /// body near the middle of the domain.
    pub fn shift(&mut self, sx: i64, sy: i64) {
        let (nx, ny) = (self.nx as i64, self.ny as i64);
        let src = &self.f;
        self.spare
            .par_chunks_mut(Q * self.nx)
            .enumerate()
            .for_each(|(y, out)| {
                let sy_row = (y as i64 + sy).clamp(0, ny - 1) as usize;
                for q in 0..Q {
                    let from = &src[(sy_row * Q + q) * nx as usize..][..nx as usize];
                    let to = &mut out[q * nx as usize..(q + 1) * nx as usize];
                    for (x, v) in to.iter_mut().enumerate() {
                        *v = from[(x as i64 + sx).clamp(0, nx - 1) as usize];
                    }
                }
            });
        std::mem::swap(&mut self.f, &mut self.spare);
    }

    /// True if every stored population is finite (checked after a divergence is suspected; O(cells)).
    pub fn all_finite(&self) -> bool {
        self.f.par_iter().all(|v| v.is_finite())
    }
}

#[inline(always)]
fn force_at(force: &ForceField, body: [f64; 2], x: usize, y: usize) -> (f64, f64) {
    let (fx, fy) = force.at(x, y);
    (fx + body[0], fy + body[1])
}

#[inline(always)]
fn store(out: &mut [f64], nx: usize, x: usize, f: [f64; Q]) {
    for (q, v) in f.iter().enumerate() {
        out[q * nx + x] = *v;
    }
}

/// Instruction-set dispatch of the interior loop. The loop is plain Rust; compiling a copy of it with AVX2+FMA
/// or AVX-512 enabled lets LLVM vectorise it 4 or 8 doubles wide instead of the 2 of the x86-64 baseline,
/// which makes the kernel memory-bound instead of compute-bound. Results are bit-identical across the
/// copies: Rust never contracts a * b + c into an FMA on its own.
mod simd {
    use super::{Rates, RowSources};

    /// The widest vector extension this CPU has.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub(super) enum Isa {
        Baseline,
        #[cfg(target_arch = "x86_64")]
        Avx2,
        #[cfg(target_arch = "x86_64")]
        Avx512,
    }

    impl Isa {
        pub(super) fn detect() -> Self {
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx512f") {
                    return Isa::Avx512;
                }
                if std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
                {
                    return Isa::Avx2;
                }
            }
            Isa::Baseline
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    fn row_avx2<const FORCED: bool>(
        src: &RowSources<'_>,
        out: &mut [f64],
        nx: usize,
        rates: Rates,
        body_force: [f64; 2],
        force_x: &[f64],
        force_y: &[f64],
    ) {
        super::interior_row::<FORCED>(src, out, nx, rates, body_force, force_x, force_y);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f")]
    #[allow(clippy::too_many_arguments)]
    fn row_avx512<const FORCED: bool>(
        src: &RowSources<'_>,
        out: &mut [f64],
        nx: usize,
        rates: Rates,
        body_force: [f64; 2],
        force_x: &[f64],
        force_y: &[f64],
    ) {
        super::interior_row::<FORCED>(src, out, nx, rates, body_force, force_x, force_y);
    }

    /// The interior loop compiled for `isa`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(super) fn interior_row<const FORCED: bool>(
        isa: Isa,
        src: &RowSources<'_>,
        out: &mut [f64],
        nx: usize,
        rates: Rates,
        body_force: [f64; 2],
        force_x: &[f64],
        force_y: &[f64],
    ) {
        match isa {
            Isa::Baseline => {
                super::interior_row::<FORCED>(src, out, nx, rates, body_force, force_x, force_y)
            }
            // SAFETY: `Isa::detect` returned these variants only after the CPU reported the features the
            // functions are compiled for.
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            Isa::Avx2 => unsafe {
                row_avx2::<FORCED>(src, out, nx, rates, body_force, force_x, force_y)
            },
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            Isa::Avx512 => unsafe {
                row_avx512::<FORCED>(src, out, nx, rates, body_force, force_x, force_y)
            },
        }
    }
}

/// The branch-free interior of one output row: nodes 1..nx-1, whose upstream neighbours all lie inside the
/// three source rows. Every direction reads one contiguous, equally long slice, so the loop carries no
/// bounds checks and vectorises.
#[inline(always)]
fn interior_row<const FORCED: bool>(
    src: &RowSources<'_>,
    out: &mut [f64],
    nx: usize,
    rates: Rates,
    body_force: [f64; 2],
    force_x: &[f64],
    force_y: &[f64],
) {
    let n = nx - 2;
    fn lane(row: &[f64], nx: usize, q: usize) -> &[f64] {
        // Upstream of x is x - c_x: the slice for output nodes 1..nx-1 starts at 1 - c_x.
        let start = (1 - C[q][0]) as usize;
        &row[q * nx + start..q * nx + start + nx - 2]
    }
    let s0 = lane(src.here, nx, 0);
    let s1 = lane(src.here, nx, 1);
    let s2 = lane(src.below, nx, 2);
    let s3 = lane(src.here, nx, 3);
    let s4 = lane(src.above, nx, 4);
    let s5 = lane(src.below, nx, 5);
    let s6 = lane(src.below, nx, 6);
    let s7 = lane(src.above, nx, 7);
    let s8 = lane(src.above, nx, 8);
    let (fxs, fys) = if FORCED {
        (&force_x[1..nx - 1], &force_y[1..nx - 1])
    } else {
        (&[][..], &[][..])
    };
    let mut outs: [&mut [f64]; Q] = {
        let mut rest = out;
        std::array::from_fn(|_| {
            let (head, tail) = std::mem::take(&mut rest).split_at_mut(nx);
            rest = tail;
            &mut head[1..nx - 1]
        })
    };
    let [o0, o1, o2, o3, o4, o5, o6, o7, o8] = &mut outs;
    let (o0, o1, o2, o3, o4, o5, o6, o7, o8) = (
        &mut o0[..n],
        &mut o1[..n],
        &mut o2[..n],
        &mut o3[..n],
        &mut o4[..n],
        &mut o5[..n],
        &mut o6[..n],
        &mut o7[..n],
        &mut o8[..n],
    );
    let (s0, s1, s2, s3, s4, s5, s6, s7, s8) = (
        &s0[..n],
        &s1[..n],
        &s2[..n],
        &s3[..n],
        &s4[..n],
        &s5[..n],
        &s6[..n],
        &s7[..n],
        &s8[..n],
    );
    for i in 0..n {
        let f = [
            s0[i], s1[i], s2[i], s3[i], s4[i], s5[i], s6[i], s7[i], s8[i],
        ];
        let (fx, fy) = if FORCED {
            (fxs[i] + body_force[0], fys[i] + body_force[1])
        } else {
            (body_force[0], body_force[1])
        };
        let post = collide(f, fx, fy, rates);
        o0[i] = post[0];
        o1[i] = post[1];
        o2[i] = post[2];
        o3[i] = post[3];
        o4[i] = post[4];
        o5[i] = post[5];
        o6[i] = post[6];
        o7[i] = post[7];
        o8[i] = post[8];
    }
}

/// The general pull of all nine populations into node (x, y), with the edge rules. A source beyond a
/// south/north edge is resolved by that edge first, so corners follow the south/north rule.
fn gather(src: &[f64], nx: usize, ny: usize, edges: &Edges, x: usize, y: usize) -> [f64; Q] {
    let at = |x: usize, y: usize, q: usize| src[(y * Q + q) * nx + x];
    if x > 0 && y > 0 && x + 1 < nx && y + 1 < ny {
        // Every upstream neighbour is inside the domain.
        return std::array::from_fn(|q| {
            let sx = (x as i64 - i64::from(C[q][0])) as usize;
            let sy = (y as i64 - i64::from(C[q][1])) as usize;
            at(sx, sy, q)
        });
    }
    std::array::from_fn(|q| {
        let sx = x as i64 - i64::from(C[q][0]);
        let sy = y as i64 - i64::from(C[q][1]);
        let (nxi, nyi) = (nx as i64, ny as i64);
        // Which edge, if any, the source lies beyond, and the coordinate along that edge.
        let beyond = if sy < 0 {
            Some((&edges.south, x))
        } else if sy >= nyi {
            Some((&edges.north, x))
        } else {
            None
        };
        let beyond = match beyond {
            Some((Edge::Periodic, _)) | None => {
                if sx < 0 {
                    Some((&edges.west, y))
                } else if sx >= nxi {
                    Some((&edges.east, y))
                } else {
                    None
                }
            }
            other => other,
        };
        let wrap = |s: i64, n: i64| s.rem_euclid(n) as usize;
        match beyond {
            None | Some((Edge::Periodic, _)) => at(wrap(sx, nxi), wrap(sy, nyi), q),
            Some((Edge::Wall { velocity }, _)) => {
                let cu = f64::from(C[q][0]) * velocity[0] + f64::from(C[q][1]) * velocity[1];
                at(x, y, OPPOSITE[q]) + 6.0 * W[q] * cu
            }
            Some((Edge::Inlet { velocity }, along)) => {
                let u = velocity[along];
                let cu = f64::from(C[q][0]) * u[0] + f64::from(C[q][1]) * u[1];
                at(x, y, OPPOSITE[q]) + 6.0 * W[q] * cu
            }
            Some((Edge::Outflow, _)) => {
                // Ghost = equilibrium at density 1 with the neighbour's velocity + its non-equilibrium part.
                let bx = sx.clamp(0, nxi - 1) as usize;
                let by = sy.clamp(0, nyi - 1) as usize;
                let fb: [f64; Q] = std::array::from_fn(|k| at(bx, by, k));
                let (rho, jx, jy) = raw_moments(&fb);
                let (ux, uy) = (jx / rho, jy / rho);
                equilibrium_q(q, 1.0, ux, uy) + fb[q] - equilibrium_q(q, rho, ux, uy)
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random_populations(seed: u64) -> [f64; Q] {
        let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        let feq = equilibrium(1.02, 0.03, -0.02);
        std::array::from_fn(|q| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let r = (state >> 11) as f64 / (1u64 << 53) as f64;
            feq[q] * (1.0 + 0.1 * (r - 0.5))
        })
    }

    #[test]
    fn collision_conserves_mass_and_adds_the_force_to_the_momentum() {
        let f = random_populations(7);
        let (fx, fy) = (1e-3, -2e-3);
        for rates in [Rates::trt(0.53, 0.25), Rates::bgk(0.8)] {
            let post = collide(f, fx, fy, rates);
            let (rho0, jx0, jy0) = raw_moments(&f);
            let (rho1, jx1, jy1) = raw_moments(&post);
            assert!((rho1 - rho0).abs() < 1e-15);
            assert!((jx1 - jx0 - fx).abs() < 1e-15, "{} vs {}", jx1 - jx0, fx);
            assert!((jy1 - jy0 - fy).abs() < 1e-15);
        }
    }

    #[test]
    fn equilibrium_is_a_fixed_point_and_has_the_right_moments() {
        let feq = equilibrium(1.1, 0.04, -0.03);
        let (rho, jx, jy) = raw_moments(&feq);
        assert!((rho - 1.1).abs() < 1e-15);
        assert!((jx - 1.1 * 0.04).abs() < 1e-15 && (jy + 1.1 * 0.03).abs() < 1e-15);
        let post = collide(feq, 0.0, 0.0, Rates::trt(0.6, 3.0 / 16.0));
        for q in 0..Q {
            assert!((post[q] - feq[q]).abs() < 1e-16);
        }
    }

    #[test]
    fn trt_magic_and_viscosity() {
        let r = Rates::trt(0.7, 3.0 / 16.0);
        let magic = (1.0 / r.plus - 0.5) * (1.0 / r.minus - 0.5);
        assert!((magic - 3.0 / 16.0).abs() < 1e-15);
        assert!((r.viscosity() - 0.2 / 3.0).abs() < 1e-15);
    }

    /// The branch-free interior and the general gather are two implementations of one step: they must agree
    /// bit for bit on a periodic domain.
    #[test]
    fn interior_loop_matches_general_gather() {
        let (nx, ny) = (11, 7);
        let mut lattice = Lattice::new(nx, ny, Edges::periodic(), Rates::trt(0.57, 0.25)).unwrap();
        let mut seed = 0;
        lattice.fill_equilibrium(|x, y| {
            (
                1.0 + 0.01 * ((x * 7 + y * 3) % 5) as f64,
                0.01 * (x as f64).sin(),
                0.02 * (y as f64).cos(),
            )
        });
        for y in 0..ny {
            for x in 0..nx {
                seed += 1;
                let f = random_populations(seed);
                for (q, value) in f.iter().enumerate() {
                    let i = lattice.index(x, y, q);
                    lattice.f[i] = *value;
                }
            }
        }
        lattice.force.add(4, 3, 1e-3, 2e-3);
        lattice.body_force = [1e-5, 0.0];
        let expected: Vec<[f64; Q]> = (0..ny)
            .flat_map(|y| (0..nx).map(move |x| (x, y)))
            .map(|(x, y)| {
                let (fx, fy) = lattice.total_force(x, y);
                collide(lattice.gather(x, y), fx, fy, lattice.rates)
            })
            .collect();
        lattice.step();
        for y in 0..ny {
            for x in 0..nx {
                assert_eq!(
                    lattice.populations(x, y),
                    expected[y * nx + x],
                    "node {x} {y}"
                );
            }
        }
    }

    #[test]
    fn periodic_step_conserves_mass_and_momentum_exactly_without_force() {
        let mut lattice = Lattice::new(16, 12, Edges::periodic(), Rates::trt(0.52, 0.25)).unwrap();
        lattice.fill_equilibrium(|x, y| {
            (
                1.0,
                0.05 * (x as f64 * 0.4).sin(),
                0.05 * (y as f64 * 0.5).cos(),
            )
        });
        let before = lattice.totals();
        for _ in 0..50 {
            lattice.step();
        }
        let after = lattice.totals();
        assert!((after.0 - before.0).abs() < 1e-11);
        assert!((after.1 - before.1).abs() < 1e-12 && (after.2 - before.2).abs() < 1e-12);
    }

    #[test]
    fn closed_box_conserves_mass() {
        let wall = Edge::Wall {
            velocity: [0.0, 0.0],
        };
        let edges = Edges {
            west: wall.clone(),
            east: wall.clone(),
            south: wall.clone(),
            north: Edge::Wall {
                velocity: [0.05, 0.0],
            },
        };
        let mut lattice = Lattice::new(20, 20, edges, Rates::trt(0.6, 3.0 / 16.0)).unwrap();
        let before = lattice.totals().0;
        for _ in 0..500 {
            lattice.step();
        }
        let (mass, _, _) = lattice.totals();
        assert!((mass - before).abs() < 1e-10 * before, "{mass} vs {before}");
        // The lid drags the fluid along.
        let (_, ux, _) = lattice.moments(10, 18);
        assert!(ux > 0.01, "{ux}");
    }

    #[test]
    fn bad_edges_are_rejected() {
        let mut edges = Edges::periodic();
        edges.west = Edge::Outflow;
        assert!(matches!(
            Lattice::new(8, 8, edges, Rates::bgk(0.8)),
            Err(LatticeError::UnpairedPeriodic { .. })
        ));
        let mut edges = Edges::periodic();
        edges.west = Edge::Inlet {
            velocity: vec![[0.0, 0.0]; 3],
        };
        edges.east = Edge::Outflow;
        assert!(matches!(
            Lattice::new(8, 8, edges, Rates::bgk(0.8)),
            Err(LatticeError::InletLength { .. })
        ));
    }
}
