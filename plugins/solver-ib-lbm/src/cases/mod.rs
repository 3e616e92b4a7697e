//! Runs the IB-LBM's validation cases (the "Validation ladder" of `shared/notes/physics.md`) and compares each
//! with its reference value: that is this module's one job.
//!
//! - [`taylor_green`], [`taylor_green_convergence`]: decaying Taylor-Green vortex in a periodic box, L2
//!   velocity error against the analytic decay under diffusive scaling, and the observed order.
//! - [`poiseuille`], [`poiseuille_suite`]: body-force-driven channel between halfway bounce-back walls,
//!   against the parabola (TRT with magic 3/16 is exact; BGK has a tau-dependent wall slip).
//! - [`dfg_2d1`]: Schaefer-Turek DFG 2D-1 (steady cylinder in a channel, Re = 20) with a fixed immersed-boundary
//!   cylinder: drag and lift coefficients and the pressure drop against the 1996 reference values.
//! - [`towed_cylinder`]: the Galilean check, a cylinder towed through fluid at rest against fluid streaming
//!   past a fixed cylinder in the same periodic box.
//!
//! Each case is a module of its own (`taylor_green_vortex`, `poiseuille_channel`, `dfg_benchmark`,
//! `galilean_check`); the pipeline step is `validation_step`. Every result turns into [`ValidationRow`]s (measured value, reference, relative error, acceptance
//! interval). The `analysis/lbm-validation` plugin ([`LbmValidation`]) runs one case from a pipeline,
//! writes a Markdown report and appends the rows to the lake table `validation`.

use crate::flow::FlowError;
use crate::ib::IbConfig;
use crate::lattice::{Edge, Edges, Lattice, LatticeError, Rates, Storage};
use crate::scene::{
    CylinderBody, DomainConfig, EdgeConfig, InitialFlow, InletConfig, InletProfile,
    ReferenceScales, SceneBody, SceneConfig, SceneEdges, SceneFluid, SceneSampling, SceneTime,
    SceneUnits, build_scene,
};
use crate::solver::{CollisionConfig, CollisionModel, ObstacleMotion};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;
use wriggler_lake::arrow::datatypes::SchemaRef;
use wriggler_lake::arrow::record_batch::RecordBatch;
use wriggler_lake::{BatchBuilder, Lake};
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, SlotSpec,
    StepContext, StepError, register_plugin,
};

/// Why a validation case could not be run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CaseError {
    /// The lattice could not be built.
    #[error(transparent)]
    Lattice(#[from] LatticeError),
    /// The coupled step failed.
    #[error(transparent)]
    Flow(#[from] FlowError),
    /// The populations became NaN or infinite.
    #[error("{case}: the flow diverged after {steps} steps")]
    Diverged {
        /// Which case.
        case: &'static str,
        /// Steps taken.
        steps: u64,
    },
    /// Settings that cannot describe the case.
    #[error("{0}")]
    Invalid(String),
    /// Stopped by the caller (Ctrl-C in a pipeline).
    #[error("interrupted")]
    Interrupted,
}

/// One compared quantity: a row of the report and of the lake table `validation`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ValidationRow {
    /// `taylor-green`, `poiseuille`, `dfg-2d-1` or `towed-cylinder`.
    pub case: String,
    /// What was measured.
    pub quantity: String,
    /// Resolution: nodes per side (Taylor-Green), channel nodes (Poiseuille), cells per diameter (cylinders).
    pub resolution: u64,
    /// Measured value.
    pub value: f64,
    /// Reference value, where there is one.
    pub reference: Option<f64>,
    /// |value - reference| / |reference|, or the error norm itself for error quantities.
    pub relative_error: Option<f64>,
    /// Lower end of the acceptance interval.
    pub lower: Option<f64>,
    /// Upper end of the acceptance interval.
    pub upper: Option<f64>,
    /// Whether the value lies in [lower, upper] (None without an interval).
    pub within: Option<bool>,
}

impl ValidationRow {
    fn new(case: &str, quantity: impl Into<String>, resolution: u64, value: f64) -> Self {
        Self {
            case: case.to_string(),
            quantity: quantity.into(),
            resolution,
            value,
            reference: None,
            relative_error: None,
            lower: None,
            upper: None,
            within: None,
        }
    }

    fn against(mut self, reference: f64) -> Self {
        self.reference = Some(reference);
        self.relative_error = Some(relative(self.value, reference));
        self
    }

    fn error(mut self, relative_error: f64) -> Self {
        self.relative_error = Some(relative_error);
        self
    }

    fn interval(mut self, lower: f64, upper: f64) -> Self {
        self.lower = Some(lower);
        self.upper = Some(upper);
        self.within = Some(self.value >= lower && self.value <= upper);
        self
    }
}

fn relative(value: f64, reference: f64) -> f64 {
    (value - reference).abs() / reference.abs()
}

mod dfg_benchmark;
mod galilean_check;
mod poiseuille_channel;
mod taylor_green_vortex;
mod validation_step;

pub use dfg_benchmark::*;
pub use galilean_check::*;
pub use poiseuille_channel::*;
pub use taylor_green_vortex::*;
pub use validation_step::*;

#[cfg(test)]
mod tests {
    use super::*;

    /// Diffusive scaling (tau fixed, U proportional to 1/n, equilibrium start with the exact pressure): the L2
    /// error falls at second order. Measured: 1.42e-2, 3.69e-3, 9.09e-4 at n = 16, 32, 64 (order 1.98,
    /// pairwise 1.95 and 2.02); the finest bound 1.5e-3 leaves room for round-off and platform differences only.
    #[test]
    fn taylor_green_converges_at_second_order() {
        let c = taylor_green_convergence(&TaylorGreenSettings::default()).unwrap();
        assert!((1.8..=2.2).contains(&c.order), "order {}", c.order);
        for order in &c.pairwise_orders {
            assert!((1.8..=2.2).contains(order), "pairwise {order}");
        }
        let finest = c.runs.last().unwrap();
        assert_eq!(finest.n, 64);
        assert!(finest.l2_error < 1.5e-3, "L2 error {}", finest.l2_error);
        assert!(
            finest.decay_error < 1.5e-3,
            "decay error {}",
            finest.decay_error
        );
        let rows = c.rows();
        assert_eq!(rows.last().unwrap().within, Some(true));
    }

    /// TRT with magic 3/16 puts the bounce-back walls exactly halfway: the parabola is reproduced to round-off
    /// (measured 1e-13 to 1e-12) at every tau. BGK (Lambda = (tau - 1/2)^2) adds the uniform wall slip
    /// (16 Lambda - 3) g / (24 nu): relative errors 3.7e-3, 2.0e-3, 1.3e-3, 1.7e-2 at tau 0.6, 0.8, 1.0, 1.5 for
    /// H = 16, each within 0.5% of that prediction.
    #[test]
    fn poiseuille_trt_is_exact_and_bgk_slips_as_predicted() {
        let suite = poiseuille_suite(&PoiseuilleSettings::default()).unwrap();
        for r in &suite.trt {
            assert!(
                r.max_relative_error < 1e-10,
                "TRT tau {}: {}",
                r.tau,
                r.max_relative_error
            );
        }
        for r in &suite.bgk {
            assert!(
                r.max_relative_error > 1e-4 && r.max_relative_error < 0.05,
                "BGK tau {}: {}",
                r.tau,
                r.max_relative_error
            );
            assert!(
                relative(r.max_relative_error, r.predicted_error) < 0.02,
                "BGK tau {}: {} against the predicted slip {}",
                r.tau,
                r.max_relative_error,
                r.predicted_error
            );
        }
        assert!(suite.rows().iter().all(|row| row.within != Some(false)));
    }

    /// DFG 2D-1 at D = 10 cells (220 x 41 nodes, 11600 steps to steady, 2-4 s). The IB cylinder acts slightly
    /// larger than D, so the drag is too high and converges at about first order: measured C_D 6.304, 5.903,
    /// 5.733 at D = 10, 20, 40 (+13.0%, +5.8%, +2.8%; order 1.24 from the differences, Richardson 5.608).
    /// The 1996 interval 5.57-5.59 is NOT met at any resolution run (D <= 40), nor by the extrapolation; at
    /// the observed order it would take D of a few hundred cells. The band asserted is the D = 10 excess of 13%
    /// give or take 5 points, wide enough for rounding and forcing-tolerance changes, narrow enough to catch a
    /// change of the effective diameter by a tenth of a cell. C_L (0.024 at D = 10, 0.0126 at D = 40) is only
    /// checked for sign and size. The pressure drop extrapolated from outside the kernel is 4% high (0.1224);
    /// sampled on the surface itself it mixes in the inside pressure and comes out at 0.074.
    #[test]
    fn dfg_2d1_coarse_drag_is_within_the_band_of_its_resolution() {
        let settings = DfgSettings {
            max_time: 80.0,
            ..DfgSettings::default()
        };
        let r = dfg_2d1(10, &settings).unwrap();
        assert_eq!(r.nodes, [220, 41]);
        assert!(r.converged, "not steady after {} steps", r.steps);
        let excess = r.drag / DFG_DRAG - 1.0;
        assert!(
            (0.08..=0.18).contains(&excess),
            "C_D {} ({excess:+.3})",
            r.drag
        );
        assert!(r.lift > 0.0 && r.lift < 0.05, "C_L {}", r.lift);
        assert!(
            relative(r.pressure_drop_outside, DFG_PRESSURE_DROP) < 0.08,
            "dp {}",
            r.pressure_drop_outside
        );
        let rows = r.rows();
        assert_eq!(
            rows[0].within,
            Some(false),
            "the 1996 drag interval is not met at D = 10"
        );
    }

    /// Towed at -U through fluid at rest against fluid at +U past the fixed cylinder, 80 x 40 periodic box,
    /// D = 10, Re = 30, 4 D/U from an impulsive start (0.4 s). Measured mean C_D over the second half: 2.1055
    /// towed, 2.1083 fixed (0.13% apart); the histories differ by 3.0% RMS of the fixed one (0.9% at D = 20,
    /// 0.33% at D = 40). Acoustic waves of the impulsive start dominate both histories, so only the means and
    /// the history difference are compared, not a steady drag.
    #[test]
    fn towed_and_fixed_cylinder_feel_the_same_drag() {
        let r = towed_cylinder(&TowedSettings::default()).unwrap();
        assert!(
            r.fixed_mean > 1.0 && r.fixed_mean < 4.0,
            "C_D {}",
            r.fixed_mean
        );
        assert!(r.relative_difference < 0.02, "{}", r.relative_difference);
        assert!(r.history_difference < 0.1, "{}", r.history_difference);
        assert!(
            r.surface_relative_difference < 0.02,
            "{}",
            r.surface_relative_difference
        );
        assert!(
            r.surface_history_difference < 0.1,
            "{}",
            r.surface_history_difference
        );
        assert!(r.rows().iter().all(|row| row.within != Some(false)));
    }

    #[test]
    fn config_selects_a_case_and_rejects_unknown_fields() {
        let registry = wriggler_plugin::Registry::global().unwrap();
        let plugin = registry.get("analysis/lbm-validation").expect("registered");
        let prepared = plugin
            .prepare(&serde_json::json!({ "case": "dfg-2d-1" }))
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            prepared.config()["cells_per_diameter"],
            serde_json::json!([10])
        );
        let Err(err) = plugin.prepare(&serde_json::json!({ "case": "poiseuille", "nx": 3 })) else {
            panic!("an unknown field is refused");
        };
        assert!(err.message.contains("nx"), "{err}");
        assert!(
            plugin
                .prepare(&serde_json::json!({ "case": "lid-driven" }))
                .is_err()
        );
        let Err(err) =
            plugin.prepare(&serde_json::json!({ "case": "taylor-green", "resolutions": [16] }))
        else {
            panic!("a single resolution is refused");
        };
        assert_eq!(err.path.to_string(), "resolutions");
        for case in ["taylor-green", "poiseuille", "dfg-2d-1", "towed-cylinder"] {
            if let Err(e) = plugin.prepare(&serde_json::json!({ "case": case })) {
                panic!("{case}: {e}");
            }
        }
    }

    #[test]
    fn report_and_rows_land_in_the_lake() {
        let dir = std::env::temp_dir().join(format!(
            "wriggler-cases-{}-{}",
            std::process::id(),
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_nanos()
        ));
        let config = ValidationConfig::Poiseuille(PoiseuilleSettings {
            taus: vec![0.8],
            ..PoiseuilleSettings::default()
        });
        let report = run_case(&config, &|| false).unwrap();
        let lake = Lake::open(&dir).unwrap();
        let path = report.write(&lake, "run-1", 0, "channel", "abc").unwrap();
        let md = std::fs::read_to_string(&path).unwrap();
        assert!(
            md.contains("| quantity | value | reference | error |"),
            "{md}"
        );
        assert!(md.contains("centre_velocity[bgk,tau=0.8]"), "{md}");
        // A repeated step keeps the file it wrote.
        report.write(&lake, "run-1", 0, "channel", "abc").unwrap();
        let frame = wriggler_lake::sql(
            &lake,
            "SELECT quantity, resolution, within FROM validation WHERE \"case\" = 'poiseuille' ORDER BY quantity",
        )
        .unwrap();
        assert_eq!(frame.height(), 2);
        assert_eq!(frame.width(), 3);
        assert!(
            wriggler_lake::tables()
                .iter()
                .any(|t| t.name == VALIDATION_TABLE)
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
