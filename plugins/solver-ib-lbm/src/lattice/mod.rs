//! The D2Q9 lattice: populations in a row-major structure-of-arrays layout, the fused pull stream-collide
//! step (TRT or BGK collision, Guo forcing) with its branch-free interior loop, the domain-edge boundary
//! rules, and the macroscopic moments.
//!
//! Layout: `f[(y * 9 + q) * nx + x]`, i.e. each row holds nine contiguous arrays of `nx` values, one per
//! direction. A row of the output depends on three rows of the input only, so rayon splits the output into
//! rows and every thread streams through contiguous memory. The arrays hold post-collision populations;
//! one step pulls each population from its upstream neighbour, collides, and writes the other array.
//!
//! [`in_place`] streams a fully periodic lattice in one array by the AA pattern, with the same row kernels.
//! [`storage`] keeps the populations as f64 or as f32 shifted by their weight; the kernels compute in f64.
//!
//! Everything here is in lattice units: dx = dt = 1, reference density 1, c_s^2 = 1/3.

//!
//! Parts: [`stencil`] (velocities, weights, equilibrium), [`collision`] (rates and the collision of a node),
//! [`boundaries`] (the edge rules and the general pull), [`kernels`] (the interior row and its SIMD dispatch),
//! [`storage`] (the stored number format).

use rayon::prelude::*;

pub mod boundaries;
pub mod collision;
pub mod in_place;
mod kernels;
pub mod refinement;
pub mod stencil;
pub mod storage;

pub use boundaries::{Edge, Edges};
pub use collision::{Rates, collide};
pub use in_place::InPlaceLattice;
pub use kernels::simd::{Isa, KernelChoice, RowLoop};
pub use refinement::Refinement;
pub use stencil::*;
pub use storage::Storage;

use boundaries::{OutflowMoments, gather};
use kernels::{RowMoments, force_at, simd, store};
use storage::Stored;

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
    /// A kernel compiled for an instruction set this CPU does not have.
    #[error("this CPU cannot run the {isa} kernel")]
    UnavailableIsa {
        /// The instruction set's name.
        isa: &'static str,
    },
    /// In-place streaming asked of a domain that is not periodic all round.
    #[error("in-place (AA) streaming runs on fully periodic domains only")]
    InPlaceNeedsPeriodic,
    /// A refined patch that does not fit its coarse lattice.
    #[error("grid refinement: {0}")]
    Refinement(String),
}

/// `kernel`, if this CPU runs its instruction set.
fn available(kernel: KernelChoice) -> Result<KernelChoice, LatticeError> {
    if kernel.isa.available() {
        Ok(kernel)
    } else {
        Err(LatticeError::UnavailableIsa {
            isa: kernel.isa.name(),
        })
    }
}

/// Sparse per-node force density (lattice units), nonzero only in a band of rows near the immersed bodies.
#[derive(Clone, Debug)]
pub struct ForceField {
    nx: usize,
    /// Force x per node, full domain (written through [`ForceField::add`] only).
    pub(crate) fx: Vec<f64>,
    /// Force y per node, full domain.
    pub(crate) fy: Vec<f64>,
    /// Rows [start, end) that may hold nonzero force; other rows are exactly zero.
    rows: std::ops::Range<usize>,
    /// Nodes written since the last clear, so that clearing costs the bodies' supports, not the band of
    /// rows they span (a swimmer's band at 128 cells per body length is a megabyte).
    written: Vec<usize>,
}

impl ForceField {
    /// An all-zero field.
    pub fn new(nx: usize, ny: usize) -> Self {
        Self {
            nx,
            fx: vec![0.0; nx * ny],
            fy: vec![0.0; nx * ny],
            rows: 0..0,
            written: Vec::new(),
        }
    }

    /// Zeros every node written since the last clear.
    pub fn clear(&mut self) {
        for &i in &self.written {
            self.fx[i] = 0.0;
            self.fy[i] = 0.0;
        }
        self.written.clear();
        self.rows = 0..0;
    }

    /// Adds `(fx, fy)` at node (x, y) and widens the active band to include row y.
    #[inline]
    pub fn add(&mut self, x: usize, y: usize, fx: f64, fy: f64) {
        let i = y * self.nx + x;
        self.fx[i] += fx;
        self.fy[i] += fy;
        self.written.push(i);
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

/// The current populations, read-only, in their stored format.
#[derive(Clone, Copy, Debug)]
enum PopulationsRef<'a> {
    F64(&'a [f64]),
    F32(&'a [f32]),
}

/// A read-only view of a flow's populations with what reading them needs (size, edges, body force): what the
/// immersed boundary reads of the fluid, from a [`Lattice`] or from a step under way ([`RowsAway`]).
#[derive(Clone, Copy, Debug)]
pub struct FluidView<'a> {
    populations: PopulationsRef<'a>,
    nx: usize,
    ny: usize,
    edges: &'a Edges,
    body_force: [f64; 2],
}

impl FluidView<'_> {
    /// Nodes along x.
    pub fn nx(&self) -> usize {
        self.nx
    }

    /// Nodes along y.
    pub fn ny(&self) -> usize {
        self.ny
    }

    /// The domain's edges.
    pub fn edges(&self) -> &Edges {
        self.edges
    }

    /// See [`Lattice::gather`].
    pub fn gather(&self, x: usize, y: usize) -> [f64; Q] {
        let (nx, ny, edges) = (self.nx, self.ny, self.edges);
        let outflow = OutflowMoments::default();
        match self.populations {
            PopulationsRef::F64(f) => gather(f, nx, ny, edges, &outflow, x, y),
            PopulationsRef::F32(f) => gather(f, nx, ny, edges, &outflow, x, y),
        }
    }

    /// See [`Lattice::unforced_velocity`].
    pub fn unforced_velocity(&self, x: usize, y: usize) -> (f64, f64, f64) {
        let (rho, jx, jy) = raw_moments(&self.gather(x, y));
        (
            rho,
            (jx + 0.5 * self.body_force[0]) / rho,
            (jy + 0.5 * self.body_force[1]) / rho,
        )
    }
}

/// The populations' two arrays (the current one and the one the next step writes) in their stored format.
#[derive(Clone, Debug)]
enum Populations {
    F64 { f: Vec<f64>, spare: Vec<f64> },
    F32 { f: Vec<f32>, spare: Vec<f32> },
}

/// Runs `$body` with `$f` (and `$spare`) bound to the arrays of whichever format `$populations` holds.
macro_rules! with_arrays {
    ($populations:expr, |$f:ident, $spare:ident| $body:expr) => {
        match $populations {
            Populations::F64 {
                f: $f,
                spare: $spare,
            } => $body,
            Populations::F32 {
                f: $f,
                spare: $spare,
            } => $body,
        }
    };
}

/// The populations of a rectangular D2Q9 domain and how to advance them.
#[derive(Clone, Debug)]
pub struct Lattice {
    nx: usize,
    ny: usize,
    arrays: Populations,
    edges: Edges,
    rates: Rates,
    /// Uniform body force density added at every node (lattice units).
    pub body_force: [f64; 2],
    /// Per-node force of the immersed boundaries for the next step (and, after it, the force that step used).
    pub force: ForceField,
    /// The compiled interior loop the steps run.
    kernel: KernelChoice,
}

/// The read-only view one output row needs.
struct RowSources<'a, P> {
    below: &'a [P],
    here: &'a [P],
    above: &'a [P],
}

impl Lattice {
    /// A domain of `nx` x `ny` nodes at rest at density 1, its populations kept as f64.
    pub fn new(nx: usize, ny: usize, edges: Edges, rates: Rates) -> Result<Self, LatticeError> {
        Self::with_storage(nx, ny, edges, rates, Storage::F64)
    }

    /// A domain of `nx` x `ny` nodes at rest at density 1, its populations kept in `storage`.
    pub fn with_storage(
        nx: usize,
        ny: usize,
        edges: Edges,
        rates: Rates,
        storage: Storage,
    ) -> Result<Self, LatticeError> {
        if nx < 3 || ny < 3 {
            return Err(LatticeError::TooSmall { nx, ny });
        }
        edges.check(nx, ny)?;
        let len = nx * ny * Q;
        let populations = match storage {
            Storage::F64 => Populations::F64 {
                f: vec![0.0; len],
                spare: vec![0.0; len],
            },
            Storage::F32 => Populations::F32 {
                f: vec![0.0; len],
                spare: vec![0.0; len],
            },
        };
        let mut lattice = Self {
            nx,
            ny,
            arrays: populations,
            edges,
            rates,
            body_force: [0.0, 0.0],
            force: ForceField::new(nx, ny),
            kernel: KernelChoice::detect(),
        };
        lattice.fill_equilibrium(|_, _| (1.0, 0.0, 0.0));
        Ok(lattice)
    }

    /// Replaces the edges (an inlet's velocity ramping up, say), under the same checks as [`Lattice::new`].
    pub fn set_edges(&mut self, edges: Edges) -> Result<(), LatticeError> {
        edges.check(self.nx, self.ny)?;
        self.edges = edges;
        Ok(())
    }

    /// The interior loop the steps run ([`KernelChoice::detect`] unless set).
    pub fn kernel(&self) -> KernelChoice {
        self.kernel
    }

    /// Runs `kernel` from now on (results are bit-identical whichever runs); refused when this CPU lacks its
    /// instruction set.
    pub fn set_kernel(&mut self, kernel: KernelChoice) -> Result<(), LatticeError> {
        self.kernel = available(kernel)?;
        Ok(())
    }

    /// Nodes along x.
    pub fn nx(&self) -> usize {
        self.nx
    }

    /// Nodes along y.
    pub fn ny(&self) -> usize {
        self.ny
    }

    /// The format the populations are kept in.
    pub fn storage(&self) -> Storage {
        match self.arrays {
            Populations::F64 { .. } => Storage::F64,
            Populations::F32 { .. } => Storage::F32,
        }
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
        node_index(self.nx, x, y, q)
    }

    /// Sets every node to the equilibrium of `init(x, y) = (rho, ux, uy)`.
    pub fn fill_equilibrium(&mut self, init: impl Fn(usize, usize) -> (f64, f64, f64)) {
        for y in 0..self.ny {
            for x in 0..self.nx {
                let (rho, ux, uy) = init(x, y);
                self.set_populations(x, y, equilibrium(rho, ux, uy));
            }
        }
    }

    /// Sets the stored (post-collision) populations at a node (rounded to the stored format).
    pub fn set_populations(&mut self, x: usize, y: usize, values: [f64; Q]) {
        let nx = self.nx;
        with_arrays!(&mut self.arrays, |f, _spare| {
            for (q, v) in values.into_iter().enumerate() {
                f[node_index(nx, x, y, q)] = Stored::keep(v, W[q]);
            }
        })
    }

    /// The stored (post-collision) populations at a node.
    #[inline]
    pub fn populations(&self, x: usize, y: usize) -> [f64; Q] {
        with_arrays!(&self.arrays, |f, _spare| {
            std::array::from_fn(|q| f[self.index(x, y, q)].load(W[q]))
        })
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
        self.fluid().gather(x, y)
    }

    /// Velocity the next step's collision would see at (x, y) without any immersed-boundary force: the
    /// streamed populations plus half of the uniform body force.
    pub fn unforced_velocity(&self, x: usize, y: usize) -> (f64, f64, f64) {
        self.fluid().unforced_velocity(x, y)
    }

    /// What the immersed boundary reads of the flow.
    pub fn fluid(&self) -> FluidView<'_> {
        FluidView {
            populations: match &self.arrays {
                Populations::F64 { f, .. } => PopulationsRef::F64(f),
                Populations::F32 { f, .. } => PopulationsRef::F32(f),
            },
            nx: self.nx,
            ny: self.ny,
            edges: &self.edges,
            body_force: self.body_force,
        }
    }

    /// One time step: stream (pull) and collide every node with the body force and the immersed-boundary
    /// force, in parallel over rows.
    pub fn step(&mut self) {
        let setting = step_setting!(self, &self.force);
        with_arrays!(&mut self.arrays, |f, spare| {
            let outflow = OutflowMoments::of(f, self.nx, self.ny, &self.edges);
            setting.step(f, spare, 0, &outflow);
            std::mem::swap(f, spare);
        })
    }

    /// Begins a time step in two parts, for a step whose immersed-boundary force is not known yet but will
    /// lie in the rows `band`: the returned [`RowsAway`] owns the populations and streams and collides the
    /// rows outside the band ([`RowsAway::run`], or [`RowsAway::run_alongside`] while the force is computed
    /// from the same populations, which then streams the band's rows too); [`Lattice::finish_step`] streams
    /// the band's rows if that has not been done and swaps. The result is the same as [`Lattice::step`] to
    /// the bit. Until the step is finished the lattice holds no populations (reading them panics).
    pub fn begin_step(&mut self, band: std::ops::Range<usize>) -> RowsAway {
        let empty = match self.arrays {
            Populations::F64 { .. } => Populations::F64 {
                f: Vec::new(),
                spare: Vec::new(),
            },
            Populations::F32 { .. } => Populations::F32 {
                f: Vec::new(),
                spare: Vec::new(),
            },
        };
        let arrays = std::mem::replace(&mut self.arrays, empty);
        RowsAway {
            arrays,
            edges: self.edges.clone(),
            no_force: ForceField {
                nx: self.nx,
                fx: Vec::new(),
                fy: Vec::new(),
                rows: 0..0,
                written: Vec::new(),
            },
            nx: self.nx,
            ny: self.ny,
            rates: self.rates,
            body_force: self.body_force,
            kernel: self.kernel,
            band,
            outflow: OutflowMoments::default(),
            seconds: 0.0,
            band_done: false,
        }
    }

    /// Finishes a step begun with [`Lattice::begin_step`] after [`RowsAway::run`] or
    /// [`RowsAway::run_alongside`]: streams and collides the band's rows with the force field as it is now,
    /// unless the run did, and swaps the arrays.
    ///
    /// # Panics
    /// If the force field carries force outside the band, which the rows away from it did not get.
    pub fn finish_step(&mut self, away: RowsAway) {
        let band = away.band.clone();
        check_band(&self.force, &band);
        self.arrays = away.arrays;
        if !away.band_done {
            let row_len = Q * self.nx;
            let setting = step_setting!(self, &self.force);
            with_arrays!(&mut self.arrays, |f, spare| {
                let out = &mut spare[band.start * row_len..band.end * row_len];
                setting.step(f, out, band.start, &away.outflow);
            })
        }
        with_arrays!(&mut self.arrays, |f, spare| std::mem::swap(f, spare))
    }

    /// Gives a begun step's populations back unchanged (the step abandoned, say on an error while the force
    /// was computed): the lattice is as before [`Lattice::begin_step`].
    pub fn abandon_step(&mut self, away: RowsAway) {
        self.arrays = away.arrays;
    }

    /// Shifts the whole flow field by whole cells so that what was at node (x + sx, y + sy) is now at (x, y);
    /// nodes uncovered at the edges copy their nearest neighbour (zero gradient). Used to keep a travelling
    /// body near the middle of the domain.
    pub fn shift(&mut self, sx: i64, sy: i64) {
        let nx = self.nx;
        with_arrays!(&mut self.arrays, |f, spare| {
            shift_into(f, spare, nx, self.ny, sx, sy);
            std::mem::swap(f, spare);
        })
    }

    /// True if every stored population is finite (checked after a divergence is suspected; O(cells)).
    pub fn all_finite(&self) -> bool {
        with_arrays!(&self.arrays, |f, _spare| f.par_iter().all(|v| v.finite()))
    }
}

/// Where population q of node (x, y) lies in a lattice `nx` nodes wide.
#[inline(always)]
fn node_index(nx: usize, x: usize, y: usize, q: usize) -> usize {
    (y * Q + q) * nx + x
}

/// The [`StepSetting`] of a lattice (or of [`RowsAway`], which has the same fields) with force field `$force`;
/// a macro, so that it borrows the fields apart from the arrays the step writes.
macro_rules! step_setting {
    ($of:expr, $force:expr) => {
        StepSetting {
            nx: $of.nx,
            ny: $of.ny,
            edges: &$of.edges,
            rates: $of.rates,
            force: $force,
            body_force: $of.body_force,
            kernel: $of.kernel,
        }
    };
}
use step_setting;

/// What one step needs besides the arrays.
struct StepSetting<'a> {
    nx: usize,
    ny: usize,
    edges: &'a Edges,
    rates: Rates,
    force: &'a ForceField,
    body_force: [f64; 2],
    kernel: KernelChoice,
}

/// Panics unless `force` is zero outside the rows `band`.
fn check_band(force: &ForceField, band: &std::ops::Range<usize>) {
    let rows = force.rows();
    assert!(
        rows.is_empty() || (band.start <= rows.start && rows.end <= band.end),
        "force in rows {rows:?}, outside the band {band:?} the step was begun with"
    );
}

/// The rows away from the bodies of a step begun with [`Lattice::begin_step`], with what they need.
pub struct RowsAway {
    arrays: Populations,
    edges: Edges,
    /// An empty force field: these rows carry the uniform body force only.
    no_force: ForceField,
    nx: usize,
    ny: usize,
    rates: Rates,
    body_force: [f64; 2],
    kernel: KernelChoice,
    band: std::ops::Range<usize>,
    /// The outflow edges' moments, computed by [`RowsAway::run`] for both parts of the step.
    outflow: OutflowMoments,
    /// Wall time of the last [`RowsAway::run_alongside`]'s rows (s).
    seconds: f64,
    /// Whether the band's rows are done too (by [`RowsAway::run_alongside`], with the force it was given).
    band_done: bool,
}

impl RowsAway {
    /// Wall time the rows took in the last [`RowsAway::run_alongside`] (s).
    pub fn seconds(&self) -> f64 {
        self.seconds
    }

    /// Streams and collides every row outside the band, in parallel over rows.
    pub fn run(&mut self) {
        self.run_alongside(|_| ((), None));
    }

    /// The same, while `during` runs alongside (on another thread of the pool, when it has one) with a view
    /// of the populations the rows stream from (those of the time level the step begins at); returns what
    /// `during` returns with the force field it computed, with which its thread then streams and collides the
    /// band's rows (the rows away may still be under way). Without a force field the band is left to
    /// [`Lattice::finish_step`].
    ///
    /// # Panics
    /// If the force field carries force outside the band.
    pub fn run_alongside<'f, R: Send>(
        &mut self,
        during: impl FnOnce(FluidView<'_>) -> (R, Option<&'f ForceField>) + Send,
    ) -> R {
        self.run_alongside_then(during, || {})
    }

    /// [`RowsAway::run_alongside`], and `then` once the rows away are done, on the thread that streamed them
    /// (other work that does not wait for the force, such as the coarse lattice around a refined patch).
    pub fn run_alongside_then<'f, R: Send>(
        &mut self,
        during: impl FnOnce(FluidView<'_>) -> (R, Option<&'f ForceField>) + Send,
        then: impl FnOnce() + Send,
    ) -> R {
        let setting = step_setting!(self, &self.no_force);
        let band = self.band.clone();
        let row_len = Q * self.nx;
        let outflow = &mut self.outflow;
        let (rows_seconds, band_done) = (&mut self.seconds, &mut self.band_done);
        macro_rules! alongside {
            ($f:expr, $spare:expr, $populations:expr) => {{
                let (f, spare) = ($f, $spare);
                *outflow = OutflowMoments::of(f, setting.nx, setting.ny, setting.edges);
                let view = FluidView {
                    populations: $populations(&f[..]),
                    nx: setting.nx,
                    ny: setting.ny,
                    edges: setting.edges,
                    body_force: setting.body_force,
                };
                let outflow = &*outflow;
                let (below, rest) = spare.split_at_mut(band.start * row_len);
                let (inside, above) = rest.split_at_mut(band.len() * row_len);
                let (seconds, (result, done)) = rayon::join(
                    || {
                        let start = std::time::Instant::now();
                        rayon::join(
                            || setting.step(f, below, 0, outflow),
                            || setting.step(f, above, band.end, outflow),
                        );
                        let seconds = start.elapsed().as_secs_f64();
                        then();
                        seconds
                    },
                    || {
                        let (result, force) = during(view);
                        if let Some(force) = force {
                            check_band(force, &band);
                            let with_force = StepSetting { force, ..setting };
                            with_force.step(f, inside, band.start, outflow);
                        }
                        (result, force.is_some())
                    },
                );
                (*rows_seconds, *band_done) = (seconds, done);
                result
            }};
        }
        match &mut self.arrays {
            Populations::F64 { f, spare } => alongside!(f, spare, PopulationsRef::F64),
            Populations::F32 { f, spare } => alongside!(f, spare, PopulationsRef::F32),
        }
    }
}

impl StepSetting<'_> {
    /// Streams and collides `src` into the rows `out` holds, the first of them row `first`, in parallel over
    /// rows. `outflow` holds the moments of the outflow edges' nodes of `src`.
    fn step<P: Stored>(&self, src: &[P], out: &mut [P], first: usize, outflow: &OutflowMoments) {
        out.par_chunks_mut(Q * self.nx)
            .enumerate()
            .with_min_len(4)
            .for_each_init(RowMoments::default, |scratch, (y, out)| {
                self.row(src, outflow, first + y, out, scratch)
            });
    }

    /// Row `y` of the next step into `out`.
    fn row<P: Stored>(
        &self,
        src: &[P],
        outflow: &OutflowMoments,
        y: usize,
        out: &mut [P],
        scratch: &mut RowMoments,
    ) {
        let (nx, ny, edges, rates) = (self.nx, self.ny, self.edges, self.rates);
        let (force, body_force, kernel) = (self.force, self.body_force, self.kernel);
        // A node by the general pull, with the edge rules.
        let general = |out: &mut [P], x: usize| {
            let f = gather(src, nx, ny, edges, outflow, x, y);
            let (fx, fy) = force_at(force, body_force, x, y);
            store(out, nx, x, collide(f, fx, fy, rates));
        };
        let edge_row = !edges.y_periodic() && (y == 0 || y == ny - 1);
        if edge_row {
            for x in 0..nx {
                general(out, x);
            }
            return;
        }
        let row = |r: usize| &src[r * Q * nx..(r + 1) * Q * nx];
        let sources = RowSources {
            below: row((y + ny - 1) % ny),
            here: row(y),
            above: row((y + 1) % ny),
        };
        let lanes = kernels::source_lanes(&sources, nx);
        let out_lanes = kernels::output_lanes(out, nx);
        if force.rows().contains(&y) {
            // The interior nodes 1..nx-1 of the row.
            let span = y * nx + 1..(y + 1) * nx - 1;
            simd::collide_row::<true, P>(
                kernel,
                scratch,
                lanes,
                out_lanes,
                nx - 2,
                rates,
                body_force,
                &force.fx[span.clone()],
                &force.fy[span],
            );
        } else {
            simd::collide_row::<false, P>(
                kernel,
                scratch,
                lanes,
                out_lanes,
                nx - 2,
                rates,
                body_force,
                &[],
                &[],
            );
        }
        for x in [0, nx - 1] {
            general(out, x);
        }
    }
}

/// [`Lattice::shift`] from `src` into `out` (stored values copied as they are).
fn shift_into<P: Stored>(src: &[P], out: &mut [P], nx: usize, ny: usize, sx: i64, sy: i64) {
    let (nxi, nyi) = (nx as i64, ny as i64);
    out.par_chunks_mut(Q * nx).enumerate().for_each(|(y, out)| {
        let sy_row = (y as i64 + sy).clamp(0, nyi - 1) as usize;
        for q in 0..Q {
            let from = &src[(sy_row * Q + q) * nx..][..nx];
            let to = &mut out[q * nx..(q + 1) * nx];
            for (x, v) in to.iter_mut().enumerate() {
                *v = from[(x as i64 + sx).clamp(0, nxi - 1) as usize];
            }
        }
    });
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
        for storage in Storage::ALL {
            interior_loop_matches_general_gather_in(storage);
        }
    }

    fn interior_loop_matches_general_gather_in(storage: Storage) {
        let (nx, ny) = (11, 7);
        let mut lattice =
            Lattice::with_storage(nx, ny, Edges::periodic(), Rates::trt(0.57, 0.25), storage)
                .unwrap();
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
                lattice.set_populations(x, y, random_populations(seed));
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
        let mut ran = 0;
        for isa in Isa::ALL.into_iter().filter(|isa| isa.available()) {
            for row_loop in [RowLoop::Fused, RowLoop::Pairs] {
                let mut copy = lattice.clone();
                copy.set_kernel(KernelChoice { isa, row_loop }).unwrap();
                copy.step();
                for y in 0..ny {
                    for x in 0..nx {
                        let expected = expected[y * nx + x];
                        let stored: [f64; Q] = std::array::from_fn(|q| match storage {
                            Storage::F64 => expected[q],
                            Storage::F32 => f32::keep(expected[q], W[q]).load(W[q]),
                        });
                        assert_eq!(
                            copy.populations(x, y),
                            stored,
                            "node {x} {y}, {isa:?} {row_loop:?}, {storage:?}"
                        );
                    }
                }
                ran += 1;
            }
        }
        assert!(ran >= 2, "the baseline loops at least");
    }

    /// f32 populations shifted by their weights follow the f64 ones to the rounding of the deviation from
    /// rest: a shear wave of amplitude 0.05 decaying to 0.034 over 1000 steps stays within 1e-7 of the f64
    /// velocity (8e-9 measured, 2.4e-7 of the amplitude).
    #[test]
    fn f32_populations_follow_f64_to_their_rounding() {
        let (nx, ny) = (24, 32);
        let make = |storage| {
            let mut lattice =
                Lattice::with_storage(nx, ny, Edges::periodic(), Rates::trt(0.53, 0.25), storage)
                    .unwrap();
            lattice.fill_equilibrium(|_, y| {
                let phase = std::f64::consts::TAU * y as f64 / ny as f64;
                (1.0, 0.05 * phase.sin(), 0.0)
            });
            lattice
        };
        let (mut wide, mut narrow) = (make(Storage::F64), make(Storage::F32));
        assert_eq!(narrow.storage(), Storage::F32);
        let mass = narrow.totals().0;
        for _ in 0..1000 {
            wide.step();
            narrow.step();
        }
        let mut worst = 0.0f64;
        for y in 0..ny {
            for x in 0..nx {
                let (a, b) = (wide.moments(x, y), narrow.moments(x, y));
                worst = worst.max((a.1 - b.1).abs()).max((a.2 - b.2).abs());
            }
        }
        let amplitude = wide.moments(0, ny / 4).1;
        assert!(amplitude > 0.03 && amplitude < 0.04, "{amplitude}");
        assert!(worst < 1e-7, "velocity difference {worst:e}");
        // Rounding is not mass-conserving: 1.1e-8 per node here, a random walk of the nine roundings per node
        // and step (the worst case, every one in the same direction, would be 2e-5).
        let drift = (narrow.totals().0 - mass).abs() / (nx * ny) as f64;
        assert!(drift < 1e-7, "mass drift per node {drift:e}");
        assert!(narrow.all_finite());
    }

    /// A lattice with every kind of edge, random populations and force in rows 3-4.
    fn every_edge_lattice() -> Lattice {
        let (nx, ny) = (13, 9);
        let edges = Edges {
            west: Edge::Inlet {
                velocity: (0..ny).map(|y| [0.01 + 0.001 * y as f64, 0.0]).collect(),
            },
            east: Edge::Outflow,
            south: Edge::Outflow,
            north: Edge::Wall {
                velocity: [0.02, 0.0],
            },
        };
        let mut lattice = Lattice::new(nx, ny, edges, Rates::trt(0.57, 0.25)).unwrap();
        let mut seed = 100;
        for y in 0..ny {
            for x in 0..nx {
                seed += 1;
                lattice.set_populations(x, y, random_populations(seed));
            }
        }
        lattice.force.add(5, 3, 1e-3, 2e-3);
        lattice.force.add(6, 4, -1e-3, 5e-4);
        lattice.body_force = [1e-5, -2e-6];
        lattice
    }

    /// The step computes the outflow edges' moments once per step, the general gather node by node, and a
    /// step in two parts (the rows away from the force, then the band) is the whole step: all three must
    /// agree bit for bit, at every edge.
    #[test]
    fn split_step_and_shared_outflow_moments_match_the_node_by_node_step() {
        let lattice = every_edge_lattice();
        let (nx, ny) = (lattice.nx(), lattice.ny());
        let expected: Vec<[f64; Q]> = (0..ny)
            .flat_map(|y| (0..nx).map(move |x| (x, y)))
            .map(|(x, y)| {
                let (fx, fy) = lattice.total_force(x, y);
                collide(lattice.gather(x, y), fx, fy, lattice.rates)
            })
            .collect();
        let mut whole = lattice.clone();
        whole.step();
        let mut split = lattice.clone();
        let mut away = split.begin_step(2..6);
        away.run();
        split.finish_step(away);
        // The band streamed by the thread that computed the force, alongside the rows away from it.
        let mut alongside = lattice.clone();
        let mut away = alongside.begin_step(2..6);
        let read = away.run_alongside(|fluid| (fluid.gather(7, 4), Some(&alongside.force)));
        assert_eq!(read, lattice.gather(7, 4));
        alongside.finish_step(away);
        for y in 0..ny {
            for x in 0..nx {
                let expected = expected[y * nx + x];
                assert_eq!(whole.populations(x, y), expected, "whole, node {x} {y}");
                assert_eq!(split.populations(x, y), expected, "split, node {x} {y}");
                assert_eq!(alongside.populations(x, y), expected, "alongside, {x} {y}");
            }
        }
        let mut abandoned = lattice.clone();
        let away = abandoned.begin_step(2..6);
        abandoned.abandon_step(away);
        assert_eq!(abandoned.populations(7, 4), lattice.populations(7, 4));
    }

    #[test]
    #[should_panic(expected = "outside the band")]
    fn a_split_step_refuses_force_outside_its_band() {
        let mut lattice = every_edge_lattice();
        let mut away = lattice.begin_step(4..6);
        away.run();
        lattice.finish_step(away);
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
    fn free_slip_walls_keep_a_plug_flow_exactly_and_let_no_mass_through() {
        // Uniform flow along free-slip walls is an exact solution: no shear, no flow through. No-slip walls
        // under the same flow slow it down.
        let mut edges = Edges::periodic();
        edges.south = Edge::FreeSlip;
        edges.north = Edge::FreeSlip;
        let (nx, ny) = (12, 9);
        let mut lattice = Lattice::new(nx, ny, edges.clone(), Rates::trt(0.7, 0.25)).unwrap();
        lattice.fill_equilibrium(|_, _| (1.0, 0.05, 0.0));
        for _ in 0..200 {
            lattice.step();
        }
        for y in 0..ny {
            for x in 0..nx {
                let (rho, ux, uy) = lattice.moments(x, y);
                assert!((rho - 1.0).abs() < 1e-13, "rho {rho} at {x} {y}");
                assert!((ux - 0.05).abs() < 1e-13, "ux {ux} at {x} {y}");
                assert!(uy.abs() < 1e-13, "uy {uy} at {x} {y}");
            }
        }
        // Free-slip on every side: a swirling flow in a closed box keeps its mass exactly.
        let mut closed = Edges::periodic();
        closed.west = Edge::FreeSlip;
        closed.east = Edge::FreeSlip;
        closed.south = Edge::FreeSlip;
        closed.north = Edge::FreeSlip;
        let mut lattice = Lattice::new(nx, ny, closed, Rates::trt(0.7, 0.25)).unwrap();
        lattice.fill_equilibrium(|x, y| {
            let (sx, sy) = (x as f64 / nx as f64, y as f64 / ny as f64);
            (
                1.0,
                0.02 * (std::f64::consts::TAU * sy).sin(),
                -0.02 * (std::f64::consts::TAU * sx).sin(),
            )
        });
        let mass = lattice.totals().0;
        for _ in 0..200 {
            lattice.step();
        }
        assert!((lattice.totals().0 - mass).abs() < 1e-10 * mass);
        // The same plug flow between no-slip walls loses momentum to them.
        edges.south = Edge::Wall {
            velocity: [0.0, 0.0],
        };
        edges.north = edges.south.clone();
        let mut lattice = Lattice::new(nx, ny, edges, Rates::trt(0.7, 0.25)).unwrap();
        lattice.fill_equilibrium(|_, _| (1.0, 0.05, 0.0));
        for _ in 0..200 {
            lattice.step();
        }
        assert!(lattice.moments(nx / 2, 0).1 < 0.04);
    }

    #[test]
    fn clearing_the_force_field_zeros_every_written_node_and_its_band() {
        let mut force = ForceField::new(9, 8);
        force.add(2, 1, 1.0, -1.0);
        force.add(8, 6, 0.5, 0.25);
        force.add(2, 1, 1.0, 1.0);
        assert_eq!(force.rows(), 1..7);
        assert_eq!(force.at(2, 1), (2.0, 0.0));
        force.clear();
        assert!(force.fx.iter().chain(&force.fy).all(|&f| f == 0.0));
        assert!(force.rows().is_empty());
        force.add(0, 3, 1.0, 2.0);
        assert_eq!((force.rows(), force.at(0, 3)), (3..4, (1.0, 2.0)));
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
