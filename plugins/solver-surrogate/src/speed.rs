//! Wall time of bare rollouts (the solver alone, its frames dropped): what `analysis/clone-vs-cfd` reports
//! side by side with the recorded rollouts, and what `wriggler bench surrogate` measures on its own.

use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::Instant;
use wriggler_dataset::{Manifest, Split};
use wriggler_lake::FrameSink;
use wriggler_plugin::solver::{RolloutEnd, run_rollout};
use wriggler_plugin::{
    Interrupt, RolloutPlan, Solver, SolverSpec, StartPose, StepError, ToolContext, ToolError,
    parse_args, print_report,
};
use wriggler_swimmer::GaitParams;

/// One rollout of `gait` by `solver` into `sink`, without a progress bar, outside the lake: a failed or
/// interrupted rollout is the step's error.
pub fn rollout_into(
    solver: &mut dyn Solver,
    gait: &GaitParams,
    plan: &RolloutPlan,
    sink: &mut dyn FrameSink,
    interrupt: &Interrupt,
) -> Result<(), StepError> {
    let hidden = indicatif::ProgressBar::hidden();
    match run_rollout(solver, gait, plan, sink, interrupt, &hidden) {
        RolloutEnd::Complete => Ok(()),
        RolloutEnd::Failed(e) => Err(StepError::Solver(e)),
        RolloutEnd::Interrupted => Err(StepError::Interrupted),
    }
}

/// Seconds one rollout of `gait` takes in a fresh solver of `spec` (built before the clock starts), its
/// frames discarded.
pub fn bare_rollout_seconds(
    spec: &SolverSpec,
    gait: &GaitParams,
    plan: &RolloutPlan,
    interrupt: &Interrupt,
) -> Result<f64, StepError> {
    let mut solver = spec.build()?;
    let started = Instant::now();
    rollout_into(
        solver.as_mut(),
        gait,
        plan,
        &mut wriggler_lake::DiscardFrames,
        interrupt,
    )?;
    Ok(started.elapsed().as_secs_f64())
}

/// The median of `values` (the upper one of an even count); NaN for none.
pub fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// What `wriggler bench surrogate` measured.
#[derive(Clone, Debug, Serialize)]
pub struct SurrogateSpeed {
    /// The checkpoints: one clone, or the members of an ensemble.
    pub models: Vec<String>,
    /// The gait (dataset index): the first of the model's test split, as in `analysis/clone-vs-cfd`.
    pub gait: u32,
    /// Rollout length (cycles, from rest).
    pub cycles: f64,
    /// Frames per rollout.
    pub frames: usize,
    /// Seconds per surrogate rollout, one per repetition.
    pub surrogate_seconds: Vec<f64>,
    /// Seconds per CFD rollout (the dataset's solver and settings), one per repetition; empty when not
    /// measured.
    pub cfd_seconds: Vec<f64>,
}

impl SurrogateSpeed {
    /// Median seconds per surrogate rollout.
    pub fn surrogate_median(&self) -> f64 {
        median(&self.surrogate_seconds)
    }

    /// Median CFD seconds over median surrogate seconds; None without CFD repetitions.
    pub fn speed_up(&self) -> Option<f64> {
        (!self.cfd_seconds.is_empty()).then(|| median(&self.cfd_seconds) / self.surrogate_median())
    }
}

/// Bare rollouts of the first test gait of the first model's dataset: `repeats` through the surrogate of
/// `models` (one clone, or an ensemble of them), then `cfd_repeats` through the CFD that made the dataset.
pub fn measure(
    models: &[PathBuf],
    cycles: f64,
    repeats: usize,
    cfd_repeats: usize,
) -> Result<SurrogateSpeed, String> {
    let first = models.first().ok_or("no model to measure")?;
    let (checkpoint, meta) =
        wriggler_clone::checkpoint::read_meta(first).map_err(|e| e.to_string())?;
    let models: Vec<String> = std::iter::once(checkpoint.display().to_string())
        .chain(models[1..].iter().map(|m| m.display().to_string()))
        .collect();
    let dataset = Path::new(&meta.dataset.path);
    let (manifest, _) = Manifest::read(dataset).map_err(|e| e.to_string())?;
    let entry = manifest
        .gaits
        .iter()
        .find(|g| g.split == Some(Split::Test))
        .ok_or_else(|| format!("{}: the test split is empty", dataset.display()))?;
    let plan = RolloutPlan {
        cycles,
        start: StartPose::default(),
    };
    let surrogate = SolverSpec::new(
        "solver/surrogate",
        serde_json::json!({"model": models[0], "ensemble": models[1..]}),
    );
    let interrupt = Interrupt::new();
    let time = |spec: &SolverSpec, n: usize| -> Result<Vec<f64>, String> {
        (0..n)
            .map(|_| {
                bare_rollout_seconds(spec, &entry.params, &plan, &interrupt)
                    .map_err(|e| e.to_string())
            })
            .collect()
    };
    Ok(SurrogateSpeed {
        models,
        gait: entry.index,
        cycles,
        frames: (cycles * manifest.frames_per_cycle).round() as usize,
        surrogate_seconds: time(&surrogate, repeats)?,
        cfd_seconds: time(&manifest.solver, cfd_repeats)?,
    })
}

/// The measurement as a few lines of text.
pub fn format_report(speed: &SurrogateSpeed) -> String {
    let min = speed
        .surrogate_seconds
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    let median = speed.surrogate_median();
    let mut out = format!(
        "{}\ngait {} of the test split, {} cycles from rest, {} frames, solvers alone (frames dropped)\n\
         surrogate: median {:.2} ms, fastest {:.2} ms per rollout of {} ({:.1} us per frame)\n",
        speed.models.join("\n"),
        speed.gait,
        speed.cycles,
        speed.frames,
        1e3 * median,
        1e3 * min,
        speed.surrogate_seconds.len(),
        1e6 * median / speed.frames.max(1) as f64,
    );
    if let Some(ratio) = speed.speed_up() {
        out.push_str(&format!(
            "CFD:       median {:.2} s per rollout of {}\nspeed-up:  {ratio:.0}x (medians)\n",
            self::median(&speed.cfd_seconds),
            speed.cfd_seconds.len(),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The measurement times the first test gait of the model's dataset, once per repetition, and leaves
    /// the CFD out when asked to; the report says what was measured.
    #[test]
    fn measures_the_first_test_gait_per_repetition() {
        let (saved, data) = crate::tests::tiny_clone(false);
        let file = saved.path().join(wriggler_clone::checkpoint::CHECKPOINT);
        let speed = measure(&[file], 0.5, 3, 0).unwrap();
        let first_test = data
            .manifest
            .gaits
            .iter()
            .find(|g| g.split == Some(Split::Test))
            .unwrap();
        assert_eq!(speed.gait, first_test.index);
        assert_eq!(speed.frames, 20, "half a cycle at 40.2 frames per cycle");
        assert_eq!(speed.surrogate_seconds.len(), 3);
        assert!(
            speed
                .surrogate_seconds
                .iter()
                .all(|s| s.is_finite() && *s > 0.0)
        );
        assert!(speed.cfd_seconds.is_empty() && speed.speed_up().is_none());
        let report = format_report(&speed);
        assert!(
            report.contains("us per frame") && !report.contains("speed-up"),
            "{report}"
        );
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert!(median(&[]).is_nan());
    }
}

/// The arguments of `wriggler bench surrogate`.
#[derive(clap::Args)]
struct SpeedArgs {
    /// The checkpoint folder or its checkpoint.json; repeated, an ensemble of the models (their forces
    /// averaged each frame).
    #[arg(long, required = true)]
    model: Vec<PathBuf>,
    /// Rollout length, gait cycles from rest.
    #[arg(long, default_value_t = 3.0)]
    cycles: f64,
    /// Surrogate rollouts; the median counts.
    #[arg(long, default_value_t = 20)]
    repeats: usize,
    /// CFD rollouts of the same gait (0 skips the CFD); the median counts.
    #[arg(long, default_value_t = 1)]
    cfd_repeats: usize,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

fn speed_command() -> clap::Command {
    use clap::Args;
    SpeedArgs::augment_args(clap::Command::new("surrogate")).about(
        "Bare rollouts of a trained clone as `solver/surrogate` (frames dropped): time per rollout and per \
         frame, and against the CFD that made its dataset, on the dataset's first test gait",
    )
}

fn run_speed(matches: &clap::ArgMatches, _: ToolContext<'_>) -> Result<(), ToolError> {
    let args: SpeedArgs = parse_args(matches)?;
    if args.repeats == 0 || !(args.cycles.is_finite() && args.cycles > 0.0) {
        return Err(ToolError::Invalid(
            "--repeats must be at least 1 and --cycles positive".into(),
        ));
    }
    let files: Vec<PathBuf> = args
        .model
        .iter()
        .map(|m| wriggler_clone::checkpoint::checkpoint_file(m))
        .collect();
    let measured = measure(&files, args.cycles, args.repeats, args.cfd_repeats)
        .map_err(|e| ToolError::Failed(format!("{}: {e}", files[0].display())))?;
    print_report(args.json, &measured, || format_report(&measured))
}

wriggler_plugin::register_tool!(Some("bench"), speed_command, run_speed);
