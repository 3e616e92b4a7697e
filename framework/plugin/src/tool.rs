//! Commands a plugin crate adds to the `wriggler` binary: benchmarks, parity checks, the report. Each is
//! registered with [`register_tool!`] from the crate that implements it, so the command-line front end runs
//! whatever is linked and names none of them.

use std::path::Path;

/// What a tool may touch when it runs.
#[derive(Clone, Copy, Debug)]
pub struct ToolContext<'a> {
    /// The lake folder given with `--lake` (it may not exist yet).
    pub lake: &'a Path,
}

/// Why a tool failed; the binary's exit code follows it.
#[derive(Debug, thiserror::Error)]
pub enum ToolError {
    /// The arguments or the input they name are wrong (exit code 2).
    #[error("{0}")]
    Invalid(String),
    /// The work itself failed (exit code 1).
    #[error("{0}")]
    Failed(String),
}

/// One command of a plugin crate.
pub struct Tool {
    /// `None`: a top-level subcommand (`wriggler report`); `Some(group)`: one under `wriggler <group>`
    /// (`wriggler bench lbm`).
    pub group: Option<&'static str>,
    /// The command's name, help and arguments (clap).
    pub command: fn() -> clap::Command,
    /// Runs it on the parsed arguments of [`Tool::command`].
    pub run: fn(&clap::ArgMatches, ToolContext<'_>) -> Result<(), ToolError>,
    /// The crate that registered it (`CARGO_PKG_NAME`).
    pub crate_name: &'static str,
}

inventory::collect!(Tool);

impl Tool {
    /// The command's name.
    pub fn name(&self) -> String {
        (self.command)().get_name().to_string()
    }
}

/// Every linked tool, sorted by group and name.
pub fn tools() -> Vec<&'static Tool> {
    let mut all: Vec<&'static Tool> = inventory::iter::<Tool>.into_iter().collect();
    all.sort_by_key(|t| (t.group, t.name()));
    all
}

/// Parses a tool's arguments into their typed struct, as an [`ToolError::Invalid`] when they do not fit.
pub fn parse_args<A: clap::FromArgMatches>(matches: &clap::ArgMatches) -> Result<A, ToolError> {
    A::from_arg_matches(matches).map_err(|e| ToolError::Invalid(e.to_string()))
}

/// Prints a measurement: `value` as pretty JSON when `json`, else the text `report` gives.
pub fn print_report<T: serde::Serialize>(
    json: bool,
    value: &T,
    report: impl FnOnce() -> String,
) -> Result<(), ToolError> {
    if json {
        let text = serde_json::to_string_pretty(value)
            .map_err(|e| ToolError::Failed(format!("serialising: {e}")))?;
        println!("{text}");
    } else {
        print!("{}", report());
    }
    Ok(())
}

/// Registers a tool from the crate that implements it: `register_tool!(group, command_fn, run_fn)`, with
/// `group` `None` or `Some("bench")`.
#[macro_export]
macro_rules! register_tool {
    ($group:expr, $command:expr, $run:expr) => {
        $crate::inventory::submit! {
            $crate::Tool {
                group: $group,
                command: $command,
                run: $run,
                crate_name: env!("CARGO_PKG_NAME"),
            }
        }
    };
}
