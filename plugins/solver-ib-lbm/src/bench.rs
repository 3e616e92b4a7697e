//! The lattice benchmark: MLUPS of the fused stream-collide on a periodic domain against the memory
//! bandwidth measured in the same run by a STREAM-style copy, for a list of thread counts.
//!
//! The bound is bandwidth / bytes per cell update (nine loads and nine stores: 144 bytes with f64
//! populations, 72 with f32); the ratio of the measured MLUPS to it says how close the kernel comes to the
//! machine's limit. Every kernel runs with the two-array pull streaming the solvers use, in every population
//! storage asked for, and (f64 only) with in-place (AA) streaming on one array
//! ([`crate::lattice::InPlaceLattice`]), on the same grid in the same run.

use crate::lattice::{
    Edges, InPlaceLattice, Isa, KernelChoice, Lattice, Q, Rates, RowLoop, Storage,
};
use serde::Serialize;
use std::time::Instant;
use wriggler_plugin::{ToolContext, ToolError, parse_args, print_report};

/// One measured row of the benchmark.
#[derive(Clone, Debug, Serialize)]
pub struct BenchRow {
    /// Worker threads.
    pub threads: usize,
    /// The interior loop that ran.
    pub kernel: KernelChoice,
    /// `two-array` (pull from one array into the other, what the solvers run) or `in-place` (AA pattern).
    pub streaming: &'static str,
    /// How the populations are stored (`f64` or `f32`).
    pub storage: Storage,
    /// Bytes per cell update of that storage, which the bound uses.
    pub bytes_per_cell_update: f64,
    /// Million lattice-cell updates per second (best of the repetitions).
    pub mlups: f64,
    /// Copy bandwidth (GB/s, 1e9 bytes, counting one read and one write per element as STREAM does).
    pub bandwidth_gb_s: f64,
    /// bandwidth / bytes per cell update (MLUPS).
    pub bound_mlups: f64,
    /// mlups / bound_mlups.
    pub ratio: f64,
}

/// The benchmark's settings and results.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    /// Nodes along x.
    pub nx: usize,
    /// Nodes along y.
    pub ny: usize,
    /// Time steps per repetition.
    pub steps: usize,
    /// Repetitions (the best counts).
    pub repeats: usize,
    /// One row per thread count, kernel, storage and streaming.
    pub rows: Vec<BenchRow>,
}

/// Bytes one cell update moves: nine populations loaded and nine stored.
pub fn bytes_per_cell_update(storage: Storage) -> f64 {
    (2 * Q * storage.bytes()) as f64
}

/// A STREAM-style copy between two arrays of `len` f64, split over the current rayon pool.
struct CopyProbe {
    src: Vec<f64>,
    dst: Vec<f64>,
}

impl CopyProbe {
    fn new(len: usize) -> Self {
        use rayon::prelude::*;
        let src: Vec<f64> = (0..len).into_par_iter().map(|i| i as f64).collect();
        let mut dst = vec![0.0f64; len];
        // First touch outside the timing.
        dst.par_iter_mut().for_each(|v| *v = 1.0);
        Self { src, dst }
    }

    /// Bandwidth of one copy (GB/s, one read and one write per element as STREAM counts).
    fn measure(&mut self) -> f64 {
        use rayon::prelude::*;
        let len = self.src.len();
        let chunk = len.div_ceil(rayon::current_num_threads() * 4).max(1 << 12);
        let start = Instant::now();
        self.dst
            .par_chunks_mut(chunk)
            .zip(self.src.par_chunks(chunk))
            .for_each(|(d, s)| d.copy_from_slice(s));
        let seconds = start.elapsed().as_secs_f64();
        std::hint::black_box(&self.dst);
        (2 * len * 8) as f64 / seconds / 1e9
    }
}

/// A periodic lattice with a smooth flow, for timing.
fn benchmark_lattice(nx: usize, ny: usize, storage: Storage) -> Lattice {
    let rates = Rates::trt(0.6, 0.25);
    let mut lattice = Lattice::with_storage(nx, ny, Edges::periodic(), rates, storage)
        .expect("benchmark lattice is at least 3 x 3");
    lattice.fill_equilibrium(|x, y| {
        let (kx, ky) = (
            std::f64::consts::TAU / nx as f64,
            std::f64::consts::TAU / ny as f64,
        );
        (
            1.0,
            0.02 * (kx * x as f64).sin() * (ky * y as f64).cos(),
            -0.02 * (kx * x as f64).cos() * (ky * y as f64).sin(),
        )
    });
    lattice.step();
    lattice
}

/// MLUPS of `steps` in-place steps (an even count, so that every measurement ends in the usual layout).
fn measure_in_place(lattice: &mut InPlaceLattice, steps: usize) -> f64 {
    let steps = steps.div_ceil(2) * 2;
    let start = Instant::now();
    for _ in 0..steps {
        lattice.step();
    }
    let seconds = start.elapsed().as_secs_f64();
    std::hint::black_box(lattice.populations(0, 0));
    (lattice.nx() * lattice.ny() * steps) as f64 / seconds / 1e6
}

/// MLUPS of `steps` steps.
fn measure_lattice(lattice: &mut Lattice, steps: usize) -> f64 {
    let start = Instant::now();
    for _ in 0..steps {
        lattice.step();
    }
    let seconds = start.elapsed().as_secs_f64();
    std::hint::black_box(lattice.moments(0, 0));
    (lattice.nx() * lattice.ny() * steps) as f64 / seconds / 1e6
}

/// Runs the benchmark for every thread count, kernel and storage. The copy moves as many bytes as one f64
/// lattice step (two arrays of 9 nx ny f64), so both numbers see the same memory level; the copy and every
/// kernel alternate `repeats` times and the best of each counts, so that all are measured under the same
/// conditions (these machines are shared and their bandwidth varies by tens of percent from second to
/// second).
pub fn run(
    nx: usize,
    ny: usize,
    steps: usize,
    repeats: usize,
    threads: &[usize],
    kernels: &[KernelChoice],
    storages: &[Storage],
) -> BenchReport {
    // What each measurement runs: (kernel, streaming, storage), in the order of the report's rows.
    let cases: Vec<(KernelChoice, &'static str, Storage)> = (kernels.iter())
        .flat_map(|&kernel| {
            storages.iter().flat_map(move |&storage| {
                let in_place = (storage == Storage::F64).then_some((kernel, "in-place", storage));
                std::iter::once((kernel, "two-array", storage)).chain(in_place)
            })
        })
        .collect();
    let rows = threads
        .iter()
        .flat_map(|&t| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(t)
                .build()
                .expect("a rayon pool");
            pool.install(|| {
                let mut copy = CopyProbe::new(9 * nx * ny);
                let mut lattices: Vec<Lattice> = (storages.iter())
                    .map(|&storage| benchmark_lattice(nx, ny, storage))
                    .collect();
                let mut in_place =
                    (lattices.iter())
                        .find(|l| l.storage() == Storage::F64)
                        .map(|l| {
                            InPlaceLattice::from_lattice(l)
                                .expect("the benchmark lattice is periodic")
                        });
                let mut bandwidth = 0.0f64;
                let mut mlups = vec![0.0f64; cases.len()];
                for _ in 0..repeats.max(1) {
                    bandwidth = bandwidth.max(copy.measure()).max(copy.measure());
                    for (best, &(kernel, streaming, storage)) in mlups.iter_mut().zip(&cases) {
                        let measured = if streaming == "in-place" {
                            let lattice = in_place.as_mut().expect("made when f64 is measured");
                            lattice
                                .set_kernel(kernel)
                                .expect("kernels are checked against the CPU before the run");
                            measure_in_place(lattice, steps)
                        } else {
                            let at = storages.iter().position(|s| *s == storage);
                            let lattice = &mut lattices[at.expect("one lattice per storage")];
                            lattice
                                .set_kernel(kernel)
                                .expect("kernels are checked against the CPU before the run");
                            measure_lattice(lattice, steps)
                        };
                        *best = best.max(measured);
                    }
                }
                (cases.iter().zip(mlups))
                    .map(|(&(kernel, streaming, storage), mlups)| {
                        let bytes = bytes_per_cell_update(storage);
                        let bound = bandwidth * 1e9 / bytes / 1e6;
                        BenchRow {
                            threads: t,
                            kernel,
                            streaming,
                            storage,
                            bytes_per_cell_update: bytes,
                            mlups,
                            bandwidth_gb_s: bandwidth,
                            bound_mlups: bound,
                            ratio: mlups / bound,
                        }
                    })
                    .collect::<Vec<_>>()
            })
        })
        .collect();
    BenchReport {
        nx,
        ny,
        steps,
        repeats,
        rows,
    }
}

/// Throughput of a whole swimmer rollout (default larva gait and solver settings at `cells_per_length`).
#[derive(Clone, Debug, Serialize)]
pub struct SwimmerThroughput {
    /// Cells per body length.
    pub cells_per_length: u32,
    /// How the populations were stored.
    pub storage: Storage,
    /// Lattice nodes (of the refined patch, with one).
    pub nodes: [usize; 2],
    /// The coarse lattice's nodes around a refined patch.
    pub coarse_nodes: Option<[usize; 2]>,
    /// Time steps per gait cycle.
    pub steps_per_cycle: u64,
    /// Steps measured.
    pub steps: u64,
    /// Time steps per second of wall time.
    pub steps_per_second: f64,
    /// Wall seconds per simulated gait cycle.
    pub seconds_per_cycle: f64,
    /// MLUPS of the rollout's lattice stepped bare (the same domain and edges, no bodies), timed after it;
    /// with a refined patch, of the patch's two steps and the coarse lattice's one together, counted per patch
    /// step (the patch's nodes plus half the coarse ones).
    pub mlups: f64,
    /// The share of a swimmer step that the bodies add to the bare lattice step: 1 - bare step / swimmer step.
    pub bodies_overhead: f64,
    /// Fraction of the wall time spent in the stages besides the lattice update (immersed boundary, coupling,
    /// guards); the lattice rows away from the bodies stream on the other threads during part of it.
    pub body_fraction: f64,
    /// Each stage's share of the stepping time, in the order a step runs them.
    pub stages: Vec<(String, f64)>,
    /// The lattice rows away from the bodies, streamed on the other threads alongside the forcing stages:
    /// their wall time as a share of the stepping time (overlapping the stages', not part of their sum).
    pub lattice_away_fraction: f64,
}

/// Runs the default larva for `cycles` gait cycles at `cells_per_length` with its populations in `storage`
/// (and `refined_patch` as `grid.refined_patch`) and times it.
pub fn swimmer_throughput(
    cells_per_length: u32,
    cycles: f64,
    storage: Storage,
    refined_patch: Option<[f64; 2]>,
) -> Result<SwimmerThroughput, wriggler_plugin::SolverError> {
    use wriggler_plugin::{Solver, StartPose};
    use wriggler_swimmer::GaitParams;
    let mut config = crate::IbLbmConfig::default();
    config.grid.cells_per_length = cells_per_length;
    config.grid.refined_patch = refined_patch;
    config.collision.populations = storage;
    config.record.vorticity_per_cycle = 0;
    let gait = GaitParams::larva_default();
    let mut solver = crate::IbLbmSolver::new(config)?;
    solver.reset(&gait, &StartPose::default())?;
    let mut frames: Vec<wriggler_lake::Frame> = Vec::new();
    let start = Instant::now();
    solver.advance(&gait, cycles * gait.period(), &mut frames)?;
    let wall = start.elapsed().as_secs_f64();
    let flow = solver.flow().expect("reset");
    let derived = solver.derived().expect("reset");
    let steps = flow.steps;
    let [nx, ny] = derived.report.nodes;
    // The same lattice without its bodies: what the swimmer's step would cost if the bodies cost nothing.
    let mut bare = flow.lattice.clone();
    bare.force.clear();
    let mut bare_coarse = flow.surroundings.as_ref().map(|r| r.coarse().clone());
    let bare_steps = steps.clamp(20, 400).next_multiple_of(2);
    // On a thread of the pool, as the rollout's steps run.
    let bare_step = crate::flow::on_pool(|| {
        let bare_start = Instant::now();
        for k in 0..bare_steps {
            bare.step();
            if let Some(coarse) = bare_coarse.as_mut().filter(|_| k % 2 == 0) {
                coarse.step();
            }
        }
        bare_start.elapsed().as_secs_f64() / bare_steps as f64
    });
    let coarse_nodes = (flow.surroundings.as_ref()).map(|r| [r.coarse().nx(), r.coarse().ny()]);
    let updates = (nx * ny) as f64 + coarse_nodes.map_or(0.0, |[cx, cy]| 0.5 * (cx * cy) as f64);
    Ok(SwimmerThroughput {
        cells_per_length,
        storage,
        nodes: [nx, ny],
        coarse_nodes,
        steps_per_cycle: derived.steps_per_cycle,
        steps,
        steps_per_second: steps as f64 / wall,
        seconds_per_cycle: wall / (steps as f64 / derived.steps_per_cycle as f64),
        mlups: updates / bare_step / 1e6,
        bodies_overhead: 1.0 - bare_step * steps as f64 / wall,
        body_fraction: flow.timing.bodies() / flow.timing.total(),
        stages: {
            let total = flow.timing.total();
            (flow.timing.stages().iter())
                .map(|(name, seconds)| (name.to_string(), seconds / total))
                .collect()
        },
        lattice_away_fraction: flow.timing.lattice_away / flow.timing.total(),
    })
}

/// A kernel as `--kernel` names it: `isa/loop`.
pub fn kernel_name(kernel: KernelChoice) -> String {
    format!("{}/{}", kernel.isa.name(), kernel.row_loop.name())
}

/// The kernels `--kernel` asks for: `auto` (the one a solver runs), `all` (every one this CPU can run), or
/// `ISA/LOOP` (`baseline`, `avx2`, `avx512` / `fused`, `pairs`).
pub fn parse_kernels(values: &[String]) -> Result<Vec<KernelChoice>, String> {
    let mut out = Vec::new();
    let loops = [RowLoop::Fused, RowLoop::Pairs];
    for value in values {
        match value.as_str() {
            "auto" => out.push(KernelChoice::detect()),
            "all" => {
                for isa in Isa::ALL.into_iter().filter(|isa| isa.available()) {
                    out.extend(loops.map(|row_loop| KernelChoice { isa, row_loop }));
                }
            }
            other => {
                let (isa, row_loop) = other.split_once('/').ok_or_else(|| {
                    format!("--kernel {other:?}: expected auto, all or ISA/LOOP such as avx2/pairs")
                })?;
                let isa = *Isa::ALL.iter().find(|i| i.name() == isa).ok_or_else(|| {
                    format!("--kernel {other:?}: unknown instruction set {isa:?} (baseline, avx2, avx512)")
                })?;
                let row_loop = *loops.iter().find(|l| l.name() == row_loop).ok_or_else(|| {
                    format!("--kernel {other:?}: unknown loop {row_loop:?} (fused, pairs)")
                })?;
                if !isa.available() {
                    return Err(format!(
                        "--kernel {other:?}: this CPU has no {}",
                        isa.name()
                    ));
                }
                out.push(KernelChoice { isa, row_loop });
            }
        }
    }
    out.dedup();
    Ok(out)
}

/// The storages `--storage` asks for (`f64`, `f32`), in the order given, each once.
pub fn parse_storages(values: &[String]) -> Result<Vec<Storage>, String> {
    let mut out: Vec<Storage> = Vec::new();
    for value in values {
        let storage = (Storage::ALL.into_iter())
            .find(|s| s.name() == value)
            .ok_or_else(|| format!("--storage {value:?}: expected f64 or f32"))?;
        if !out.contains(&storage) {
            out.push(storage);
        }
    }
    if out.is_empty() {
        return Err("--storage: name at least one of f64, f32".into());
    }
    Ok(out)
}

/// The benchmark as a plain-text table.
pub fn format_report(report: &BenchReport, swimmers: &[SwimmerThroughput]) -> String {
    use std::fmt::Write as _;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "D2Q9 TRT (collision in f64), periodic {} x {}, {} steps x {} repeats (best); bound = copy bandwidth / bytes per cell update",
        report.nx, report.ny, report.steps, report.repeats
    );
    let _ = writeln!(
        out,
        "{:>7} {:>16} {:>10} {:>7} {:>6} {:>10} {:>10} {:>12} {:>8}",
        "threads",
        "kernel",
        "streaming",
        "storage",
        "bytes",
        "MLUPS",
        "copy GB/s",
        "bound MLUPS",
        "ratio"
    );
    for r in &report.rows {
        let _ = writeln!(
            out,
            "{:>7} {:>16} {:>10} {:>7} {:>6} {:>10.1} {:>10.2} {:>12.1} {:>8.3}",
            r.threads,
            kernel_name(r.kernel),
            r.streaming,
            r.storage.name(),
            r.bytes_per_cell_update,
            r.mlups,
            r.bandwidth_gb_s,
            r.bound_mlups,
            r.ratio
        );
    }
    for s in swimmers {
        let nodes = match s.coarse_nodes {
            None => format!("{} x {} nodes", s.nodes[0], s.nodes[1]),
            Some([cx, cy]) => format!(
                "a refined patch of {} x {} nodes in {} x {} coarse ones",
                s.nodes[0], s.nodes[1], cx, cy
            ),
        };
        let _ = writeln!(
            out,
            "swimmer at {} cells/L, {} populations ({nodes}, {} steps/cycle): {:.0} steps/s, {:.1} s per cycle; the bodies add {:.0}% to the bare lattice step ({:.1} MLUPS)",
            s.cells_per_length,
            s.storage.name(),
            s.steps_per_cycle,
            s.steps_per_second,
            s.seconds_per_cycle,
            100.0 * s.bodies_overhead,
            s.mlups,
        );
        // A stage that never ran (the refinement coupling without a patch) is left out.
        let shares: Vec<String> = (s.stages.iter())
            .filter(|(_, share)| *share > 0.0)
            .map(|(name, share)| format!("{name} {:.1}%", 100.0 * share))
            .collect();
        let _ = writeln!(out, "  per stage: {}", shares.join(", "));
        let _ = writeln!(
            out,
            "  the body stages take {:.0}% of the wall time, the lattice rows away from the body streaming alongside for {:.0}%",
            100.0 * s.body_fraction,
            100.0 * s.lattice_away_fraction
        );
    }
    out
}

#[cfg(test)]
mod tests {
    /// The swimmer's stage shares add up to its step, and the bare lattice it is compared with runs.
    #[test]
    fn swimmer_throughput_accounts_for_its_step() {
        let uniform = super::swimmer_throughput(32, 0.02, super::Storage::F64, None).unwrap();
        let refined =
            super::swimmer_throughput(48, 0.01, super::Storage::F64, Some([1.6, 1.4])).unwrap();
        assert_eq!(refined.coarse_nodes, Some([120, 96]));
        for s in [&uniform, &refined] {
            assert!(s.steps > 0 && s.steps_per_second > 0.0 && s.mlups > 0.0);
            let total: f64 = s.stages.iter().map(|(_, share)| share).sum();
            assert!((total - 1.0).abs() < 1e-9, "stage shares sum to {total}");
            assert!(s.body_fraction > 0.0 && s.body_fraction < 1.0);
            assert!((0.0..=1.0).contains(&s.lattice_away_fraction));
            assert!(s.bodies_overhead < 1.0, "{}", s.bodies_overhead);
        }
        let lines = super::format_report(
            &super::run(16, 16, 1, 1, &[1], &[], &[]),
            &[uniform, refined],
        );
        assert!(lines.contains("the bodies add"), "{lines}");
        assert!(
            lines.contains("a refined patch of 77 x 69 nodes in 120 x 96 coarse ones"),
            "{lines}"
        );
    }

    #[test]
    fn small_benchmark_reports_consistent_numbers() {
        use super::Storage;
        let kernels = super::parse_kernels(&["all".to_string()]).unwrap();
        let report = super::run(64, 32, 3, 1, &[1], &kernels, &Storage::ALL);
        assert_eq!(report.rows.len(), 3 * kernels.len());
        let labels: Vec<_> = (report.rows.iter().take(3))
            .map(|r| (r.streaming, r.storage, r.bytes_per_cell_update))
            .collect();
        assert_eq!(
            labels,
            [
                ("two-array", Storage::F64, 144.0),
                ("in-place", Storage::F64, 144.0),
                ("two-array", Storage::F32, 72.0)
            ]
        );
        let f32_row = &report.rows[2];
        assert!(
            (f32_row.bound_mlups - f32_row.bandwidth_gb_s * 1e3 / 72.0).abs()
                < 1e-9 * f32_row.bound_mlups
        );
        assert!(super::parse_kernels(&["avx3/pairs".to_string()]).is_err());
        assert!(super::parse_kernels(&["baseline/spiral".to_string()]).is_err());
        assert!(super::parse_storages(&["f16".to_string()]).is_err());
        assert_eq!(
            super::parse_storages(&["f32".into(), "f64".into(), "f32".into()]),
            Ok(vec![Storage::F32, Storage::F64])
        );
        let row = &report.rows[0];
        assert!(row.mlups > 0.0 && row.bandwidth_gb_s > 0.0);
        assert!(
            (row.bound_mlups - row.bandwidth_gb_s * 1e3 / 144.0).abs() < 1e-9 * row.bound_mlups
        );
        assert!((row.ratio - row.mlups / row.bound_mlups).abs() < 1e-12);
    }
}

/// The arguments of `wriggler bench lbm`.
#[derive(clap::Args)]
struct BenchArgs {
    /// Nodes along x of the periodic benchmark domain.
    #[arg(long, default_value_t = 1024)]
    nx: usize,
    /// Nodes along y.
    #[arg(long, default_value_t = 1024)]
    ny: usize,
    /// Time steps per repetition.
    #[arg(long, default_value_t = 40)]
    steps: usize,
    /// Repetitions; the best counts.
    #[arg(long, default_value_t = 8)]
    repeats: usize,
    /// Thread counts to measure, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Interior loops to measure side by side, comma-separated: `auto` (what a solver runs), `all` (every one
    /// this CPU can run) or ISA/LOOP with ISA baseline, avx2 or avx512 and LOOP fused or pairs.
    #[arg(long, value_delimiter = ',', default_value = "all")]
    kernel: Vec<String>,
    /// Population storages to measure side by side, comma-separated: `f64`, `f32` (the lattice rows and the
    /// swimmer both run each).
    #[arg(long, value_delimiter = ',', default_value = "f64,f32")]
    storage: Vec<String>,
    /// Cells per body length of the swimmer measurement (0 skips it).
    #[arg(long, default_value_t = 64)]
    swimmer_cells: u32,
    /// Gait cycles the swimmer measurement runs.
    #[arg(long, default_value_t = 0.25)]
    swimmer_cycles: f64,
    /// Run the swimmer on a refined patch of A,B body lengths (`grid.refined_patch`), the rest of the domain
    /// at half the resolution.
    #[arg(long, value_delimiter = ',')]
    swimmer_refined_patch: Option<Vec<f64>>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

fn bench_command() -> clap::Command {
    use clap::Args;
    BenchArgs::augment_args(clap::Command::new("lbm")).about(
        "Lattice MLUPS against the measured memory bandwidth, and the swimmer rollout throughput",
    )
}

fn run_bench(matches: &clap::ArgMatches, _: ToolContext<'_>) -> Result<(), ToolError> {
    let args: BenchArgs = parse_args(matches)?;
    if args.nx < 3 || args.ny < 3 || args.steps == 0 || args.threads.contains(&0) {
        return Err(ToolError::Invalid(
            "--nx and --ny must be at least 3, --steps and every --threads value at least 1".into(),
        ));
    }
    let kernels = parse_kernels(&args.kernel).map_err(ToolError::Invalid)?;
    let storages = parse_storages(&args.storage).map_err(ToolError::Invalid)?;
    let lattice = run(
        args.nx,
        args.ny,
        args.steps,
        args.repeats,
        &args.threads,
        &kernels,
        &storages,
    );
    let patch = match args.swimmer_refined_patch.as_deref() {
        None => None,
        Some(&[a, b]) => Some([a, b]),
        Some(other) => {
            return Err(ToolError::Invalid(format!(
                "--swimmer-refined-patch takes two sizes in body lengths, A,B; got {}",
                other.len()
            )));
        }
    };
    let swimmers = if args.swimmer_cells > 0 {
        (storages.iter())
            .map(|&storage| {
                swimmer_throughput(args.swimmer_cells, args.swimmer_cycles, storage, patch)
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| ToolError::Failed(format!("swimmer benchmark: {e}")))?
    } else {
        Vec::new()
    };
    let value = serde_json::json!({ "lattice": lattice, "swimmers": swimmers });
    print_report(args.json, &value, || format_report(&lattice, &swimmers))
}

wriggler_plugin::register_tool!(Some("bench"), bench_command, run_bench);
