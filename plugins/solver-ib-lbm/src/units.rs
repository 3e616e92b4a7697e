//! Conversion between physical units (SI, per unit depth in 2D) and lattice units (dx = dt = 1, fluid
//! density 1), and the stability limits every set-up is checked against before a time step runs.

use serde::Serialize;

/// The smallest relaxation time accepted: below it the TRT/BGK collision loses stability at the cell
/// Reynolds numbers of the swimmer.
pub const MIN_TAU: f64 = 0.503;
/// The largest lattice speed accepted anywhere in a set-up (Mach number sqrt(3) x 0.1 = 0.17): the
/// compressibility error grows as the square of it.
pub const MAX_LATTICE_SPEED: f64 = 0.1;

/// The physical size of one lattice spacing and time step, and the fluid density.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Units {
    /// Lattice spacing (m).
    pub dx: f64,
    /// Time step (s).
    pub dt: f64,
    /// Fluid density (kg/m^3).
    pub density: f64,
}

impl Units {
    /// Physical speed (m/s) to lattice units.
    pub fn speed_to_lattice(&self, v: f64) -> f64 {
        v * self.dt / self.dx
    }

    /// Lattice speed to m/s.
    pub fn speed_to_physical(&self, v: f64) -> f64 {
        v * self.dx / self.dt
    }

    /// Kinematic viscosity (m^2/s) to lattice units.
    pub fn viscosity_to_lattice(&self, nu: f64) -> f64 {
        nu * self.dt / (self.dx * self.dx)
    }

    /// Relaxation time for kinematic viscosity `nu` (m^2/s).
    pub fn tau(&self, nu: f64) -> f64 {
        0.5 + 3.0 * self.viscosity_to_lattice(nu)
    }

    /// Lattice force (per node) to N per unit depth.
    pub fn force_to_physical(&self) -> f64 {
        self.density * self.dx.powi(3) / (self.dt * self.dt)
    }

    /// Lattice torque to N m per unit depth.
    pub fn torque_to_physical(&self) -> f64 {
        self.density * self.dx.powi(4) / (self.dt * self.dt)
    }

    /// Lattice momentum to kg m/s per unit depth.
    pub fn momentum_to_physical(&self) -> f64 {
        self.density * self.dx.powi(3) / self.dt
    }

    /// Lattice angular momentum to kg m^2/s per unit depth.
    pub fn angular_momentum_to_physical(&self) -> f64 {
        self.density * self.dx.powi(4) / self.dt
    }

    /// Physical acceleration (m/s^2) to lattice units.
    pub fn acceleration_to_lattice(&self, a: f64) -> f64 {
        a * self.dt * self.dt / self.dx
    }
}

/// The lattice parameters a set-up derived, reported with every rollout and checked before it runs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LatticeReport {
    /// Nodes along x and y.
    pub nodes: [usize; 2],
    /// Physical units of the lattice.
    pub units: Units,
    /// Relaxation time.
    pub tau: f64,
    /// Kinematic viscosity, lattice units.
    pub viscosity: f64,
    /// The largest speed expected in the flow, lattice units.
    pub peak_speed: f64,
    /// Lattice Mach number of that speed (peak_speed / c_s).
    pub mach: f64,
    /// Time steps per gait cycle (swimmer set-ups) or per characteristic time.
    pub steps_per_unit_time: f64,
}

/// A set-up outside the stable range.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StabilityError {
    /// tau below [`MIN_TAU`].
    #[error("relaxation time tau = {tau:.5} is below {MIN_TAU} (unstable): {hint}")]
    TauTooSmall {
        /// The derived tau.
        tau: f64,
        /// What to change.
        hint: String,
    },
    /// Peak lattice speed above [`MAX_LATTICE_SPEED`].
    #[error("peak lattice speed {speed:.4} exceeds {MAX_LATTICE_SPEED} (Mach {mach:.3}): {hint}")]
    TooFast {
        /// The peak speed.
        speed: f64,
        /// Its Mach number.
        mach: f64,
        /// What to change.
        hint: String,
    },
}

impl LatticeReport {
    /// Checks tau and the peak lattice speed; `hint` says which settings to change.
    pub fn check(&self, hint: &str) -> Result<(), StabilityError> {
        if self.tau.is_nan() || self.tau < MIN_TAU {
            return Err(StabilityError::TauTooSmall {
                tau: self.tau,
                hint: hint.to_string(),
            });
        }
        if self.peak_speed.is_nan() || self.peak_speed > MAX_LATTICE_SPEED {
            return Err(StabilityError::TooFast {
                speed: self.peak_speed,
                mach: self.mach,
                hint: hint.to_string(),
            });
        }
        Ok(())
    }
}

/// Lattice speed of sound.
pub const SOUND_SPEED: f64 = 0.577_350_269_189_625_8;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conversions_round_trip() {
        let u = Units {
            dx: 1e-4,
            dt: 5e-5,
            density: 1000.0,
        };
        assert!((u.speed_to_physical(u.speed_to_lattice(0.03)) - 0.03).abs() < 1e-15);
        // nu = 1e-6: nu_lu = 1e-6 * 5e-5 / 1e-8 = 5e-3, tau = 0.515.
        assert!((u.tau(1e-6) - 0.515).abs() < 1e-12);
        assert!((u.force_to_physical() - 1000.0 * 1e-12 / 25e-10).abs() < 1e-15);
    }

    #[test]
    fn unstable_parameters_are_reported() {
        let mut r = LatticeReport {
            nodes: [10, 10],
            units: Units {
                dx: 1.0,
                dt: 1.0,
                density: 1.0,
            },
            tau: 0.501,
            viscosity: 0.001 / 3.0,
            peak_speed: 0.05,
            mach: 0.05 / SOUND_SPEED,
            steps_per_unit_time: 100.0,
        };
        let err = r.check("raise cells_per_length").unwrap_err();
        assert!(err.to_string().contains("tau = 0.50100"), "{err}");
        r.tau = 0.6;
        r.peak_speed = 0.2;
        assert!(matches!(r.check(""), Err(StabilityError::TooFast { .. })));
        r.peak_speed = 0.05;
        assert!(r.check("").is_ok());
    }
}
