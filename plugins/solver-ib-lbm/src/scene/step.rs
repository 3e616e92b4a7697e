//! The pipeline steps of scenes: `solver/ib-lbm-scene` runs a scene and records every body's samples in the
//! lake tables `body_forces` and `scene_bodies`; `analysis/force-coefficients` reads them back and writes
//! the coefficients, compared with any references the pipeline states, to `force_coefficients`.

use super::coefficients::{
    CoefficientScales, CoefficientWindow, ForceCoefficients, force_coefficients,
};
use super::config::SceneConfig;
use super::run::{SceneRecord, SwimmerRecord, run_scene};
use crate::cases::CaseError;
use indicatif::{ProgressBar, ProgressStyle};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use wriggler_lake::arrow::datatypes::SchemaRef;
use wriggler_lake::arrow::record_batch::RecordBatch;
use wriggler_lake::{
    BatchBuilder, FrameSink, Lake, RolloutMeta, RolloutStatus, RolloutWriter, f64_column, sql,
    str_column,
};
use wriggler_plugin::{
    Artifact, ArtifactType, ConfigIssue, Inputs, Outputs, Plugin, PluginKind, SlotSpec,
    StepContext, StepError, register_plugin, unique_rollout_id,
};

/// One row per body per sample of a scene.
pub const BODY_FORCES_TABLE: &str = "body_forces";
/// One row per body of a scene: the scales its coefficients are made with and the lattice it ran on.
pub const SCENE_BODIES_TABLE: &str = "scene_bodies";
/// One row per coefficient of a body.
pub const COEFFICIENTS_TABLE: &str = "force_coefficients";

/// `solver/ib-lbm-scene`: runs a scene (see [`SceneConfig`]).
pub struct SceneStep;

fn body_forces_batch(step: &str, record: &SceneRecord) -> RecordBatch {
    let s = &record.samples;
    let id = |k: usize| record.bodies[s[k].body].id.as_str();
    BatchBuilder::new()
        .text_required("step", s.iter().map(|_| step))
        .text_required("body", (0..s.len()).map(id))
        .uint("sample", s.iter().map(|x| x.sample))
        .float_required("time", s.iter().map(|x| x.time))
        .float_required("fx", s.iter().map(|x| x.force[0]))
        .float_required("fy", s.iter().map(|x| x.force[1]))
        .float_required("torque", s.iter().map(|x| x.torque))
        .float_required("x", s.iter().map(|x| x.position[0]))
        .float_required("y", s.iter().map(|x| x.position[1]))
        .float_required("heading", s.iter().map(|x| x.heading))
        .float_required("u", s.iter().map(|x| x.velocity[0]))
        .float_required("v", s.iter().map(|x| x.velocity[1]))
        .float_required("angular_velocity", s.iter().map(|x| x.angular_velocity))
        .build()
        .expect("every column has one value per row")
}

fn scene_bodies_batch(step: &str, record: &SceneRecord) -> RecordBatch {
    let (b, s) = (&record.bodies, &record.setup);
    BatchBuilder::new()
        .text_required("step", b.iter().map(|_| step))
        .text_required("body", b.iter().map(|x| &x.id))
        .text_required("kind", b.iter().map(|x| &x.kind))
        .text_required("motion", b.iter().map(|x| &x.motion))
        .float_required("reference_length", b.iter().map(|x| x.reference_length))
        .float_required("reference_velocity", b.iter().map(|_| s.reference_velocity))
        .float_required("fluid_density", b.iter().map(|_| s.density))
        .float_required("body_density", b.iter().map(|x| x.density))
        .float_required("viscosity", b.iter().map(|_| s.viscosity))
        .float_required(
            "cells_per_length",
            b.iter().map(|x| x.reference_length / s.dx),
        )
        .float_required("dx", b.iter().map(|_| s.dx))
        .float_required("dt", b.iter().map(|_| s.dt))
        .float_required("tau", b.iter().map(|_| s.tau))
        .uint("nodes_x", b.iter().map(|_| s.nodes[0] as u64))
        .uint("nodes_y", b.iter().map(|_| s.nodes[1] as u64))
        .uint("steps", b.iter().map(|_| s.steps))
        .boolean_nullable("steady", b.iter().map(|_| s.steady))
        .text_required(
            "status",
            b.iter().map(|_| {
                if s.failure.is_some() {
                    "failed"
                } else {
                    "complete"
                }
            }),
        )
        .text("error", b.iter().map(|_| s.failure.as_deref()))
        .float_required(
            "forcing_converged_fraction",
            b.iter().map(|_| s.forcing.converged_fraction()),
        )
        .float_required("wall_seconds", b.iter().map(|_| s.wall_seconds))
        .build()
        .expect("every column has one value per row")
}

fn body_forces_schema() -> SchemaRef {
    body_forces_batch("", &SceneRecord::default()).schema()
}

fn scene_bodies_schema() -> SchemaRef {
    scene_bodies_batch("", &SceneRecord::default()).schema()
}

wriggler_lake::register_table!(
    BODY_FORCES_TABLE,
    "one row per body per sample of a scene (solver/ib-lbm-scene): step, body, sample, time (s), fx, fy (N per unit depth, mean over the steps since the last sample), torque, x, y, heading, u, v, angular_velocity (the state at the sample time)",
    schema = body_forces_schema
);

wriggler_lake::register_table!(
    SCENE_BODIES_TABLE,
    "one row per body of a scene (solver/ib-lbm-scene): step, body, kind, motion, reference_length (m; a cylinder's diameter, a swimmer's length), reference_velocity, fluid_density, body_density, viscosity, cells_per_length (of the body's reference length), dx, dt, tau, nodes_x, nodes_y, steps, steady, status (complete or failed), error, forcing_converged_fraction, wall_seconds",
    schema = scene_bodies_schema
);

/// Writes `batch` to `table` for the step (see [`crate::step_tables`]).
fn write_rows(
    lake: &Lake,
    ctx: &StepContext<'_>,
    table: &str,
    batch: &RecordBatch,
    config_hash: &str,
) -> Result<(), StepError> {
    crate::step_tables::write_step_rows(
        lake,
        (ctx.run_id, ctx.shard.index, ctx.step_id),
        table,
        batch,
        config_hash,
    )
}

fn scene_markdown(run_id: &str, step: &str, record: &SceneRecord) -> String {
    let s = &record.setup;
    let mut md = String::new();
    let _ = writeln!(md, "# Scene {step} ({run_id})\n");
    let lattice_share = s.timing.lattice / (s.timing.lattice + s.timing.bodies()).max(1e-300);
    let _ = writeln!(
        md,
        "{} x {} nodes, dx = {:.4e} m, dt = {:.4e} s, tau = {:.4}, Re = {:.2} (U = {} m/s, L = {} m, nu = {:.3e} m^2/s). \
         {} steps to t = {:.4} s{}, {:.1} s wall ({:.1} MLUPS; lattice update {:.0}% of the step). Forcing: {:.1}% \
         of the steps converged to {:e} of the reference speed within {} iterations (largest final slip {:.2e}).\n",
        s.nodes[0],
        s.nodes[1],
        s.dx,
        s.dt,
        s.tau,
        s.reynolds,
        s.reference_velocity,
        s.reference_length,
        s.viscosity,
        s.steps,
        s.time,
        match (&s.failure, s.steady) {
            (Some(failure), _) => format!(", FAILED: {failure}"),
            (None, Some(true)) => ", steady".into(),
            (None, Some(false)) => ", NOT steady".into(),
            (None, None) => String::new(),
        },
        s.wall_seconds,
        (s.nodes[0] * s.nodes[1]) as f64 * s.steps as f64 / s.wall_seconds.max(1e-9) / 1e6,
        100.0 * lattice_share,
        100.0 * s.forcing.converged_fraction(),
        s.forcing.tolerance,
        s.forcing.cap,
        s.forcing.max_relative_slip,
    );
    let _ = writeln!(
        md,
        "| body | kind | motion | L (m) | density | final position (m) | final velocity (m/s) | last force (N/m) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    for (index, b) in record.bodies.iter().enumerate() {
        let last = record.samples.iter().rev().find(|x| x.body == index);
        let (position, velocity, force) = last.map_or_else(
            || ("-".into(), "-".into(), "-".into()),
            |x| {
                (
                    format!("({:.5}, {:.5})", x.position[0], x.position[1]),
                    format!("({:.4e}, {:.4e})", x.velocity[0], x.velocity[1]),
                    format!("({:.4e}, {:.4e})", x.force[0], x.force[1]),
                )
            },
        );
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {position} | {velocity} | {force} |",
            b.id, b.kind, b.motion, b.reference_length, b.density
        );
    }
    md
}

impl Plugin for SceneStep {
    type Config = SceneConfig;
    const KIND: PluginKind = PluginKind::Solver;
    const NAME: &'static str = "ib-lbm-scene";
    const DESCRIPTION: &'static str = "runs a scene in the IB-LBM: a domain with periodic, wall, free-slip, inlet or outlet \
         edges and cylinders (fixed, towed, free) and swimmers; every body's force and motion to `body_forces`, its \
         scales to `scene_bodies`";

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "report",
            ArtifactType::Report,
            "the scene's Markdown summary (its samples are in the lake tables body_forces and scene_bodies)",
        )]
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        config.check()
    }

    fn run(
        config: &Self::Config,
        _inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let bar = ctx.progress.add(ProgressBar::new(1));
        bar.set_style(
            ProgressStyle::with_template(
                "{prefix:>12} [{bar:30}] {pos}/{len} steps {elapsed_precise} eta {eta}",
            )
            .expect("valid progress template")
            .progress_chars("=> "),
        );
        bar.set_prefix(ctx.step_id.to_string());
        let interrupt = ctx.interrupt;
        let record = run_scene(config, &|| interrupt.is_raised(), &|done, all| {
            bar.set_length(all);
            bar.set_position(done);
        })
        .map_err(|e| match e {
            CaseError::Interrupted => StepError::Interrupted,
            other => StepError::Other(format!("scene: {other}")),
        })?;
        bar.finish_and_clear();
        let hash = wriggler_plugin::hash::content_hash(config);
        write_rows(
            ctx.lake,
            ctx,
            BODY_FORCES_TABLE,
            &body_forces_batch(ctx.step_id, &record),
            &hash,
        )?;
        write_rows(
            ctx.lake,
            ctx,
            SCENE_BODIES_TABLE,
            &scene_bodies_batch(ctx.step_id, &record),
            &hash,
        )?;
        for swimmer in &record.swimmers {
            write_swimmer_rollout(ctx, &hash, &record, swimmer)?;
        }
        let path = ctx.lake.write_report(
            ctx.run_id,
            ctx.step_id,
            &scene_markdown(ctx.run_id, ctx.step_id, &record),
        )?;
        if let Some(failure) = &record.setup.failure {
            return Err(StepError::Other(format!(
                "scene failed: {failure} (its {} samples up to then are in {BODY_FORCES_TABLE}, marked failed in \
                 {SCENE_BODIES_TABLE})",
                record.samples.len()
            )));
        }
        Ok(Artifact::report_outputs(&path))
    }
}

/// Records a swimmer of a scene as a rollout, as `solver/ib-lbm` records its own: an MCAP recording of its
/// frames (outline, surface forces, net load) and a row of `rollouts` and `frames`, failed with the scene's
/// reason when the scene failed; its solver setup is the scene's lattice and the body's id.
fn write_swimmer_rollout(
    ctx: &StepContext<'_>,
    scene_hash: &str,
    record: &SceneRecord,
    swimmer: &SwimmerRecord,
) -> Result<(), StepError> {
    let id = &record.bodies[swimmer.body].id;
    let config_hash =
        wriggler_plugin::hash::content_hash(&serde_json::json!({"scene": scene_hash, "body": id}));
    let meta = RolloutMeta {
        run_id: ctx.run_id.to_string(),
        shard: ctx.shard.index,
        rollout_id: unique_rollout_id(ctx.lake, &format!("r{}", &config_hash[..16])),
        step_id: ctx.step_id.to_string(),
        solver: "solver/ib-lbm-scene".into(),
        config_hash,
        gait: swimmer.gait.to_vector(),
        cycles: record.setup.time / swimmer.gait.period(),
        started_at: chrono::Utc::now(),
    };
    let mut writer = RolloutWriter::create(ctx.lake, meta)?;
    writer.set_solver_setup(serde_json::json!({"scene": record.setup, "body": id}).to_string());
    for frame in &swimmer.frames {
        writer.record(frame)?;
    }
    let status = match &record.setup.failure {
        Some(reason) => RolloutStatus::Failed(reason.clone()),
        None => RolloutStatus::Complete,
    };
    writer.finish(status, record.setup.wall_seconds)?;
    Ok(())
}

register_plugin!(SceneStep);

/// A published value to compare a coefficient with.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CoefficientReference {
    /// The body (default: every body).
    #[serde(default)]
    pub body: Option<String>,
    /// Which quantity (see [`QUANTITIES`]).
    pub quantity: String,
    /// The reference value.
    pub value: f64,
    /// The published acceptance interval [lower, upper], if any.
    #[serde(default)]
    pub interval: Option<[f64; 2]>,
    /// Where the value comes from.
    pub source: String,
}

/// Settings of `analysis/force-coefficients`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ForceCoefficientsConfig {
    /// Skip the samples before this time, in reference times (the impulsive start's transient). Default 0.
    pub transient: f64,
    /// Take this many reference times after the transient (default: to the end of the record).
    pub window: Option<f64>,
    /// Drag acts along this direction, lift 90 degrees anticlockwise of it. Default [1, 0].
    pub drag_direction: [f64; 2],
    /// Only these bodies (default: all).
    pub bodies: Vec<String>,
    /// Published values to compare with.
    pub references: Vec<CoefficientReference>,
}

impl Default for ForceCoefficientsConfig {
    fn default() -> Self {
        Self {
            transient: 0.0,
            window: None,
            drag_direction: [1.0, 0.0],
            bodies: Vec::new(),
            references: Vec::new(),
        }
    }
}

/// The quantities `analysis/force-coefficients` writes, per body.
pub const QUANTITIES: [&str; 14] = [
    "mean_drag_coefficient",
    "max_drag_coefficient",
    "min_drag_coefficient",
    "drag_amplitude",
    "mean_lift_coefficient",
    "max_lift_coefficient",
    "min_lift_coefficient",
    "lift_amplitude",
    "lift_frequency",
    "strouhal",
    "mean_velocity_x",
    "mean_velocity_y",
    "mean_reynolds",
    "max_reynolds",
];

fn quantities(c: &ForceCoefficients) -> [(&'static str, Option<f64>); 14] {
    [
        ("mean_drag_coefficient", Some(c.mean_drag)),
        ("max_drag_coefficient", Some(c.max_drag)),
        ("min_drag_coefficient", Some(c.min_drag)),
        ("drag_amplitude", Some(c.drag_amplitude)),
        ("mean_lift_coefficient", Some(c.mean_lift)),
        ("max_lift_coefficient", Some(c.max_lift)),
        ("min_lift_coefficient", Some(c.min_lift)),
        ("lift_amplitude", Some(c.lift_amplitude)),
        ("lift_frequency", c.lift_peak.map(|p| p.frequency)),
        ("strouhal", c.strouhal),
        ("mean_velocity_x", Some(c.mean_velocity[0])),
        ("mean_velocity_y", Some(c.mean_velocity[1])),
        ("mean_reynolds", Some(c.mean_reynolds)),
        ("max_reynolds", Some(c.max_reynolds)),
    ]
}

/// One row of `force_coefficients`.
#[derive(Clone, Debug, PartialEq)]
struct CoefficientRow {
    body: String,
    cells_per_length: f64,
    quantity: &'static str,
    value: f64,
    reference: Option<f64>,
    relative_error: Option<f64>,
    interval: Option<[f64; 2]>,
    source: Option<String>,
}

fn coefficients_batch(step: &str, scene_step: &str, rows: &[CoefficientRow]) -> RecordBatch {
    BatchBuilder::new()
        .text_required("step", rows.iter().map(|_| step))
        .text_required("scene_step", rows.iter().map(|_| scene_step))
        .text_required("body", rows.iter().map(|r| &r.body))
        .float_required("cells_per_length", rows.iter().map(|r| r.cells_per_length))
        .text_required("quantity", rows.iter().map(|r| r.quantity))
        .float_required("value", rows.iter().map(|r| r.value))
        .float("reference", rows.iter().map(|r| r.reference))
        .float("relative_error", rows.iter().map(|r| r.relative_error))
        .float("lower", rows.iter().map(|r| r.interval.map(|i| i[0])))
        .float("upper", rows.iter().map(|r| r.interval.map(|i| i[1])))
        .boolean_nullable(
            "within",
            rows.iter()
                .map(|r| r.interval.map(|i| r.value >= i[0] && r.value <= i[1])),
        )
        .text("source", rows.iter().map(|r| r.source.as_deref()))
        .build()
        .expect("every column has one value per row")
}

fn coefficients_schema() -> SchemaRef {
    coefficients_batch("", "", &[]).schema()
}

wriggler_lake::register_table!(
    COEFFICIENTS_TABLE,
    "one row per coefficient of a scene's body (analysis/force-coefficients): step, scene_step, body, cells_per_length, quantity (mean/max/min drag and lift coefficients, their amplitudes, lift_frequency (Hz), strouhal, mean_velocity_x/y (m/s), mean/max_reynolds), value, reference, relative_error, lower, upper, within, source",
    schema = coefficients_schema
);

/// `analysis/force-coefficients`: coefficients of a scene's bodies, compared with published values.
pub struct ForceCoefficientsStep;

impl Plugin for ForceCoefficientsStep {
    type Config = ForceCoefficientsConfig;
    const KIND: PluginKind = PluginKind::Analysis;
    const NAME: &'static str = "force-coefficients";
    const DESCRIPTION: &'static str = "drag and lift coefficients (mean, peak, amplitude), shedding frequency and Strouhal \
         number, a free body's mean velocity and Reynolds numbers, from a scene's body_forces after a transient; \
         compared with stated references; to `force_coefficients` and a report";

    fn inputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "scene",
            ArtifactType::Report,
            "the report of a solver/ib-lbm-scene step, whose samples are read from the lake",
        )]
    }

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "report",
            ArtifactType::Report,
            "the coefficients as a Markdown table",
        )]
    }

    fn check(config: &Self::Config) -> Result<(), ConfigIssue> {
        if !(config.transient.is_finite() && config.transient >= 0.0) {
            return Err(ConfigIssue::at(
                "transient",
                format!("must be zero or positive, got {}", config.transient),
            ));
        }
        if let Some(w) = config.window
            && !(w.is_finite() && w > 0.0)
        {
            return Err(ConfigIssue::at(
                "window",
                format!("must be positive, got {w}"),
            ));
        }
        let d = config.drag_direction;
        if !(d[0].is_finite() && d[1].is_finite() && d[0].hypot(d[1]) > 0.0) {
            return Err(ConfigIssue::at(
                "drag_direction",
                "must be a finite, non-zero vector",
            ));
        }
        for (i, r) in config.references.iter().enumerate() {
            if !QUANTITIES.contains(&r.quantity.as_str()) {
                return Err(ConfigIssue::at(
                    &format!("references[{i}].quantity"),
                    format!(
                        "unknown quantity `{}`; one of {}",
                        r.quantity,
                        QUANTITIES.join(", ")
                    ),
                ));
            }
            if !r.value.is_finite() {
                return Err(ConfigIssue::at(
                    &format!("references[{i}].value"),
                    "must be finite",
                ));
            }
            if let Some([lo, hi]) = r.interval
                && !(lo <= hi && lo.is_finite() && hi.is_finite())
            {
                return Err(ConfigIssue::at(
                    &format!("references[{i}].interval"),
                    format!("must be [lower, upper] with lower <= upper, got [{lo}, {hi}]"),
                ));
            }
        }
        Ok(())
    }

    fn run(
        config: &Self::Config,
        _inputs: &Inputs,
        ctx: &mut StepContext<'_>,
    ) -> Result<Outputs, StepError> {
        let source = ctx
            .input_sources
            .get("scene")
            .ok_or_else(|| StepError::Input {
                slot: "scene".into(),
                message: "connect the report of a solver/ib-lbm-scene step".into(),
            })?;
        let quote = |text: &str| format!("'{}'", text.replace('\'', "''"));
        let filter = format!(
            "run = {} AND step = {}",
            quote(&source.run),
            quote(&source.step)
        );
        let err = StepError::Other;
        let scales = sql(
            ctx.lake,
            &format!(
                "SELECT body, motion, reference_length, reference_velocity, fluid_density, viscosity, cells_per_length \
                 FROM {SCENE_BODIES_TABLE} WHERE {filter} ORDER BY body"
            ),
        )?;
        let ids = str_column(&scales, "body").map_err(err)?;
        if ids.is_empty() {
            return Err(StepError::Input {
                slot: "scene".into(),
                message: format!(
                    "step `{}` of run `{}` recorded no bodies in {SCENE_BODIES_TABLE}: is it a solver/ib-lbm-scene step \
                     with bodies?",
                    source.step, source.run
                ),
            });
        }
        for wanted in &config.bodies {
            if !ids.iter().flatten().any(|id| id == wanted) {
                return Err(StepError::Other(format!(
                    "bodies: `{wanted}` is not a body of scene step `{}`",
                    source.step
                )));
            }
        }
        let motions = str_column(&scales, "motion").map_err(StepError::Other)?;
        let column = |name: &str| f64_column(&scales, name).map_err(StepError::Other);
        let (lengths, velocities, densities, viscosities, cells) = (
            column("reference_length")?,
            column("reference_velocity")?,
            column("fluid_density")?,
            column("viscosity")?,
            column("cells_per_length")?,
        );
        let mut rows = Vec::new();
        let mut md = String::new();
        let _ = writeln!(
            md,
            "# Force coefficients of {} ({})\n",
            source.step, ctx.run_id
        );
        for (k, id) in ids.iter().enumerate() {
            let Some(id) = id else { continue };
            if !config.bodies.is_empty() && !config.bodies.contains(id) {
                continue;
            }
            let value = |v: &[Option<f64>]| v[k].unwrap_or(f64::NAN);
            let s = CoefficientScales {
                density: value(&densities),
                velocity: value(&velocities),
                length: value(&lengths),
                viscosity: value(&viscosities),
            };
            let samples = sql(
                ctx.lake,
                &format!(
                    "SELECT time, fx, fy, u, v FROM {BODY_FORCES_TABLE} WHERE {filter} AND body = {} ORDER BY sample",
                    quote(id)
                ),
            )?;
            let col = |name: &str| -> Result<Vec<f64>, StepError> {
                Ok(f64_column(&samples, name)
                    .map_err(StepError::Other)?
                    .into_iter()
                    .map(|v| v.unwrap_or(f64::NAN))
                    .collect())
            };
            let (t, fx, fy, u, v) = (col("time")?, col("fx")?, col("fy")?, col("u")?, col("v")?);
            let forces: Vec<[f64; 2]> = fx.iter().zip(&fy).map(|(a, b)| [*a, *b]).collect();
            let motion: Vec<[f64; 2]> = u.iter().zip(&v).map(|(a, b)| [*a, *b]).collect();
            let reference_time = s.reference_time();
            let window = CoefficientWindow {
                start: config.transient * reference_time,
                end: config
                    .window
                    .map(|w| (config.transient + w) * reference_time),
            };
            let c = force_coefficients(&t, &forces, &motion, config.drag_direction, &s, &window)
                .map_err(|e| StepError::Other(format!("body `{id}`: {e}")))?;
            let _ = writeln!(
                md,
                "## {id}\n\n{} samples from t = {:.4} s to {:.4} s (transient {} reference times of {:.4e} s skipped); \
                 L = {} m, U = {} m/s, {:.1} cells per L.\n",
                c.samples,
                c.window[0],
                c.window[1],
                config.transient,
                reference_time,
                s.length,
                s.velocity,
                value(&cells)
            );
            let _ = writeln!(
                md,
                "| quantity | value | reference | error | interval | within | source |"
            );
            let _ = writeln!(md, "|---|---|---|---|---|---|---|");
            let fixed = motions[k].as_deref() == Some("fixed");
            for (quantity, v) in quantities(&c) {
                let Some(v) = v else { continue };
                // A held body's velocity is zero by construction.
                if fixed
                    && (quantity.starts_with("mean_velocity") || quantity.ends_with("reynolds"))
                {
                    continue;
                }
                let reference = config
                    .references
                    .iter()
                    .find(|r| r.quantity == quantity && r.body.as_ref().is_none_or(|b| b == id));
                let row = CoefficientRow {
                    body: id.clone(),
                    cells_per_length: value(&cells),
                    quantity,
                    value: v,
                    reference: reference.map(|r| r.value),
                    relative_error: reference
                        .map(|r| (v - r.value).abs() / r.value.abs().max(1e-300)),
                    interval: reference.and_then(|r| r.interval),
                    source: reference.map(|r| r.source.clone()),
                };
                let _ = writeln!(
                    md,
                    "| {quantity} | {v:.6} | {} | {} | {} | {} | {} |",
                    row.reference.map_or(String::new(), |r| format!("{r}")),
                    row.relative_error
                        .map_or(String::new(), |e| format!("{:.2}%", 100.0 * e)),
                    row.interval
                        .map_or(String::new(), |i| format!("{} - {}", i[0], i[1])),
                    row.interval
                        .map_or("", |i| if v >= i[0] && v <= i[1] { "yes" } else { "no" }),
                    row.source.as_deref().unwrap_or("")
                );
                rows.push(row);
            }
            md.push('\n');
        }
        let hash = wriggler_plugin::hash::content_hash(&(config, &source.run, &source.step));
        write_rows(
            ctx.lake,
            ctx,
            COEFFICIENTS_TABLE,
            &coefficients_batch(ctx.step_id, &source.step, &rows),
            &hash,
        )?;
        let path = ctx.lake.write_report(ctx.run_id, ctx.step_id, &md)?;
        Ok(Artifact::report_outputs(&path))
    }
}

register_plugin!(ForceCoefficientsStep);
