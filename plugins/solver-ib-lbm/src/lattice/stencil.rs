//! The D2Q9 stencil: velocities, weights, opposite directions, the equilibrium and the raw moments.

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
