//! Criterion benchmark of the fused stream-collide step (periodic D2Q9, TRT, f64), reported as elements =
//! lattice cells so that criterion prints cell updates per second. `wriggler bench lbm` gives the same kernel
//! against the measured memory bandwidth.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_main};
use wriggler_solver_ib_lbm::lattice::{Edges, Lattice, Rates};

fn stream_collide(c: &mut Criterion) {
    let mut group = c.benchmark_group("stream_collide");
    for n in [256usize, 1024] {
        let mut lattice =
            Lattice::new(n, n, Edges::periodic(), Rates::trt(0.6, 0.25)).expect("a valid lattice");
        lattice.fill_equilibrium(|x, y| {
            let k = std::f64::consts::TAU / n as f64;
            (
                1.0,
                0.02 * (k * x as f64).sin() * (k * y as f64).cos(),
                -0.02 * (k * x as f64).cos() * (k * y as f64).sin(),
            )
        });
        group.throughput(Throughput::Elements((n * n) as u64));
        group.sample_size(10);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| lattice.step());
        });
    }
    group.finish();
}

// The macro generates an undocumented `benches` function.
#[allow(missing_docs)]
mod group {
    criterion::criterion_group!(benches, super::stream_collide);
}
use group::benches;
criterion_main!(benches);
