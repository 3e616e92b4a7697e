//! The `analysis/lbm-validation` step: runs one case from a pipeline, writes its Markdown report and appends
//! its rows to the lake table `validation`.

use super::*;

/// `analysis/lbm-validation`: runs one validation case, reports it and appends it to the `validation` table.
pub struct LbmValidation;

/// Settings of `analysis/lbm-validation`: `case` selects the case, the other fields are that case's settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "case", rename_all = "kebab-case")]
pub enum ValidationConfig {
    /// Decaying Taylor-Green vortex, order of convergence.
    TaylorGreen(TaylorGreenSettings),
    /// Body-force-driven channel, TRT and BGK.
    Poiseuille(PoiseuilleSettings),
    /// Schaefer-Turek DFG 2D-1 steady cylinder.
    #[serde(rename = "dfg-2d-1")]
    Dfg2d1(DfgSettings),
    /// Towed against fixed cylinder.
    TowedCylinder(TowedSettings),
}

impl ValidationConfig {
    /// The case's name.
    pub fn case(&self) -> &'static str {
        match self {
            ValidationConfig::TaylorGreen(_) => "taylor-green",
            ValidationConfig::Poiseuille(_) => "poiseuille",
            ValidationConfig::Dfg2d1(_) => "dfg-2d-1",
            ValidationConfig::TowedCylinder(_) => "towed-cylinder",
        }
    }

    /// Range checks.
    pub fn check(&self) -> Result<(), ConfigIssue> {
        let positive = |path: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ConfigIssue::at(path, format!("must be positive, got {v}")))
            }
        };
        let tau_ok = |path: &str, tau: f64| {
            if tau.is_finite() && tau > 0.5 {
                Ok(())
            } else {
                Err(ConfigIssue::at(path, format!("must exceed 0.5, got {tau}")))
            }
        };
        let speed = |path: &str, v: f64| {
            if v.is_finite() && v > 0.0 && v <= 0.2 {
                Ok(())
            } else {
                Err(ConfigIssue::at(
                    path,
                    format!("must be in (0, 0.2] lattice units, got {v}"),
                ))
            }
        };
        let ib = |ib: &IbConfig| {
            ib.check()
                .map_err(|e| ConfigIssue::at(&format!("ib.{}", e.path), e.message))
        };
        match self {
            ValidationConfig::TaylorGreen(s) => {
                let mut r = s.resolutions.clone();
                r.sort_unstable();
                r.dedup();
                if r.len() < 2 || r[0] < 4 || *r.last().unwrap_or(&0) > 1024 {
                    return Err(ConfigIssue::at(
                        "resolutions",
                        "need at least two different resolutions in 4..=1024",
                    ));
                }
                tau_ok("tau", s.tau)?;
                positive("magic", s.magic)?;
                positive("reynolds", s.reynolds)?;
                speed(
                    "reynolds",
                    s.reynolds * Rates::bgk(s.tau).viscosity() / r[0] as f64,
                )
                .map_err(|e| {
                    ConfigIssue::at(
                        "reynolds",
                        format!("the coarsest lattice velocity {}", e.message),
                    )
                })?;
                if !(s.decay_fraction > 0.0 && s.decay_fraction <= 5.0) {
                    return Err(ConfigIssue::at(
                        "decay_fraction",
                        format!("must be in (0, 5], got {}", s.decay_fraction),
                    ));
                }
                Ok(())
            }
            ValidationConfig::Poiseuille(s) => {
                if !(3..=4096).contains(&s.ny) {
                    return Err(ConfigIssue::at(
                        "ny",
                        format!("must be in 3..=4096, got {}", s.ny),
                    ));
                }
                if s.taus.is_empty() {
                    return Err(ConfigIssue::at("taus", "give at least one tau"));
                }
                for (i, tau) in s.taus.iter().enumerate() {
                    tau_ok(&format!("taus[{i}]"), *tau)?;
                }
                positive("magic", s.magic)?;
                speed("max_velocity", s.max_velocity)?;
                positive("trt_tolerance", s.trt_tolerance)
            }
            ValidationConfig::Dfg2d1(s) => {
                if s.cells_per_diameter.is_empty()
                    || s.cells_per_diameter.iter().any(|n| !(4..=200).contains(n))
                {
                    return Err(ConfigIssue::at(
                        "cells_per_diameter",
                        "give one or more resolutions in 4..=200",
                    ));
                }
                speed("max_velocity", s.max_velocity)?;
                positive("magic", s.magic)?;
                positive("tolerance", s.tolerance)?;
                positive("max_time", s.max_time)?;
                ib(&s.ib)
            }
            ValidationConfig::TowedCylinder(s) => {
                if !(4..=200).contains(&s.cells_per_diameter) {
                    return Err(ConfigIssue::at(
                        "cells_per_diameter",
                        format!("must be in 4..=200, got {}", s.cells_per_diameter),
                    ));
                }
                positive("reynolds", s.reynolds)?;
                speed("velocity", s.velocity)?;
                for (i, d) in s.domain.iter().enumerate() {
                    if !(d.is_finite() && *d >= 2.0) {
                        return Err(ConfigIssue::at(
                            &format!("domain[{i}]"),
                            format!("must be at least 2 diameters, got {d}"),
                        ));
                    }
                }
                positive("duration", s.duration)?;
                positive("magic", s.magic)?;
                positive("tolerance", s.tolerance)?;
                ib(&s.ib)
            }
        }
    }
}

/// A case's result, its rows and the lines of its report.
#[derive(Clone, Debug)]
pub struct CaseReport {
    /// The case's name.
    pub case: &'static str,
    /// What was compared.
    pub rows: Vec<ValidationRow>,
    /// Markdown lines after the table: set-up, run lengths, wall times.
    pub notes: Vec<String>,
}

/// Runs the case `config` selects; `stop` is polled by the long cases.
pub fn run_case(
    config: &ValidationConfig,
    stop: &dyn Fn() -> bool,
) -> Result<CaseReport, CaseError> {
    let case = config.case();
    let mut notes = Vec::new();
    let rows = match config {
        ValidationConfig::TaylorGreen(s) => {
            let c = taylor_green_convergence(s)?;
            notes.push(format!(
                "Periodic n x n box, TRT tau = {} (magic {}), Re = U n / nu = {}, compared after {} of the decay time \
                 1/(2 nu k^2). Observed order (least squares) {:.3}; pairwise {:?}.",
                s.tau,
                s.magic,
                s.reynolds,
                s.decay_fraction,
                c.order,
                c.pairwise_orders.iter().map(|o| format!("{o:.3}")).collect::<Vec<_>>()
            ));
            for r in &c.runs {
                notes.push(format!(
                    "n = {}: U = {:.5}, {} steps, L2 error {:.3e}, {:.2} s",
                    r.n, r.velocity, r.steps, r.l2_error, r.wall_seconds
                ));
            }
            c.rows()
        }
        ValidationConfig::Poiseuille(s) => {
            let p = poiseuille_suite(s)?;
            notes.push(format!(
                "Channel of ny = {} nodes, halfway bounce-back walls (H = ny), body force for a centreline speed of {} \
                 lattice units. The error column is the largest relative error over the profile (relative to the \
                 peak). TRT with magic {} must be exact to {:e}; BGK has a tau-dependent wall slip.",
                s.ny, s.max_velocity, s.magic, s.trt_tolerance
            ));
            for r in p.trt.iter().chain(&p.bgk) {
                notes.push(format!(
                    "{} tau = {}: {} steps, max relative error {:.3e}",
                    r.collision.label(),
                    r.tau,
                    r.steps,
                    r.max_relative_error
                ));
            }
            p.rows()
        }
        ValidationConfig::Dfg2d1(s) => {
            notes.push(format!(
                "Schaefer-Turek 2D-1, fixed IB cylinder ({:?} kernel, {} forcing iterations), TRT magic {}, U_max = {} \
                 lattice units. Steady when C_D changes by less than {:e} over D/U_mean; at most {} D/U_mean. \
                 Intervals are the 1996 ones. `pressure_drop` samples the surface points themselves, where the \
                 kernel mixes the inside and the outside pressure; `pressure_drop[outside]` extrapolates from 2 and \
                 4 dx outside.",
                s.ib.kernel, s.ib.iterations, s.magic, s.max_velocity, s.tolerance, s.max_time
            ));
            let suite = dfg_2d1_suite(s, stop)?;
            for r in &suite.runs {
                notes.push(format!(
                    "D = {} cells ({} x {} nodes, D = {:.3} dx, tau = {:.4}): {} steps, {}, C_D {:.4} (surface part \
                     {:.4}), C_L {:.5}, dp {:.5} (outside {:.5}), {:.1} s",
                    r.cells_per_diameter,
                    r.nodes[0],
                    r.nodes[1],
                    r.diameter_cells,
                    r.tau,
                    r.steps,
                    if r.converged {
                        "steady".to_string()
                    } else {
                        format!("NOT steady (last change {:.1e})", r.last_change)
                    },
                    r.drag,
                    r.surface_drag,
                    r.lift,
                    r.pressure_drop,
                    r.pressure_drop_outside,
                    r.wall_seconds
                ));
            }
            if let (Some(order), Some(drag)) = (suite.drag_order, suite.drag_extrapolated) {
                notes.push(format!(
                    "Drag converges at order {order:.2} over the three finest resolutions; Richardson extrapolation \
                     gives C_D = {drag:.4}."
                ));
            }
            suite.rows()
        }
        ValidationConfig::TowedCylinder(s) => {
            let r = towed_cylinder(s)?;
            notes.push(format!(
                "Periodic box of {} x {} nodes (D = {} cells), Re = {}, U = {} lattice units, tau = {:.4}, {} steps \
                 ({} D/U) per run from an impulsive start; means over the second half. RMS difference of the \
                 histories over the second half, relative to the RMS of the fixed one: total force {:.2}%, surface \
                 force alone {:.2}% (mean surface drag towed {:.4}, fixed {:.4}). {:.1} s.",
                r.nodes[0],
                r.nodes[1],
                r.cells_per_diameter,
                s.reynolds,
                s.velocity,
                r.tau,
                r.steps,
                s.duration,
                100.0 * r.history_difference,
                100.0 * r.surface_history_difference,
                r.surface_means[0],
                r.surface_means[1],
                r.wall_seconds
            ));
            r.rows()
        }
    };
    Ok(CaseReport { case, rows, notes })
}

fn format_value(v: Option<f64>) -> String {
    let Some(v) = v else {
        return String::new();
    };
    if v == 0.0 {
        "0".to_string()
    } else if v.abs() >= 1e-3 && v.abs() < 1e5 {
        format!("{v:.6}")
    } else {
        format!("{v:.3e}")
    }
}

impl CaseReport {
    /// The Markdown report.
    pub fn markdown(&self, run_id: &str) -> String {
        let mut md = String::new();
        let _ = writeln!(md, "# LBM validation: {} ({run_id})\n", self.case);
        let _ = writeln!(
            md,
            "| quantity | value | reference | error | interval | within | resolution |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|");
        for r in &self.rows {
            let interval = match (r.lower, r.upper) {
                (Some(a), Some(b)) => {
                    format!("{} - {}", format_value(Some(a)), format_value(Some(b)))
                }
                _ => String::new(),
            };
            let within = match r.within {
                Some(true) => "yes",
                Some(false) => "no",
                None => "",
            };
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {} | {} |",
                r.quantity,
                format_value(Some(r.value)),
                format_value(r.reference),
                format_value(r.relative_error),
                interval,
                within,
                r.resolution
            );
        }
        md.push('\n');
        for note in &self.notes {
            let _ = writeln!(md, "- {note}");
        }
        md
    }

    /// The rows as a record batch of the `validation` table.
    pub fn batch(&self, step_id: &str) -> RecordBatch {
        validation_batch(step_id, &self.rows)
    }
}

/// The `validation` table's rows of one step; with no rows, its columns.
fn validation_batch(step_id: &str, rows: &[ValidationRow]) -> RecordBatch {
    BatchBuilder::new()
        .text_required("step", rows.iter().map(|_| step_id))
        .text_required("case", rows.iter().map(|r| &r.case))
        .text_required("quantity", rows.iter().map(|r| &r.quantity))
        .uint("resolution", rows.iter().map(|r| r.resolution))
        .float_required("value", rows.iter().map(|r| r.value))
        .float("reference", rows.iter().map(|r| r.reference))
        .float("relative_error", rows.iter().map(|r| r.relative_error))
        .float("lower", rows.iter().map(|r| r.lower))
        .float("upper", rows.iter().map(|r| r.upper))
        .boolean_nullable("within", rows.iter().map(|r| r.within))
        .build()
        .expect("every column has one value per row")
}

/// The `validation` table's columns.
fn validation_schema() -> SchemaRef {
    validation_batch("", &[]).schema()
}

/// The lake table the plugin appends to.
pub const VALIDATION_TABLE: &str = "validation";

wriggler_lake::register_table!(
    VALIDATION_TABLE,
    "one row per quantity of a CFD validation case (analysis/lbm-validation): step, case, quantity, resolution, value, reference, relative error, acceptance interval lower/upper, within (quote \"case\" in SQL)",
    schema = validation_schema
);

impl CaseReport {
    /// Writes the Markdown report to `runs/<run>/reports/<step>.md` and the rows to
    /// `tables/validation/run=<run>/shard=<shard>/<step>.parquet`; returns the report's path. A table file
    /// that already exists (a resumed run repeating a step that had written it) is kept: the cases are
    /// deterministic, so it holds the same rows.
    pub fn write(
        &self,
        lake: &Lake,
        run_id: &str,
        shard: u32,
        step_id: &str,
        config_hash: &str,
    ) -> Result<PathBuf, StepError> {
        let path = lake.write_report(run_id, step_id, &self.markdown(run_id))?;
        crate::step_tables::write_step_rows(
            lake,
            (run_id, shard, step_id),
            VALIDATION_TABLE,
            &self.batch(step_id),
            config_hash,
        )?;
        Ok(path)
    }
}

impl Plugin for LbmValidation {
    type Config = ValidationConfig;
    const KIND: PluginKind = PluginKind::Analysis;
    const NAME: &'static str = "lbm-validation";
    const DESCRIPTION: &'static str = "runs one IB-LBM validation case (taylor-green, poiseuille, dfg-2d-1, towed-cylinder) \
         against its reference; report and `validation` table rows";

    fn outputs() -> Vec<SlotSpec> {
        vec![SlotSpec::required(
            "report",
            ArtifactType::Report,
            "the Markdown report of the case",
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
        let interrupt = ctx.interrupt;
        let report = run_case(config, &|| interrupt.is_raised()).map_err(|e| match e {
            CaseError::Interrupted => StepError::Interrupted,
            other => StepError::Other(format!("{}: {other}", config.case())),
        })?;
        let path = report.write(
            ctx.lake,
            ctx.run_id,
            ctx.shard.index,
            ctx.step_id,
            &wriggler_plugin::hash::content_hash(config),
        )?;
        Ok(Artifact::report_outputs(&path))
    }
}

register_plugin!(LbmValidation);
