//! Joint angles over time: the paper's 12-parameter periodic gait (Eq. 2) and a controller gait that adds
//! smoothly blended per-step residuals to it.

use crate::{Result, SwimmerError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Source of joint angles over time: the parametric gait, or a controller (an RL policy adds residuals per
/// control step).
pub trait Gait: Send + Sync {
    /// Joint angles (rad) and their time derivatives (rad/s) at time t (s) for joints at normalised arc-length
    /// positions `joints` (0 = head tip, 1 = tail tip); angles.len() == rates.len() == joints.len().
    fn joint_angles(&self, t: f64, joints: &[f64], angles: &mut [f64], rates: &mut [f64]);
    /// The period of the underlying periodic motion (s).
    fn period(&self) -> f64;
}

/// Amplitude scale c of the default larva gait (rad per joint), below the largest one for which the default
/// body never intersects itself over a period (see [`GaitParams::larva_default`]).
pub const LARVA_AMPLITUDE: f64 = 0.85;

/// Phase gradient k of the default larva gait (rad over the body length): phi(s) = k s.
pub const LARVA_WAVENUMBER: f64 = -4.0;

/// Angular frequency of the default larva gait (rad/s): a 5 Hz beat.
pub const LARVA_OMEGA: f64 = 10.0 * PI;

/// The paper's gait, Eq. 2: `theta(s,t) = (sum_{i=0..5} a_i s^i) * sin(omega t + sum_{i=0..4} b_i s^i)`, the
/// angle (rad) between the two segments meeting at normalised arc length s (0 = head tip, 1 = tail tip).
///
/// A positive angle turns the next segment (toward the tail) counter-clockwise relative to the previous one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct GaitParams {
    /// Amplitude polynomial coefficients a_0..a_5 of theta0(s) (rad per joint), paper p1..p6.
    pub amplitude: [f64; 6],
    /// Phase polynomial coefficients b_0..b_4 of phi(s) (rad), paper p7..p11.
    pub phase: [f64; 5],
    /// Angular frequency omega (rad/s), paper p12.
    pub omega: f64,
}

/// Horner evaluation of `sum_i c_i s^i`.
fn polynomial(coefficients: &[f64], s: f64) -> f64 {
    coefficients.iter().rev().fold(0.0, |acc, &c| acc * s + c)
}

impl GaitParams {
    /// Names of the 12 parameters in paper order (p1..p12), as used for parameter vectors and tables.
    pub const NAMES: [&'static str; 12] = [
        "p01", "p02", "p03", "p04", "p05", "p06", "p07", "p08", "p09", "p10", "p11", "p12",
    ];

    /// Builds the gait from the paper's parameter vector p1..p12 (amplitude a_0..a_5 in rad, phase b_0..b_4 in
    /// rad, omega in rad/s).
    pub fn from_vector(p: &[f64; 12]) -> Self {
        let mut amplitude = [0.0; 6];
        let mut phase = [0.0; 5];
        amplitude.copy_from_slice(&p[0..6]);
        phase.copy_from_slice(&p[6..11]);
        Self {
            amplitude,
            phase,
            omega: p[11],
        }
    }

    /// The paper's parameter vector p1..p12 (inverse of [`GaitParams::from_vector`]).
    pub fn to_vector(&self) -> [f64; 12] {
        let mut p = [0.0; 12];
        p[0..6].copy_from_slice(&self.amplitude);
        p[6..11].copy_from_slice(&self.phase);
        p[11] = self.omega;
        p
    }

    /// Amplitude theta0(s) (rad) at normalised arc length s.
    pub fn amplitude_at(&self, s: f64) -> f64 {
        polynomial(&self.amplitude, s)
    }

    /// Phase phi(s) (rad) at normalised arc length s.
    pub fn phase_at(&self, s: f64) -> f64 {
        polynomial(&self.phase, s)
    }

    /// Joint angle theta(s, t) (rad) at normalised arc length s and time t (s).
    pub fn theta(&self, s: f64, t: f64) -> f64 {
        self.amplitude_at(s) * (self.omega * t + self.phase_at(s)).sin()
    }

    /// Time derivative of the joint angle, d theta / dt (rad/s), at normalised arc length s and time t (s).
    pub fn theta_rate(&self, s: f64, t: f64) -> f64 {
        self.amplitude_at(s) * self.omega * (self.omega * t + self.phase_at(s)).cos()
    }

    /// The natural scale of each of the 12 parameters around this gait, for relative ranges and steps: the
    /// parameter's magnitude or, for a coefficient that is zero, the peak over the body of its polynomial
    /// (theta0(s) for a_i, phi(s) for b_i; zero if that polynomial vanishes everywhere).
    pub fn parameter_scales(&self) -> [f64; 12] {
        let peak = |f: &dyn Fn(f64) -> f64| {
            (0..=200).fold(0.0_f64, |m, k| m.max(f(k as f64 / 200.0).abs()))
        };
        let amplitude_scale = peak(&|s| self.amplitude_at(s));
        let phase_scale = peak(&|s| self.phase_at(s));
        let p = self.to_vector();
        std::array::from_fn(|i| {
            if p[i] != 0.0 {
                p[i].abs()
            } else if i < 6 {
                amplitude_scale
            } else if i < 11 {
                phase_scale
            } else {
                0.0
            }
        })
    }

    /// Period of the gait, 2 pi / |omega| (s).
    pub fn period(&self) -> f64 {
        2.0 * PI / self.omega.abs()
    }

    /// Checks that every coefficient is finite and omega is finite and non-zero; the error names the field
    /// (`amplitude[2]`, `phase[0]`, `omega`).
    pub fn validate(&self) -> Result<()> {
        for (i, &a) in self.amplitude.iter().enumerate() {
            if !a.is_finite() {
                return Err(SwimmerError::invalid(
                    format!("amplitude[{i}]"),
                    a,
                    "must be finite",
                ));
            }
        }
        for (i, &b) in self.phase.iter().enumerate() {
            if !b.is_finite() {
                return Err(SwimmerError::invalid(
                    format!("phase[{i}]"),
                    b,
                    "must be finite",
                ));
            }
        }
        if !self.omega.is_finite() || self.omega == 0.0 {
            return Err(SwimmerError::invalid(
                "omega",
                self.omega,
                "must be finite and non-zero (rad/s)",
            ));
        }
        Ok(())
    }

    /// The project's default larva gait, an estimate: the paper's live-larva fit is not published.
    ///
    /// - Frequency: omega = 10 pi rad/s, a 5 Hz beat (mosquito larvae beat a few Hz).
    /// - Amplitude: theta0(s) = c s^2 (3 - 2 s), i.e. `amplitude = [0, 0, 3c, -2c, 0, 0]`: the head and thorax
    ///   stay nearly stiff and the bending grows toward the tail, where the paddle sits; the cubic has zero
    ///   slope at the tail so the last joints bend about equally.
    /// - Phase: phi(s) = k s with k = -4 rad. Lines of constant phase satisfy omega t + k s = const, so the
    ///   bending wave travels from the head toward the tail, about two thirds of a wavelength on the body. In
    ///   the IB-LBM (`solver/ib-lbm`, water, Re_f = L^2 f / nu = 245) this gait swims tail first, as larvae
    ///   do: the large tail-heavy bending drives the paddle, and the body moves against the paddle's
    ///   sweep. The first estimate, k = +2 (a wave from tail to head), swam head first there; see the CFD's
    ///   resolution study in `pipelines/validation/swimmer-convergence.yaml` for the speeds.
    /// - c = 0.85 rad per joint. Scanning c in steps of 0.05, [`check_gait`](crate::check_gait) (64 samples
    ///   per period) finds no self-intersection of the default [`BodyConfig`](crate::BodyConfig) up to
    ///   c = 1.0; c = 1.05 makes the body cut through itself. c = 0.85 keeps a margin below that while still
    ///   curling the body strongly: the total curvature (the sum of the 11 joint angles, the angle between
    ///   head and tail segment) peaks at 3.40 rad (195 degrees).
    ///
    /// The swimming speed is the CFD's to measure, not claimed here.
    pub fn larva_default() -> Self {
        let c = LARVA_AMPLITUDE;
        Self {
            amplitude: [0.0, 0.0, 3.0 * c, -2.0 * c, 0.0, 0.0],
            phase: [0.0, LARVA_WAVENUMBER, 0.0, 0.0, 0.0],
            omega: LARVA_OMEGA,
        }
    }
}

impl Gait for GaitParams {
    fn joint_angles(&self, t: f64, joints: &[f64], angles: &mut [f64], rates: &mut [f64]) {
        assert_eq!(
            angles.len(),
            joints.len(),
            "angles.len() must equal joints.len()"
        );
        assert_eq!(
            rates.len(),
            joints.len(),
            "rates.len() must equal joints.len()"
        );
        for ((&s, angle), rate) in joints.iter().zip(angles.iter_mut()).zip(rates.iter_mut()) {
            let a = self.amplitude_at(s);
            let (sin, cos) = (self.omega * t + self.phase_at(s)).sin_cos();
            *angle = a * sin;
            *rate = a * self.omega * cos;
        }
    }

    fn period(&self) -> f64 {
        GaitParams::period(self)
    }
}

/// Cubic Hermite segment on tau in [0, 1] over an interval of `span` seconds from value `v0` with rate `d0`
/// (per second) to value `v1` with rate 0; returns (value, rate per second). With d0 = 0 this is the
/// smoothstep 3 tau^2 - 2 tau^3 from v0 to v1.
fn hermite(v0: f64, d0: f64, v1: f64, span: f64, tau: f64) -> (f64, f64) {
    let t2 = tau * tau;
    let t3 = t2 * tau;
    let h00 = 2.0 * t3 - 3.0 * t2 + 1.0;
    let h10 = t3 - 2.0 * t2 + tau;
    let h01 = -2.0 * t3 + 3.0 * t2;
    let dh00 = 6.0 * t2 - 6.0 * tau;
    let dh10 = 3.0 * t2 - 4.0 * tau + 1.0;
    let dh01 = -6.0 * t2 + 6.0 * tau;
    let value = h00 * v0 + h10 * span * d0 + h01 * v1;
    let rate = (dh00 * v0 + dh10 * span * d0 + dh01 * v1) / span;
    (value, rate)
}

/// The residual ramp started by the latest [`ControlledGait::push_residual`].
#[derive(Clone, Debug)]
struct Ramp {
    /// Start of the ramp (s).
    t0: f64,
    /// Residual at t0 (rad), per joint.
    start: Vec<f64>,
    /// Residual rate at t0 (rad/s), per joint; non-zero only when a push interrupts an unfinished ramp.
    start_rate: Vec<f64>,
    /// Residual reached at t0 + interval (rad), per joint.
    target: Vec<f64>,
}

impl Ramp {
    /// Residual (rad) and its rate (rad/s) of joint j at time t (s).
    fn eval(&self, j: usize, t: f64, interval: f64) -> (f64, f64) {
        let tau = (t - self.t0) / interval;
        if tau >= 1.0 {
            (self.target[j], 0.0)
        } else if tau >= 0.0 {
            hermite(
                self.start[j],
                self.start_rate[j],
                self.target[j],
                interval,
                tau,
            )
        } else {
            // Only reached by rounding of the caller's clock just before t0 (controllers advance forward in
            // time): the tangent continuation keeps value and rate continuous at t0.
            (
                self.start[j] + self.start_rate[j] * (t - self.t0),
                self.start_rate[j],
            )
        }
    }
}

/// Baseline gait plus per-control-step joint-angle residuals, blended smoothly (C1, smoothstep over each
/// control interval from the previous residual to the new one) so that angles and rates stay continuous.
///
/// The residuals are indexed by joint, in the order of the `joints` slice handed to [`Gait::joint_angles`]
/// (the [`Kinematics`](crate::Kinematics) joint order, head to tail). If a new residual is pushed before the
/// previous ramp has finished, the new ramp starts from the current residual and its rate (a cubic Hermite
/// blend, which reduces to the smoothstep when the previous ramp is complete), so the motion stays C1.
#[derive(Clone, Debug)]
pub struct ControlledGait {
    baseline: GaitParams,
    joints: usize,
    interval: f64,
    ramp: Option<Ramp>,
}

impl ControlledGait {
    /// A controller on top of `baseline` for a body with `joints` joints, blending each new residual in over
    /// `control_interval` seconds (must be finite and > 0). The residual starts at zero.
    pub fn new(baseline: GaitParams, joints: usize, control_interval: f64) -> Result<Self> {
        baseline.validate()?;
        if !control_interval.is_finite() || control_interval <= 0.0 {
            return Err(SwimmerError::invalid(
                "control_interval",
                control_interval,
                "must be finite and > 0 (s)",
            ));
        }
        Ok(Self {
            baseline,
            joints,
            interval: control_interval,
            ramp: None,
        })
    }

    /// Set the residual (rad, one per joint) that applies from control step starting at time `t_start` (s);
    /// the residual ramps from the previous one to this one over [t_start, t_start + interval].
    ///
    /// Errors if `residual` has the wrong length or a non-finite entry, or if `t_start` is not finite or
    /// earlier than the previous push.
    pub fn push_residual(&mut self, t_start: f64, residual: &[f64]) -> Result<()> {
        if residual.len() != self.joints {
            return Err(SwimmerError::Length {
                field: "residual".into(),
                expected: self.joints,
                got: residual.len(),
            });
        }
        if let Some((j, &r)) = residual.iter().enumerate().find(|(_, r)| !r.is_finite()) {
            return Err(SwimmerError::invalid(
                format!("residual[{j}]"),
                r,
                "must be finite (rad)",
            ));
        }
        if !t_start.is_finite() {
            return Err(SwimmerError::invalid(
                "t_start",
                t_start,
                "must be finite (s)",
            ));
        }
        match &mut self.ramp {
            None => {
                self.ramp = Some(Ramp {
                    t0: t_start,
                    start: vec![0.0; self.joints],
                    start_rate: vec![0.0; self.joints],
                    target: residual.to_vec(),
                });
            }
            Some(ramp) => {
                if t_start < ramp.t0 {
                    return Err(SwimmerError::invalid(
                        "t_start",
                        t_start,
                        format!(
                            "must not be earlier than the previous push at {} s",
                            ramp.t0
                        ),
                    ));
                }
                // Per joint, the new start depends only on that joint's old ramp, so the update is in place.
                for (j, &r) in residual.iter().enumerate() {
                    let (v, d) = ramp.eval(j, t_start, self.interval);
                    ramp.start[j] = v;
                    ramp.start_rate[j] = d;
                    ramp.target[j] = r;
                }
                ramp.t0 = t_start;
            }
        }
        Ok(())
    }

    /// Current residual (rad) and its rate (rad/s) per joint at time t (s), without the baseline.
    pub fn residual(&self, t: f64, values: &mut [f64], rates: &mut [f64]) {
        assert_eq!(
            values.len(),
            self.joints,
            "values.len() must equal the joint count"
        );
        assert_eq!(
            rates.len(),
            self.joints,
            "rates.len() must equal the joint count"
        );
        for j in 0..self.joints {
            (values[j], rates[j]) = match &self.ramp {
                Some(ramp) => ramp.eval(j, t, self.interval),
                None => (0.0, 0.0),
            };
        }
    }

    /// Drops all residuals: the gait is the baseline again (for a new episode).
    pub fn clear_residuals(&mut self) {
        self.ramp = None;
    }

    /// The baseline gait the residuals are added to.
    pub fn baseline(&self) -> &GaitParams {
        &self.baseline
    }

    /// Number of joints the residuals apply to.
    pub fn num_joints(&self) -> usize {
        self.joints
    }

    /// Blend time of each residual (s).
    pub fn control_interval(&self) -> f64 {
        self.interval
    }
}

impl Gait for ControlledGait {
    /// Baseline angles plus the blended residual. Panics if `joints.len()` differs from the joint count given
    /// to [`ControlledGait::new`].
    fn joint_angles(&self, t: f64, joints: &[f64], angles: &mut [f64], rates: &mut [f64]) {
        assert_eq!(
            joints.len(),
            self.joints,
            "ControlledGait built for {} joints, asked for {}",
            self.joints,
            joints.len()
        );
        self.baseline.joint_angles(t, joints, angles, rates);
        if let Some(ramp) = &self.ramp {
            for (j, (angle, rate)) in angles.iter_mut().zip(rates.iter_mut()).enumerate() {
                let (v, d) = ramp.eval(j, t, self.interval);
                *angle += v;
                *rate += d;
            }
        }
    }

    fn period(&self) -> f64 {
        self.baseline.period()
    }
}

/// A gait whose parameters switch at chosen times, each switch blended in smoothly: after a switch at `t0`
/// to parameters `p` the joint angles are those of the parameters `p_prev + w(t) (p - p_prev)`, with `w`
/// rising from 0 to 1 over `[t0, t0 + blend]` as a smoothstep (zero slope at both ends, so the angles and
/// their rates stay continuous). Every parameter set in one schedule shares one omega: a change of omega would
/// move the phase `omega t` by an amount that grows with t.
///
/// This is the gait of an agent that acts on the gait parameters themselves (one decision per cycle or half
/// cycle): once a blend has ended, the motion is exactly a member of the 12-parameter family.
#[derive(Clone, Debug)]
pub struct ScheduledGait {
    previous: GaitParams,
    current: GaitParams,
    t0: f64,
    blend: f64,
}

impl ScheduledGait {
    /// A schedule that starts with `start` (validated) and blends each switch over `blend` seconds (finite,
    /// > 0).
    pub fn new(start: GaitParams, blend: f64) -> Result<Self> {
        start.validate()?;
        if !(blend.is_finite() && blend > 0.0) {
            return Err(SwimmerError::invalid(
                "blend",
                blend,
                "must be finite and > 0 (s)",
            ));
        }
        Ok(Self {
            previous: start.clone(),
            current: start,
            t0: f64::NEG_INFINITY,
            blend,
        })
    }

    /// Switches to `params` from time `t_start` (s). A switch during the previous blend starts from the
    /// parameters blended so far. Errors for an invalid gait, another omega, or a time before the last switch.
    pub fn switch(&mut self, t_start: f64, params: GaitParams) -> Result<()> {
        params.validate()?;
        if params.omega != self.current.omega {
            return Err(SwimmerError::invalid(
                "omega",
                params.omega,
                format!(
                    "must stay {} rad/s within one schedule (a new omega would jump the phase)",
                    self.current.omega
                ),
            ));
        }
        if !t_start.is_finite() || t_start < self.t0 {
            return Err(SwimmerError::invalid(
                "t_start",
                t_start,
                format!(
                    "must be finite and not before the last switch at {} s",
                    self.t0
                ),
            ));
        }
        self.previous = self.params_at(t_start);
        self.current = params;
        self.t0 = t_start;
        Ok(())
    }

    /// Back to `start` with no switch pending (a new episode).
    pub fn restart(&mut self, start: GaitParams) -> Result<()> {
        *self = Self::new(start, self.blend)?;
        Ok(())
    }

    /// The parameters switched to last: the motion once the blend has ended.
    pub fn current(&self) -> &GaitParams {
        &self.current
    }

    /// Blend time of a switch (s).
    pub fn blend(&self) -> f64 {
        self.blend
    }

    /// The blend weight w and its rate dw/dt at time t.
    fn weight(&self, t: f64) -> (f64, f64) {
        let u = (t - self.t0) / self.blend;
        if u >= 1.0 {
            (1.0, 0.0)
        } else if u <= 0.0 {
            (0.0, 0.0)
        } else {
            (u * u * (3.0 - 2.0 * u), 6.0 * u * (1.0 - u) / self.blend)
        }
    }

    /// The blended parameters at time t (s).
    pub fn params_at(&self, t: f64) -> GaitParams {
        let (w, _) = self.weight(t);
        let (a, b) = (self.previous.to_vector(), self.current.to_vector());
        GaitParams::from_vector(&std::array::from_fn(|i| a[i] + w * (b[i] - a[i])))
    }
}

impl Gait for ScheduledGait {
    fn joint_angles(&self, t: f64, joints: &[f64], angles: &mut [f64], rates: &mut [f64]) {
        let (w, dw) = self.weight(t);
        if dw == 0.0 {
            let p = if w >= 1.0 {
                &self.current
            } else {
                &self.previous
            };
            return p.joint_angles(t, joints, angles, rates);
        }
        let blended = self.params_at(t);
        let omega = self.current.omega;
        for ((&s, angle), rate) in joints.iter().zip(angles.iter_mut()).zip(rates.iter_mut()) {
            let a = blended.amplitude_at(s);
            let da = self.current.amplitude_at(s) - self.previous.amplitude_at(s);
            let dphi = self.current.phase_at(s) - self.previous.phase_at(s);
            let (sin, cos) = (omega * t + blended.phase_at(s)).sin_cos();
            *angle = a * sin;
            *rate = dw * da * sin + a * cos * (omega + dw * dphi);
        }
    }

    fn period(&self) -> f64 {
        self.current.period()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_gait() -> GaitParams {
        GaitParams::from_vector(&[
            0.1, -0.3, 0.7, 0.2, -0.4, 0.05, 0.3, 1.5, -0.8, 0.25, 0.1, 7.0,
        ])
    }

    #[test]
    fn theta_matches_closed_formula() {
        let g = sample_gait();
        let p = g.to_vector();
        for &(s, t) in &[
            (0.0, 0.0),
            (0.25, 0.13),
            (0.5, 1.7),
            (0.9, -0.4),
            (1.0, 3.3),
        ] {
            let amp: f64 = (0..6).map(|i| p[i] * f64::powi(s, i as i32)).sum();
            let phase: f64 = (0..5).map(|i| p[i + 6] * f64::powi(s, i as i32)).sum();
            let expected = amp * (p[11] * t + phase).sin();
            assert!((g.theta(s, t) - expected).abs() < 1e-14, "theta({s},{t})");
        }
        // Hand-evaluated point: s = 0.5, t = 0.1.
        let amp: f64 = 0.1 - 0.3 * 0.5 + 0.7 * 0.25 + 0.2 * 0.125 - 0.4 * 0.0625 + 0.05 * 0.03125;
        let phase: f64 = 0.3 + 1.5 * 0.5 - 0.8 * 0.25 + 0.25 * 0.125 + 0.1 * 0.0625;
        assert!((g.theta(0.5, 0.1) - amp * (0.7 + phase).sin()).abs() < 1e-15);
    }

    #[test]
    fn theta_rate_matches_central_difference() {
        let g = sample_gait();
        let h = 1e-5;
        for &(s, t) in &[(0.1, 0.0), (0.4, 0.31), (0.75, 1.1), (1.0, 2.9)] {
            let fd = (g.theta(s, t + h) - g.theta(s, t - h)) / (2.0 * h);
            // Truncation error ~ h^2 omega^3 |theta0| / 6 < 1e-8.
            assert!((g.theta_rate(s, t) - fd).abs() < 1e-7, "rate at ({s},{t})");
        }
    }

    #[test]
    fn vector_round_trip_and_names() {
        let p = [
            1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, 12.0,
        ];
        let g = GaitParams::from_vector(&p);
        assert_eq!(g.amplitude, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(g.phase, [7.0, 8.0, 9.0, 10.0, 11.0]);
        assert_eq!(g.omega, 12.0);
        assert_eq!(g.to_vector(), p);
        assert_eq!(GaitParams::NAMES[0], "p01");
        assert_eq!(GaitParams::NAMES[11], "p12");
    }

    #[test]
    fn period_and_validation() {
        let mut g = sample_gait();
        assert!((g.period() - 2.0 * PI / 7.0).abs() < 1e-15);
        g.omega = -7.0;
        assert!((g.period() - 2.0 * PI / 7.0).abs() < 1e-15);
        assert!(g.validate().is_ok());
        g.omega = 0.0;
        assert!(g.validate().unwrap_err().to_string().contains("omega"));
        let mut g = sample_gait();
        g.amplitude[2] = f64::NAN;
        assert!(
            g.validate()
                .unwrap_err()
                .to_string()
                .contains("amplitude[2]")
        );
        let mut g = sample_gait();
        g.phase[4] = f64::INFINITY;
        assert!(g.validate().unwrap_err().to_string().contains("phase[4]"));
    }

    #[test]
    fn larva_default_shape_of_parameters() {
        let g = GaitParams::larva_default();
        assert!(g.validate().is_ok());
        assert!((g.period() - 0.2).abs() < 1e-15);
        let c = LARVA_AMPLITUDE;
        for &s in &[0.0, 0.3, 0.6, 1.0] {
            assert!((g.amplitude_at(s) - c * s * s * (3.0 - 2.0 * s)).abs() < 1e-15);
            assert!((g.phase_at(s) - LARVA_WAVENUMBER * s).abs() < 1e-15);
        }
        // Constant phase moves toward the tail (s grows with t): the bending wave runs head to tail.
        let ds_dt = -g.omega / g.phase[1];
        assert!(ds_dt > 0.0);
        // Peak total curvature: sum_j theta0(s_j) sin(omega t + k s_j) peaks at the modulus of the phasor
        // sum |sum_j theta0(s_j) e^{i k s_j}|; the documented value is 3.40 rad for the 11 default joints.
        let joints: Vec<f64> = (1..12).map(|j| j as f64 / 12.0).collect();
        let (re, im) = joints.iter().fold((0.0, 0.0), |(re, im), &s| {
            let (sin, cos) = (LARVA_WAVENUMBER * s).sin_cos();
            (re + g.amplitude_at(s) * cos, im + g.amplitude_at(s) * sin)
        });
        let peak = f64::hypot(re, im);
        assert!((peak - 3.40).abs() < 0.005, "peak total curvature {peak}");
        let sampled = (0..10_000)
            .map(|k| {
                joints
                    .iter()
                    .map(|&s| g.theta(s, g.period() * k as f64 / 10_000.0))
                    .sum::<f64>()
            })
            .fold(0.0, f64::max);
        assert!(sampled <= peak + 1e-12 && sampled > peak - 1e-6);
    }

    #[test]
    fn trait_matches_methods() {
        let g = sample_gait();
        let joints = [0.2, 0.5, 0.8];
        let (mut a, mut r) = ([0.0; 3], [0.0; 3]);
        g.joint_angles(0.37, &joints, &mut a, &mut r);
        for k in 0..3 {
            assert!((a[k] - g.theta(joints[k], 0.37)).abs() < 1e-15);
            assert!((r[k] - g.theta_rate(joints[k], 0.37)).abs() < 1e-13);
        }
        assert_eq!(Gait::period(&g), g.period());
    }

    #[test]
    fn json_round_trip_rejects_unknown_fields() {
        let g = sample_gait();
        let text = serde_json::to_string(&g).unwrap();
        let back: GaitParams = serde_json::from_str(&text).unwrap();
        assert_eq!(back, g);
        let bad = r#"{"amplitude":[0,0,0,0,0,0],"phase":[0,0,0,0,0],"omega":1,"extra":2}"#;
        assert!(serde_json::from_str::<GaitParams>(bad).is_err());
    }

    const JOINTS: [f64; 3] = [0.25, 0.5, 0.75];

    fn eval(g: &ControlledGait, t: f64) -> ([f64; 3], [f64; 3]) {
        let (mut a, mut r) = ([0.0; 3], [0.0; 3]);
        g.joint_angles(t, &JOINTS, &mut a, &mut r);
        (a, r)
    }

    #[test]
    fn controlled_equals_baseline_without_residuals() {
        let base = sample_gait();
        let mut g = ControlledGait::new(base.clone(), 3, 0.01).unwrap();
        for &t in &[0.0, 0.013, 0.5] {
            let (a, r) = eval(&g, t);
            for k in 0..3 {
                assert_eq!(a[k], base.theta(JOINTS[k], t));
                assert!((r[k] - base.theta_rate(JOINTS[k], t)).abs() < 1e-13);
            }
        }
        for k in 0..4 {
            g.push_residual(k as f64 * 0.01, &[0.0; 3]).unwrap();
        }
        let (a, _) = eval(&g, 0.025);
        assert_eq!(a[1], base.theta(JOINTS[1], 0.025));
    }

    #[test]
    fn controlled_reaches_residual_and_is_c1() {
        let base = sample_gait();
        let dt = 0.01;
        let mut g = ControlledGait::new(base.clone(), 3, dt).unwrap();
        let residuals = [[0.1, -0.2, 0.05], [-0.3, 0.0, 0.2], [0.4, 0.1, -0.1]];
        for (k, res) in residuals.iter().enumerate() {
            g.push_residual(k as f64 * dt, res).unwrap();
        }
        // The last push ramps over [0.02, 0.03]; at its end the residual is reached exactly.
        let (a, r) = eval(&g, 0.03);
        for k in 0..3 {
            assert!((a[k] - base.theta(JOINTS[k], 0.03) - residuals[2][k]).abs() < 1e-14);
            assert!((r[k] - base.theta_rate(JOINTS[k], 0.03)).abs() < 1e-12);
        }

        // Replay the pushes as a controller would, checking continuity at each boundary from both sides and
        // that the rate is the derivative of the angle inside each interval.
        let mut g = ControlledGait::new(base.clone(), 3, dt).unwrap();
        let eps = 1e-9;
        for (k, res) in residuals.iter().enumerate() {
            let t = k as f64 * dt;
            let before = eval(&g, t - eps);
            g.push_residual(t, res).unwrap();
            let after = eval(&g, t + eps);
            for j in 0..3 {
                // Over 2 eps the angle may move by 2 eps max|rate| ~ 1e-7 and the rate by
                // 2 eps max|d rate/dt| ~ 2e-9 * (6 * 0.7 / dt^2) ~ 1e-4; a missing blend would jump the rate by
                // ~1.5 * 0.7 / dt ~ 100.
                assert!(
                    (before.0[j] - after.0[j]).abs() < 1e-6,
                    "angle jump at step {k}"
                );
                assert!(
                    (before.1[j] - after.1[j]).abs() < 1e-3,
                    "rate jump at step {k}"
                );
            }
            let h = 1e-6;
            let tm = t + 0.37 * dt;
            let (ap, _) = eval(&g, tm + h);
            let (am, _) = eval(&g, tm - h);
            let (_, rm) = eval(&g, tm);
            for j in 0..3 {
                assert!((rm[j] - (ap[j] - am[j]) / (2.0 * h)).abs() < 1e-5);
            }
        }
        // Value at the interval midpoint is the smoothstep midpoint of the previous and new residual.
        let mut v = [0.0; 3];
        let mut d = [0.0; 3];
        g.residual(0.025, &mut v, &mut d);
        for j in 0..3 {
            assert!((v[j] - 0.5 * (residuals[1][j] + residuals[2][j])).abs() < 1e-14);
        }
    }

    #[test]
    fn controlled_push_mid_ramp_stays_c1() {
        let mut g = ControlledGait::new(sample_gait(), 3, 0.01).unwrap();
        g.push_residual(0.0, &[0.3, -0.3, 0.1]).unwrap();
        let t = 0.004;
        let before = eval(&g, t);
        g.push_residual(t, &[-0.2, 0.2, 0.0]).unwrap();
        let after = eval(&g, t);
        for j in 0..3 {
            assert!((before.0[j] - after.0[j]).abs() < 1e-15);
            assert!((before.1[j] - after.1[j]).abs() < 1e-12);
        }
    }

    #[test]
    fn controlled_rejects_bad_input() {
        assert!(
            ControlledGait::new(sample_gait(), 3, 0.0)
                .unwrap_err()
                .to_string()
                .contains("control_interval")
        );
        let mut g = ControlledGait::new(sample_gait(), 3, 0.01).unwrap();
        let e = g.push_residual(0.0, &[0.0; 2]).unwrap_err();
        assert_eq!(
            e,
            SwimmerError::Length {
                field: "residual".into(),
                expected: 3,
                got: 2
            }
        );
        assert!(
            g.push_residual(0.0, &[0.0, f64::NAN, 0.0])
                .unwrap_err()
                .to_string()
                .contains("residual[1]")
        );
        g.push_residual(0.5, &[0.0; 3]).unwrap();
        assert!(
            g.push_residual(0.4, &[0.0; 3])
                .unwrap_err()
                .to_string()
                .contains("t_start")
        );
        g.clear_residuals();
        assert!(g.push_residual(0.4, &[0.0; 3]).is_ok());
    }
    #[test]
    fn scheduled_gait_blends_parameters_smoothly_and_ends_in_the_family() {
        let start = GaitParams::larva_default();
        let mut next = start.clone();
        next.amplitude[0] *= 1.1;
        next.phase[1] -= 0.3;
        let mut gait = ScheduledGait::new(start.clone(), 0.02).unwrap();
        let joints: Vec<f64> = (1..=11).map(|j| j as f64 / 12.0).collect();
        let (mut a, mut r) = (vec![0.0; 11], vec![0.0; 11]);
        gait.switch(0.2, next.clone()).unwrap();
        // Before the switch the start gait, after the blend exactly the new one.
        for (t, want) in [(0.19, &start), (0.2201, &next), (0.5, &next)] {
            gait.joint_angles(t, &joints, &mut a, &mut r);
            for (j, &s) in joints.iter().enumerate() {
                assert!((a[j] - want.theta(s, t)).abs() < 1e-14);
                assert!((r[j] - want.theta_rate(s, t)).abs() < 1e-12);
            }
        }
        // Inside the blend the rate is the time derivative of the angle (central differences).
        let h = 1e-7;
        let (mut ap, mut am) = (vec![0.0; 11], vec![0.0; 11]);
        for t in [0.203, 0.21, 0.217] {
            gait.joint_angles(t, &joints, &mut a, &mut r);
            gait.joint_angles(t + h, &joints, &mut ap, &mut [0.0; 11]);
            gait.joint_angles(t - h, &joints, &mut am, &mut [0.0; 11]);
            for j in 0..11 {
                let fd = (ap[j] - am[j]) / (2.0 * h);
                assert!(
                    (fd - r[j]).abs() < 1e-5 * r[j].abs().max(1.0),
                    "{fd} vs {}",
                    r[j]
                );
            }
        }
        let mut other_omega = next.clone();
        other_omega.omega *= 1.1;
        assert!(
            gait.switch(0.3, other_omega)
                .unwrap_err()
                .to_string()
                .contains("omega")
        );
        assert!(
            gait.switch(0.1, next)
                .unwrap_err()
                .to_string()
                .contains("t_start")
        );
    }
}
