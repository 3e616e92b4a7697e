fn main() {
    let a: Vec<usize> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let r = wriggler_solver_ib_lbm::bench::run(a[0], a[1], a[2], 3, &[1, 2]);
    for row in r.rows {
        println!(
            "{} threads: {:.1} MLUPS, {:.1} GB/s, ratio {:.3}",
            row.threads, row.mlups, row.bandwidth_gb_s, row.ratio
        );
    }
}
