//! `gait/*` plugins: steps that produce a gait for later steps.
//!
//! - `gait/parametric`: the 12 parameters of the paper's Eq. 2 written in the pipeline (default: the
//!   project's larva gait, see [`GaitParams::larva_default`]).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, SlotSpec,
    StepContext, StepError, register_plugin,
};
use wriggler_swimmer::GaitParams;

/// `gait/parametric`: a gait given by its 12 parameters.
pub struct Parametric;

/// Configuration of `gait/parametric`: `theta(s,t) = (sum a_i s^i) sin(omega t + sum b_i s^i)`, s the
/// normalised arc length from the head (0) to the tail (1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ParametricConfig {
    /// A name for the gait, carried into the lake.
    pub label: String,
    /// Amplitude coefficients a_0..a_5 of theta0(s) (rad per joint), the paper's p1..p6.
    pub amplitude: [f64; 6],
    /// Phase coefficients b_0..b_4 of phi(s) (rad), the paper's p7..p11.
    pub phase: [f64; 5],
    /// Angular frequency omega (rad/s), the paper's p12.
    pub omega: f64,
}

impl Default for ParametricConfig {
    fn default() -> Self {
        let larva = GaitParams::larva_default();
        Self {
            label: "larva-default".into(),
            amplitude: larva.amplitude,
            phase: larva.phase,
            omega: larva.omega,
        }
    }
}

impl ParametricConfig {
    /// The gait parameters.
    pub fn params(&self) -> GaitParams {
        GaitParams {
            amplitude: self.amplitude,
            phase: self.phase,
            omega: self.omega,
        }
    }
}

impl Plugin for Parametric {
    type Config = ParametricConfig;
    const KIND: PluginKind = PluginKind::Gait;
    const NAME: &'static str = "parametric";
    const DESCRIPTION: &'static str = "a gait from its 12 parameters (default: the larva gait)";

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required("gait", ArtifactType::Gait, "the gait")]
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        // The one gait validation (the swimmer's), each issue at its field.
        config.params().validate().map_err(ConfigIssue::from)
    }

    fn known_outputs(config: &Self::Config) -> Option<Outputs> {
        let mut out = Outputs::new();
        out.insert(
            "gait".into(),
            Artifact::Gait {
                params: config.params(),
                label: config.label.clone(),
            },
        );
        Some(out)
    }

    fn run(
        config: &Self::Config,
        _inputs: &Inputs,
        _ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        Ok(Self::known_outputs(config).expect("a parametric gait is known from its config"))
    }
}

register_plugin!(Parametric);
