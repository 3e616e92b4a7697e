//! The collision: TRT or BGK relaxation rates and the collision of one node with Guo forcing.

use super::stencil::{Q, W, raw_moments};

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
