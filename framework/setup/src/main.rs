//! `cargo wriggler ...`: installs libtorch on first use, then runs the wriggler binary or the test suite.
//!
//! libtorch comes from PyPI's `torch==2.11.0` wheel (the version `tch 0.24` is built for), installed into a
//! virtual environment in a per-user cache folder keyed by the torch version (`$WRIGGLER_CACHE`, else
//! `$XDG_CACHE_HOME/wriggler`, else `~/.cache/wriggler`), so every clone and CI run on the machine shares
//! one install. The repository's `.wriggler/libtorch` link points at it; `.cargo/config.toml` hands that
//! path to `torch-sys` as `LIBTORCH`, so plain `cargo build` works once this has run.
//!
//! - `cargo wriggler test [ARGS]`: the whole test suite (`cargo test --workspace`), with
//!   `WRIGGLER_RERUN_PYTHON` set to a Python that has `rerun-sdk` of the `rerun` crate's version (installed
//!   the same way, on first use), which the recording tests read .rrd files back with.
//! - `cargo wriggler lint`: `cargo fmt --check` and `cargo clippy -D warnings` over the workspace.
//! - `cargo wriggler ARGS`: `wriggler ARGS`, built in release mode.

use std::env;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};

const TORCH_VERSION: &str = "2.11.0";
/// The `rerun` crate's version (Cargo.toml pins it): recordings are read back with the same SDK.
const RERUN_SDK_VERSION: &str = "0.36.3";

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(message) => {
            eprintln!("wriggler-setup: {message}");
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<ExitCode, String> {
    let args: Vec<String> = env::args().skip(1).collect();
    // `cargo run` names the package's folder at run time too; the path compiled in is that of whichever
    // checkout built this binary first, and checkouts sharing one target folder would run each other's.
    let manifest_dir = env::var_os("CARGO_MANIFEST_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    let repo = manifest_dir.join("../..");
    let repo = repo
        .canonicalize()
        .map_err(|e| format!("cannot find the repository at {}: {e}", repo.display()))?;
    let torch = ensure_libtorch()?;
    link_libtorch(&repo, &torch)?;

    let cargo = env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let lib = torch.join("lib");
    let ld_path = match env::var("LD_LIBRARY_PATH") {
        Ok(old) if !old.is_empty() => format!("{}:{old}", lib.display()),
        _ => lib.display().to_string(),
    };
    let cargo_cmd = |cargo_args: &[&str], extra: &[String]| {
        let mut cmd = Command::new(&cargo);
        for (name, _) in env::vars_os() {
            if name.to_str().is_some_and(set_by_cargo_run) {
                cmd.env_remove(name);
            }
        }
        cmd.current_dir(&repo)
            .args(cargo_args)
            .args(extra)
            // The install's own path, the same for every clone on the machine, so that CI's shared target
            // folder stays valid across clones. (Plain `cargo` gets the clone's link from .cargo/config.toml:
            // alternating the two rebuilds everything that depends on torch-sys.)
            .env("LIBTORCH", &torch)
            .env("LD_LIBRARY_PATH", &ld_path);
        cmd
    };
    let status = |mut cmd: Command| -> Result<bool, String> {
        cmd.status()
            .map(|s| s.success())
            .map_err(|e| format!("cannot run cargo: {e}"))
    };
    let ok = match args.first().map(String::as_str) {
        Some("test") => {
            let mut cmd = cargo_cmd(&["test", "--workspace"], &args[1..]);
            cmd.env("WRIGGLER_RERUN_PYTHON", ensure_rerun_sdk()?);
            status(cmd)?
        }
        Some("lint") => {
            status(cargo_cmd(&["fmt", "--all", "--check"], &[]))?
                && status(cargo_cmd(
                    &[
                        "clippy",
                        "--workspace",
                        "--all-targets",
                        "--",
                        "-D",
                        "warnings",
                    ],
                    &[],
                ))?
        }
        _ => {
            // The user's paths are relative to where they typed the command, not the repository.
            let mut cmd = cargo_cmd(
                &[
                    "run",
                    "--quiet",
                    "--release",
                    "--package",
                    "wriggler",
                    "--manifest-path",
                ],
                &[],
            );
            cmd.arg(repo.join("Cargo.toml")).arg("--").args(&args);
            cmd.current_dir(env::current_dir().map_err(|e| format!("no current directory: {e}"))?);
            status(cmd)?
        }
    };
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// Whether `cargo run` set the variable `name` for this binary (its package's manifest path and metadata).
/// They must not reach the cargo this runs: cargo compares the variables that build scripts watch
/// (`rerun-if-env-changed`) with its own environment, and `ring`'s build script watches
/// `CARGO_MANIFEST_DIR`, so the checkout's path leaking through made every checkout sharing the target folder
/// rebuild `ring` and all that depends on it (`polars` among them) for itself.
fn set_by_cargo_run(name: &str) -> bool {
    name.starts_with("CARGO_MANIFEST_")
        || name.starts_with("CARGO_PKG_")
        || matches!(
            name,
            "CARGO_CRATE_NAME" | "CARGO_BIN_NAME" | "CARGO_PRIMARY_PACKAGE"
        )
}

fn cache_root() -> Result<PathBuf, String> {
    if let Ok(dir) = env::var("WRIGGLER_CACHE") {
        return Ok(PathBuf::from(dir));
    }
    if let Ok(dir) = env::var("XDG_CACHE_HOME") {
        return Ok(PathBuf::from(dir).join("wriggler"));
    }
    let home = env::var("HOME")
        .map_err(|_| "HOME is not set; set WRIGGLER_CACHE to a cache folder".to_string())?;
    Ok(PathBuf::from(home).join(".cache/wriggler"))
}

/// The `torch` package folder (with `include/` and `lib/`), installing it if needed.
fn ensure_libtorch() -> Result<PathBuf, String> {
    let venv = ensure_venv(
        &format!("torch-{TORCH_VERSION}"),
        &format!("torch=={TORCH_VERSION}"),
        "libtorch (about 4.6 GB)",
    )?;
    find_torch(&venv).ok_or_else(|| {
        format!(
            "torch {TORCH_VERSION} is not in {}: delete that folder and run again",
            venv.display()
        )
    })
}

/// The Python of a virtual environment holding the Rerun SDK of the version wriggler writes .rrd files with:
/// the test suite reads its recordings back with it, as a reader independent of the writer.
fn ensure_rerun_sdk() -> Result<PathBuf, String> {
    let venv = ensure_venv(
        &format!("rerun-sdk-{RERUN_SDK_VERSION}"),
        &format!("rerun-sdk=={RERUN_SDK_VERSION}"),
        "the Rerun SDK (about 150 MB), to read recordings back in the tests",
    )?;
    Ok(venv.join("bin/python"))
}

/// A virtual environment `<cache>/<name>` with `requirement` installed from PyPI, created on first use; a
/// marker file records that the install finished, so an interrupted install is redone.
fn ensure_venv(name: &str, requirement: &str, what: &str) -> Result<PathBuf, String> {
    let venv = cache_root()?.join(name);
    let marker = venv.join(".wriggler-complete");
    if marker.exists() {
        return Ok(venv);
    }
    eprintln!(
        "wriggler-setup: installing {what} from PyPI ({requirement}) into {} -- first use only",
        venv.display()
    );
    let python = ["python3", "python"]
        .into_iter()
        .find(|p| {
            Command::new(p)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
        .ok_or_else(|| {
            format!("python3 is needed to install {requirement} from PyPI, and none was found")
        })?;
    if !venv.join("bin/pip").exists() {
        run_checked(
            Command::new(python).args(["-m", "venv"]).arg(&venv),
            "create the virtual environment",
        )?;
    }
    run_checked(
        Command::new(venv.join("bin/pip"))
            .args([
                "install",
                "--disable-pip-version-check",
                "--progress-bar",
                "off",
            ])
            .arg(requirement),
        &format!("install {requirement} from PyPI"),
    )?;
    std::fs::write(&marker, requirement)
        .map_err(|e| format!("cannot write {}: {e}", marker.display()))?;
    Ok(venv)
}

fn find_torch(venv: &Path) -> Option<PathBuf> {
    let lib = std::fs::read_dir(venv.join("lib")).ok()?;
    lib.filter_map(Result::ok)
        .map(|e| e.path().join("site-packages/torch"))
        .find(|t| t.join("lib/libtorch_cpu.so").exists() && t.join("include").exists())
}

fn run_checked(cmd: &mut Command, what: &str) -> Result<(), String> {
    let status = cmd.status().map_err(|e| format!("cannot {what}: {e}"))?;
    if status.success() {
        Ok(())
    } else {
        Err(format!("could not {what} ({status})"))
    }
}

/// Points `<repo>/.wriggler/libtorch` at the installed torch package.
fn link_libtorch(repo: &Path, torch: &Path) -> Result<(), String> {
    let dir = repo.join(".wriggler");
    let link = dir.join("libtorch");
    if std::fs::read_link(&link).is_ok_and(|target| target == torch) {
        return Ok(());
    }
    std::fs::create_dir_all(&dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(torch, &link)
        .map_err(|e| format!("cannot link {}: {e}", link.display()))
}

#[cfg(test)]
mod tests {
    use super::set_by_cargo_run;

    /// The package's own variables are dropped; the user's cargo settings and cargo's path are kept.
    #[test]
    fn only_the_variables_of_the_run_package_are_dropped() {
        for name in [
            "CARGO_MANIFEST_DIR",
            "CARGO_MANIFEST_PATH",
            "CARGO_PKG_NAME",
            "CARGO_CRATE_NAME",
        ] {
            assert!(set_by_cargo_run(name), "{name}");
        }
        for name in [
            "CARGO",
            "CARGO_HOME",
            "CARGO_TARGET_DIR",
            "CARGO_TERM_COLOR",
            "LIBTORCH",
        ] {
            assert!(!set_by_cargo_run(name), "{name}");
        }
    }
}
