//! The crate's error type: every way a body, a gait or a controller input can be rejected.

use thiserror::Error;

/// Why a body configuration, gait or controller input was rejected. Every message names the offending field
/// (or time and outline edges) and value.
#[derive(Clone, Debug, PartialEq, Error)]
pub enum SwimmerError {
    /// A configuration value is out of range or not finite.
    #[error("invalid {field} = {value}: {reason}")]
    Invalid {
        /// Path of the offending field, e.g. `omega`, `amplitude[2]`, `width.knots[3]`.
        field: String,
        /// The offending value as printed.
        value: String,
        /// What the value must satisfy.
        reason: String,
    },
    /// A slice argument has the wrong number of entries.
    #[error("{field} has {got} entries, expected {expected}")]
    Length {
        /// Name of the argument, e.g. `residual`.
        field: String,
        /// Required number of entries.
        expected: usize,
        /// Number of entries given.
        got: usize,
    },
    /// The body outline crosses itself: the gait bends the body through itself.
    #[error("outline self-intersects at t = {time} s: edges {first} and {second} cross")]
    SelfIntersection {
        /// Gait time of the offending instant (s).
        time: f64,
        /// Index of the first crossing edge (edge i joins outline points i and i + 1).
        first: usize,
        /// Index of the second crossing edge.
        second: usize,
    },
    /// A gait produced a NaN or infinite joint angle or rate.
    #[error("joint {joint} (s = {s}) has non-finite {quantity} {value} at t = {time} s")]
    NonFinite {
        /// Gait time of the offending instant (s).
        time: f64,
        /// Joint index (0 = the joint nearest the head).
        joint: usize,
        /// Normalised arc-length position of the joint.
        s: f64,
        /// `"angle"` (rad) or `"rate"` (rad/s).
        quantity: &'static str,
        /// The offending value.
        value: f64,
    },
}

impl SwimmerError {
    /// Shorthand for [`SwimmerError::Invalid`].
    pub(crate) fn invalid(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        Self::Invalid {
            field: field.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_name_field_and_value() {
        let e = SwimmerError::invalid("width.knots[3]", -0.5, "width must be > 0");
        assert_eq!(
            e.to_string(),
            "invalid width.knots[3] = -0.5: width must be > 0"
        );
        let e = SwimmerError::Length {
            field: "residual".into(),
            expected: 11,
            got: 3,
        };
        assert_eq!(e.to_string(), "residual has 3 entries, expected 11");
        let e = SwimmerError::SelfIntersection {
            time: 0.05,
            first: 10,
            second: 200,
        };
        assert!(e.to_string().contains("t = 0.05 s") && e.to_string().contains("edges 10 and 200"));
    }
}
