//! Geometry and mass parameters of the 2D larva body: length, segmentation, density and width profile.

use crate::{Result, SwimmerError};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// Largest supported number of midline segments; the kinematics keeps per-segment state on the stack.
pub const MAX_SEGMENTS: usize = 64;

/// Geometry and mass of the 2D larva body. Default = the project's larva.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct BodyConfig {
    /// Body length L (m). Default 7e-3 (final-instar Culex/Aedes larva, 6-13 mm).
    pub length: f64,
    /// Number of rigid midline segments; joints sit between them (segments - 1 joints). Default 12
    /// (head, thorax, 9 abdominal segments, terminal segment with siphon and anal paddle).
    pub segments: usize,
    /// Body density (kg/m^3); the 2D body has unit depth. Default 1000 (neutrally buoyant, ~water).
    pub density: f64,
    /// Full body width along the body.
    pub width: WidthProfile,
}

impl Default for BodyConfig {
    fn default() -> Self {
        Self {
            length: 7e-3,
            segments: 12,
            density: 1000.0,
            width: WidthProfile::default(),
        }
    }
}

/// Full body width as a function of normalised arc length, relative to the body length.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct WidthProfile {
    /// Knots (s, w/L): normalised arc length from head (0) to tail (1) and full width relative to L;
    /// s strictly increasing from 0 to 1; interpolated smoothly (C1, cosine blend between knots).
    pub knots: Vec<[f64; 2]>,
}

impl Default for WidthProfile {
    /// The larva, full widths relative to L at anatomical landmarks:
    ///
    /// | s     | w/L   | feature                                                              |
    /// |-------|-------|----------------------------------------------------------------------|
    /// | 0     | 0.12  | front of the head; the outline's head cap (radius 0.06 L) rounds it   |
    /// | 0.05  | 0.17  | head capsule, widest                                                 |
    /// | 0.10  | 0.13  | neck                                                                 |
    /// | 0.18  | 0.22  | thorax, the widest part of the body                                  |
    /// | 0.28  | 0.17  | first abdominal segment                                              |
    /// | 0.88  | 0.06  | eighth abdominal segment: the abdomen tapers smoothly                 |
    /// | 0.93  | 0.05  | siphon                                                               |
    /// | 0.985 | 0.10  | anal paddle (bristle fan), flared                                    |
    /// | 1     | 0.10  | tail tip; the tail cap (radius 0.05 L) closes the paddle             |
    ///
    /// The proportions follow the usual description of culicine larvae (large head, thorax wider than the
    /// head, tapering nine-segment abdomen, siphon and a fan that acts as a solid paddle); in 2D the siphon,
    /// which really points dorsally, lies along the midline. The landmarks are spread so that the outline's
    /// sharpest bend (head, neck, paddle) keeps a radius of curvature of about 0.02 L, a few cells of a fluid
    /// grid with 64-128 cells per body length, rather than a notch no solver resolves.
    fn default() -> Self {
        Self {
            knots: vec![
                [0.0, 0.12],
                [0.05, 0.17],
                [0.10, 0.13],
                [0.18, 0.22],
                [0.28, 0.17],
                [0.88, 0.06],
                [0.93, 0.05],
                [0.985, 0.10],
                [1.0, 0.10],
            ],
        }
    }
}

impl WidthProfile {
    /// Index i of the knot interval [s_i, s_{i+1}] holding s (clamped to the profile) and the blend fraction.
    fn interval(&self, s: f64) -> (usize, f64) {
        let n = self.knots.len();
        let i = self.knots.partition_point(|k| k[0] <= s).clamp(1, n - 1) - 1;
        let (a, b) = (self.knots[i][0], self.knots[i + 1][0]);
        (i, ((s - a) / (b - a)).clamp(0.0, 1.0))
    }

    /// Full width relative to L at normalised arc length s (clamped to [0, 1]): a cosine blend
    /// `w_i + (w_{i+1} - w_i) (1 - cos(pi u)) / 2` between neighbouring knots, so it passes through every
    /// knot with zero slope there. A profile with fewer than two knots gives its single width, or NaN if empty.
    pub fn width(&self, s: f64) -> f64 {
        match self.knots.len() {
            0 => f64::NAN,
            1 => self.knots[0][1],
            _ => {
                let (i, u) = self.interval(s);
                let (wa, wb) = (self.knots[i][1], self.knots[i + 1][1]);
                wa + (wb - wa) * 0.5 * (1.0 - (PI * u).cos())
            }
        }
    }

    /// d(w/L)/ds, the slope of [`WidthProfile::width`] (zero outside [0, 1] and at the knots).
    pub fn slope(&self, s: f64) -> f64 {
        if self.knots.len() < 2 || !(0.0..=1.0).contains(&s) {
            return 0.0;
        }
        let (i, u) = self.interval(s);
        let ([sa, wa], [sb, wb]) = (self.knots[i], self.knots[i + 1]);
        (wb - wa) * 0.5 * PI * (PI * u).sin() / (sb - sa)
    }

    /// Checks the knots; `field` is the path of the profile in error messages (e.g. `width`).
    fn check(&self, field: &str) -> Result<()> {
        let n = self.knots.len();
        if n < 2 {
            return Err(SwimmerError::invalid(
                format!("{field}.knots"),
                format!("{n} knots"),
                "need at least 2 knots",
            ));
        }
        for (i, &[s, w]) in self.knots.iter().enumerate() {
            let name = format!("{field}.knots[{i}]");
            if !s.is_finite() || !w.is_finite() {
                return Err(SwimmerError::invalid(
                    name,
                    format!("[{s}, {w}]"),
                    "must be finite",
                ));
            }
            if w <= 0.0 {
                return Err(SwimmerError::invalid(
                    name,
                    format!("[{s}, {w}]"),
                    "width must be > 0",
                ));
            }
            if i == 0 && s != 0.0 {
                return Err(SwimmerError::invalid(
                    name,
                    format!("[{s}, {w}]"),
                    "first knot must be at s = 0",
                ));
            }
            if i == n - 1 && s != 1.0 {
                return Err(SwimmerError::invalid(
                    name,
                    format!("[{s}, {w}]"),
                    "last knot must be at s = 1",
                ));
            }
            if i > 0 && s <= self.knots[i - 1][0] {
                return Err(SwimmerError::invalid(
                    name,
                    format!("[{s}, {w}]"),
                    "s must be strictly increasing",
                ));
            }
        }
        Ok(())
    }
}

impl BodyConfig {
    /// Checks every field: length finite and > 0, segments in 2..=64, density finite and > 0, at least two
    /// width knots from s = 0 to s = 1, strictly increasing, with finite positive widths. Errors name the field
    /// (`length`, `segments`, `density`, `width.knots[3]`).
    pub fn validate(&self) -> Result<()> {
        if !self.length.is_finite() || self.length <= 0.0 {
            return Err(SwimmerError::invalid(
                "length",
                self.length,
                "must be finite and > 0 (m)",
            ));
        }
        if !(2..=MAX_SEGMENTS).contains(&self.segments) {
            return Err(SwimmerError::invalid(
                "segments",
                self.segments,
                format!("must be in 2..={MAX_SEGMENTS}"),
            ));
        }
        if !self.density.is_finite() || self.density <= 0.0 {
            return Err(SwimmerError::invalid(
                "density",
                self.density,
                "must be finite and > 0 (kg/m^3)",
            ));
        }
        self.width.check("width")
    }

    /// Normalised arc-length positions of the joints, s_j = j / segments for j = 1..segments-1 (head to tail).
    pub fn joint_positions(&self) -> Vec<f64> {
        (1..self.segments)
            .map(|j| j as f64 / self.segments as f64)
            .collect()
    }

    /// Length of one rigid segment, L / segments (m).
    pub fn segment_length(&self) -> f64 {
        self.length / self.segments as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn width_passes_through_knots_with_zero_slope() {
        let p = WidthProfile::default();
        for &[s, w] in &p.knots {
            assert!((p.width(s) - w).abs() < 1e-15, "knot at s = {s}");
            assert!(p.slope(s).abs() < 1e-12, "slope at knot s = {s}");
        }
    }

    #[test]
    fn width_is_cosine_blend_and_slope_is_its_derivative() {
        let p = WidthProfile {
            knots: vec![[0.0, 0.1], [0.5, 0.3], [1.0, 0.2]],
        };
        // Midpoint of a cosine blend is the mean of the knot widths; quarter point is (1 - cos(pi/4)) / 2.
        assert!((p.width(0.25) - 0.2).abs() < 1e-15);
        assert!((p.width(0.125) - (0.1 + 0.2 * 0.5 * (1.0 - (PI / 4.0).cos()))).abs() < 1e-15);
        assert!((p.width(0.75) - 0.25).abs() < 1e-15);
        // Outside [0, 1] the end widths hold.
        assert_eq!(p.width(-1.0), 0.1);
        assert_eq!(p.width(2.0), 0.2);
        let h = 1e-6;
        for &s in &[0.1, 0.3, 0.49, 0.6, 0.9] {
            let fd = (p.width(s + h) - p.width(s - h)) / (2.0 * h);
            assert!((p.slope(s) - fd).abs() < 1e-8, "slope at {s}");
        }
    }

    #[test]
    fn default_larva_proportions() {
        let p = WidthProfile::default();
        let (mut widest, mut at) = (0.0, 0.0);
        for k in 0..=1000 {
            let s = k as f64 / 1000.0;
            if p.width(s) > widest {
                (widest, at) = (p.width(s), s);
            }
        }
        assert!(
            (widest - 0.22).abs() < 1e-12 && (at - 0.18).abs() < 1e-3,
            "the thorax is the widest part"
        );
        assert!(
            (p.width(0.05) - 0.17).abs() < 1e-15 && p.width(0.10) < p.width(0.05),
            "head, then neck"
        );
        assert!(
            p.width(0.93) < p.width(1.0),
            "the paddle flares beyond the siphon"
        );
        let body = BodyConfig::default();
        assert!(body.validate().is_ok());
        assert_eq!(body.segments, 12);
    }

    #[test]
    fn joint_positions_are_segment_boundaries() {
        let body = BodyConfig {
            segments: 4,
            ..BodyConfig::default()
        };
        assert_eq!(body.joint_positions(), vec![0.25, 0.5, 0.75]);
        assert!((body.segment_length() - 7e-3 / 4.0).abs() < 1e-18);
    }

    #[test]
    fn validation_names_fields() {
        let msg = |b: BodyConfig| b.validate().unwrap_err().to_string();
        assert!(
            msg(BodyConfig {
                length: 0.0,
                ..Default::default()
            })
            .contains("length")
        );
        assert!(
            msg(BodyConfig {
                length: f64::NAN,
                ..Default::default()
            })
            .contains("length")
        );
        assert!(
            msg(BodyConfig {
                segments: 1,
                ..Default::default()
            })
            .contains("segments = 1")
        );
        assert!(
            msg(BodyConfig {
                segments: 65,
                ..Default::default()
            })
            .contains("segments = 65")
        );
        assert!(
            msg(BodyConfig {
                density: -1.0,
                ..Default::default()
            })
            .contains("density")
        );
        let with_knots = |knots: Vec<[f64; 2]>| BodyConfig {
            width: WidthProfile { knots },
            ..Default::default()
        };
        assert!(msg(with_knots(vec![[0.0, 0.1]])).contains("width.knots"));
        assert!(msg(with_knots(vec![[0.1, 0.1], [1.0, 0.1]])).contains("width.knots[0]"));
        assert!(msg(with_knots(vec![[0.0, 0.1], [0.9, 0.1]])).contains("width.knots[1]"));
        let m = msg(with_knots(vec![
            [0.0, 0.1],
            [0.5, 0.1],
            [0.5, 0.1],
            [1.0, 0.1],
        ]));
        assert!(m.contains("width.knots[2]") && m.contains("increasing"));
        let m = msg(with_knots(vec![
            [0.0, 0.1],
            [0.3, 0.1],
            [0.6, 0.1],
            [0.8, 0.0],
            [1.0, 0.1],
        ]));
        assert!(m.contains("width.knots[3]") && m.contains("> 0"));
    }

    #[test]
    fn json_defaults_and_unknown_fields() {
        let b: BodyConfig = serde_json::from_str(r#"{"length": 0.01}"#).unwrap();
        assert_eq!(
            b,
            BodyConfig {
                length: 0.01,
                ..BodyConfig::default()
            }
        );
        assert!(serde_json::from_str::<BodyConfig>(r#"{"lenght": 0.01}"#).is_err());
    }
}
