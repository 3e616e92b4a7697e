use wriggler_plugin::{Solver, StartPose};
use wriggler_solver_ib_lbm::{IbLbmConfig, IbLbmSolver};
use wriggler_swimmer::GaitParams;
fn main() {
    let a: Vec<f64> = std::env::args()
        .skip(1)
        .map(|s| s.parse().unwrap())
        .collect();
    let mut config = IbLbmConfig::default();
    config.grid.cells_per_length = a[0] as u32;
    config.record.vorticity_per_cycle = 0;
    if a.len() > 2 && a[2] > 0.0 {
        config.grid.boundary = wriggler_solver_ib_lbm::solver::Boundary::Periodic;
    }
    if a.len() > 3 && a[3] > 0.0 {
        config.fluid.reynolds = Some(a[3]);
    }
    if a.len() > 4 && a[4] > 0.0 {
        config.grid.follow = false;
    }
    let gait = GaitParams::larva_default();
    let mut s = IbLbmSolver::new(config).unwrap();
    s.reset(&gait, &StartPose::default()).unwrap();
    let d = s.derived().unwrap().clone();
    println!(
        "{:?} visc {} steps/cycle {}",
        d.report, d.viscosity, d.steps_per_cycle
    );
    let mut frames: Vec<wriggler_lake::Frame> = Vec::new();
    let t0 = std::time::Instant::now();
    for k in 0..(a[1] * 10.0) as usize {
        let r = s.advance(&gait, gait.period() / 10.0, &mut frames);
        let f = s.frame();
        let flow = s.flow().unwrap();
        println!(
            "t/T {:.1} x {:.3} y {:.3} mm heading {:.3} v ({:.4},{:.4}) F ({:.2e},{:.2e}) T {:.2e} ib {:?} P {:?} wall {:.1}s",
            (k + 1) as f64 / 10.0,
            f.x * 1e3,
            f.y * 1e3,
            f.heading,
            f.vx,
            f.vy,
            f.net_force[0],
            f.net_force[1],
            f.torque,
            flow.last_forcing,
            flow.total_momentum(),
            t0.elapsed().as_secs_f64()
        );
        if let Err(e) = r {
            println!("error {e}");
            break;
        }
    }
}
