//! Force coefficients of a body's sampled history: mean, peak and amplitude of drag and lift, the lift's
//! dominant frequency (shedding) and Strouhal number, and a free body's terminal velocity and Reynolds
//! numbers, over a stated window after a stated transient.

use serde::Serialize;
use std::f64::consts::TAU;

/// The scales coefficients are made with (SI).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CoefficientScales {
    /// Fluid density (kg/m^3).
    pub density: f64,
    /// Reference velocity (m/s).
    pub velocity: f64,
    /// Reference length of the body (m).
    pub length: f64,
    /// Kinematic viscosity (m^2/s).
    pub viscosity: f64,
}

impl CoefficientScales {
    /// The reference time: reference length over reference velocity (s).
    pub fn reference_time(&self) -> f64 {
        self.length / self.velocity
    }
}

/// The samples the coefficients are taken over: time in [start, end] (s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct CoefficientWindow {
    /// First time (s): the transient before it is skipped.
    pub start: f64,
    /// Last time (s); `None` for the end of the record.
    pub end: Option<f64>,
}

/// The dominant frequency of a signal and the amplitude of its sinusoid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SpectralPeak {
    /// Frequency (Hz), refined between the spectrum's bins by a parabola through the log magnitudes.
    pub frequency: f64,
    /// Amplitude of the sinusoid at that frequency.
    pub amplitude: f64,
}

/// A body's coefficients over a window.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ForceCoefficients {
    /// Samples in the window.
    pub samples: usize,
    /// The window's first and last sample times (s).
    pub window: [f64; 2],
    /// Mean drag coefficient 2 F_d / (rho U^2 L), F_d the force along the drag direction.
    pub mean_drag: f64,
    /// Largest drag coefficient.
    pub max_drag: f64,
    /// Smallest drag coefficient.
    pub min_drag: f64,
    /// Half the drag coefficient's peak-to-peak swing.
    pub drag_amplitude: f64,
    /// Mean lift coefficient (force normal to the drag direction, 90 degrees anticlockwise of it).
    pub mean_lift: f64,
    /// Largest lift coefficient.
    pub max_lift: f64,
    /// Smallest lift coefficient.
    pub min_lift: f64,
    /// Half the lift coefficient's peak-to-peak swing.
    pub lift_amplitude: f64,
    /// The lift's spectral peak (None when the window holds under two periods of any oscillation).
    pub lift_peak: Option<SpectralPeak>,
    /// Strouhal number f L / U of the lift's peak frequency.
    pub strouhal: Option<f64>,
    /// Mean velocity of the body over the window (m/s): a free body's terminal velocity once steady.
    pub mean_velocity: [f64; 2],
    /// Reynolds number |mean velocity| L / nu.
    pub mean_reynolds: f64,
    /// Largest |velocity| L / nu in the window.
    pub max_reynolds: f64,
}

/// The coefficients of one body's samples (`times` in s, `forces` in N per unit depth, `velocities` in m/s),
/// with drag along `drag_direction`.
pub fn force_coefficients(
    times: &[f64],
    forces: &[[f64; 2]],
    velocities: &[[f64; 2]],
    drag_direction: [f64; 2],
    scales: &CoefficientScales,
    window: &CoefficientWindow,
) -> Result<ForceCoefficients, String> {
    if times.len() != forces.len() || times.len() != velocities.len() {
        return Err("times, forces and velocities differ in length".into());
    }
    let norm = drag_direction[0].hypot(drag_direction[1]);
    if !(norm.is_finite() && norm > 0.0) {
        return Err(format!(
            "the drag direction {drag_direction:?} has no length"
        ));
    }
    let d = [drag_direction[0] / norm, drag_direction[1] / norm];
    let end = window.end.unwrap_or(f64::INFINITY);
    let inside: Vec<usize> = (0..times.len())
        .filter(|&k| times[k] >= window.start && times[k] <= end)
        .collect();
    if inside.len() < 2 {
        return Err(format!(
            "{} of {} samples lie in the window from {} s to {}: too few (shorten the transient)",
            inside.len(),
            times.len(),
            window.start,
            window
                .end
                .map_or("the end".to_string(), |e| format!("{e} s"))
        ));
    }
    let coefficient = 2.0 / (scales.density * scales.velocity * scales.velocity * scales.length);
    let drag: Vec<f64> = inside
        .iter()
        .map(|&k| coefficient * (forces[k][0] * d[0] + forces[k][1] * d[1]))
        .collect();
    let lift: Vec<f64> = inside
        .iter()
        .map(|&k| coefficient * (forces[k][1] * d[0] - forces[k][0] * d[1]))
        .collect();
    let stats = |v: &[f64]| {
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let min = v.iter().copied().fold(f64::INFINITY, f64::min);
        (mean, max, min)
    };
    let (mean_drag, max_drag, min_drag) = stats(&drag);
    let (mean_lift, max_lift, min_lift) = stats(&lift);
    let t: Vec<f64> = inside.iter().map(|&k| times[k]).collect();
    let spacing = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
    let lift_peak = spectral_peak(&lift, spacing);
    let n = inside.len() as f64;
    let mean_velocity = inside.iter().fold([0.0, 0.0], |acc, &k| {
        [acc[0] + velocities[k][0] / n, acc[1] + velocities[k][1] / n]
    });
    let reynolds = |v: [f64; 2]| v[0].hypot(v[1]) * scales.length / scales.viscosity;
    Ok(ForceCoefficients {
        samples: inside.len(),
        window: [t[0], t[t.len() - 1]],
        mean_drag,
        max_drag,
        min_drag,
        drag_amplitude: 0.5 * (max_drag - min_drag),
        mean_lift,
        max_lift,
        min_lift,
        lift_amplitude: 0.5 * (max_lift - min_lift),
        strouhal: lift_peak.map(|p| p.frequency * scales.length / scales.velocity),
        lift_peak,
        mean_velocity,
        mean_reynolds: reynolds(mean_velocity),
        max_reynolds: inside
            .iter()
            .map(|&k| reynolds(velocities[k]))
            .fold(0.0, f64::max),
    })
}

/// The dominant frequency of `signal` sampled every `spacing` s: the largest peak of its Hann-windowed
/// spectrum (mean removed, zero-padded eightfold) above the frequency of two periods per record, refined by a
/// parabola through the log magnitudes of the peak bin and its neighbours. `None` for a record too short or
/// a flat signal.
pub fn spectral_peak(signal: &[f64], spacing: f64) -> Option<SpectralPeak> {
    let n = signal.len();
    if n < 8 || !(spacing.is_finite() && spacing > 0.0) {
        return None;
    }
    let mean = signal.iter().sum::<f64>() / n as f64;
    let hann: Vec<f64> = (0..n)
        .map(|k| 0.5 * (1.0 - (TAU * k as f64 / (n - 1) as f64).cos()))
        .collect();
    let windowed: Vec<f64> = signal
        .iter()
        .zip(&hann)
        .map(|(x, w)| (x - mean) * w)
        .collect();
    let gain: f64 = hann.iter().sum();
    let padded = (8 * n).next_power_of_two();
    let magnitude = |m: f64| {
        let omega = TAU * m / padded as f64;
        let (re, im) = windowed
            .iter()
            .enumerate()
            .fold((0.0, 0.0), |(re, im), (k, x)| {
                let (s, c) = (omega * k as f64).sin_cos();
                (re + x * c, im - x * s)
            });
        re.hypot(im)
    };
    // Below two periods per record the Hann window's main lobe reaches zero frequency.
    let lowest = (2 * padded).div_ceil(n).max(1);
    let spectrum: Vec<f64> = (0..=padded / 2).map(|m| magnitude(m as f64)).collect();
    let (peak, &top) = spectrum
        .iter()
        .enumerate()
        .skip(lowest)
        .take(padded / 2 - lowest)
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    if top.is_nan() || top <= 0.0 || peak + 1 >= spectrum.len() {
        return None;
    }
    let (a, b, c) = (
        spectrum[peak - 1].max(1e-300).ln(),
        top.ln(),
        spectrum[peak + 1].max(1e-300).ln(),
    );
    let curvature = a - 2.0 * b + c;
    let offset = if curvature < 0.0 {
        (0.5 * (a - c) / curvature).clamp(-0.5, 0.5)
    } else {
        0.0
    };
    let refined = peak as f64 + offset;
    Some(SpectralPeak {
        frequency: refined / (padded as f64 * spacing),
        amplitude: 2.0 * magnitude(refined) / gain,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A synthetic record of known content: a lift of amplitude 0.8 at 3.1 Hz plus its harmonic at 6.2 Hz
    /// (amplitude 0.1), a drag of 3.2 +- 0.05 at twice the lift frequency, and an impulsive-start spike
    /// (+-400 in the first 0.1 s) that the transient skips. Found: the frequency to 0.05%, the amplitude to 1%,
    /// the means and extremes to their sampling error.
    #[test]
    fn coefficients_of_a_synthetic_shedding_record() {
        let scales = CoefficientScales {
            density: 1.0,
            velocity: 1.0,
            length: 0.1,
            viscosity: 1e-3,
        };
        // F = C rho U^2 L / 2.
        let to_force = 0.5 * scales.density * scales.velocity.powi(2) * scales.length;
        let (f, dt) = (3.1, 0.004);
        let times: Vec<f64> = (1..=3000).map(|k| k as f64 * dt).collect();
        let forces: Vec<[f64; 2]> = times
            .iter()
            .map(|&t| {
                let spike = if t < 0.1 {
                    400.0 * (TAU * 50.0 * t).sin()
                } else {
                    0.0
                };
                let lift = 0.8 * (TAU * f * t + 0.3).sin() + 0.1 * (TAU * 2.0 * f * t).sin();
                let drag = 3.2 + 0.05 * (TAU * 2.0 * f * t).cos() + spike;
                [drag * to_force, lift * to_force]
            })
            .collect();
        let velocities = vec![[0.0, 0.0]; times.len()];
        let window = CoefficientWindow {
            start: 1.0,
            end: None,
        };
        let c =
            force_coefficients(&times, &forces, &velocities, [1.0, 0.0], &scales, &window).unwrap();
        assert_eq!(c.samples, 2751);
        let peak = c.lift_peak.unwrap();
        assert!(
            (peak.frequency / f - 1.0).abs() < 5e-4,
            "{}",
            peak.frequency
        );
        assert!(
            (peak.amplitude / 0.8 - 1.0).abs() < 0.01,
            "{}",
            peak.amplitude
        );
        assert!((c.strouhal.unwrap() - f * 0.1).abs() < 2e-4);
        assert!((c.mean_drag - 3.2).abs() < 1e-3, "{}", c.mean_drag);
        assert!((c.max_drag - 3.25).abs() < 1e-3, "{}", c.max_drag);
        assert!((c.drag_amplitude - 0.05).abs() < 1e-3);
        assert!(c.mean_lift.abs() < 5e-3, "{}", c.mean_lift);
        // The harmonic lifts the peak: max over a period of 0.8 sin(x + 0.3) + 0.1 sin(2x).
        let exact = (0..100_000)
            .map(|k| {
                let x = TAU * k as f64 / 100_000.0;
                0.8 * (x + 0.3).sin() + 0.1 * (2.0 * x).sin()
            })
            .fold(f64::MIN, f64::max);
        assert!(
            (c.max_lift - exact).abs() < 2e-3,
            "{} vs {exact}",
            c.max_lift
        );
        // Rotating the drag direction by 90 degrees swaps the roles: lift becomes minus the old drag.
        let turned =
            force_coefficients(&times, &forces, &velocities, [0.0, 1.0], &scales, &window).unwrap();
        assert!((turned.mean_lift + c.mean_drag).abs() < 1e-12);
    }

    #[test]
    fn terminal_velocity_and_reynolds_of_a_settling_record() {
        let scales = CoefficientScales {
            density: 1000.0,
            velocity: 0.01,
            length: 0.0025,
            viscosity: 1e-6,
        };
        let times: Vec<f64> = (1..=200).map(|k| k as f64 * 0.01).collect();
        // Accelerates to 7 mm/s downwards with a time constant of 0.1 s.
        let velocities: Vec<[f64; 2]> = times
            .iter()
            .map(|t| [0.0, -0.007 * (1.0 - (-t / 0.1).exp())])
            .collect();
        let forces = vec![[0.0, 0.0]; times.len()];
        let window = CoefficientWindow {
            start: 1.5,
            end: None,
        };
        let c =
            force_coefficients(&times, &forces, &velocities, [0.0, 1.0], &scales, &window).unwrap();
        assert!((c.mean_velocity[1] + 0.007).abs() < 1e-8);
        assert!((c.mean_reynolds - 17.5).abs() < 1e-3, "{}", c.mean_reynolds);
        assert!((c.max_reynolds - 17.5).abs() < 1e-3);
        assert!(c.lift_peak.is_none(), "a flat signal has no peak");
        let Err(e) = force_coefficients(
            &times,
            &forces,
            &velocities,
            [0.0, 1.0],
            &scales,
            &CoefficientWindow {
                start: 5.0,
                end: None,
            },
        ) else {
            panic!("an empty window is refused");
        };
        assert!(e.contains("0 of 200 samples"), "{e}");
    }
}
