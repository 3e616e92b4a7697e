//! Swimmer throughput at the given resolution.
fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let s = wriggler_solver_ib_lbm::bench::swimmer_throughput(a[0] as u32, a[1]).unwrap();
    println!("{s:?}");
}
