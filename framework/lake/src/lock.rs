//! One writer per run: an advisory lock on `runs/<run>/lock` held while a process runs the run.
//!
//! The lock is `flock`-style ([`std::fs::File::try_lock`]): the kernel releases it when its holder exits,
//! killed or not, so a lock left by a dead process is never mistaken for a live one. The file also holds
//! the holder's pid, host and start time, so a refused second process says who has the run. Different runs
//! have different files and stay concurrent.
//!
//! On a shared file system the lock is as good as the file system's locking: Linux carries `flock` on NFS
//! as a lock of the whole file through the NFS lock manager, so processes on different hosts exclude each
//! other; a mount that refuses locks makes [`Lake::lock_run`] fail with that error (the run does not go on
//! unlocked).

use std::fs::{self, File, OpenOptions};
use std::io::{Read, Seek, Write};
use std::path::PathBuf;

use crate::error::{LakeError, Result};
use crate::layout::Lake;

/// Held while a process runs one run; dropping it (or the process ending) releases the run.
#[derive(Debug)]
pub struct RunLock {
    file: File,
    path: PathBuf,
}

impl RunLock {
    /// The lock file.
    pub fn path(&self) -> &std::path::Path {
        &self.path
    }
}

impl Drop for RunLock {
    fn drop(&mut self) {
        // The holder line is left behind on purpose: only the kernel lock says whether the run is held.
        let _ = self.file.unlock();
    }
}

/// This machine's host name, as the holder line and the run records record it.
pub fn host_name() -> String {
    fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .unwrap_or_else(|| "unknown host".into())
}

impl Lake {
    /// Whether a live process holds the run's lock now (its holder line when it does); the lock is not taken.
    pub fn run_holder(&self, run_id: &str) -> Result<Option<String>> {
        let path = self.run_dir(run_id).join("lock");
        let mut file = match File::open(&path) {
            Ok(file) => file,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(LakeError::Read { path, source }),
        };
        match file.try_lock_shared() {
            Ok(()) => {
                let _ = file.unlock();
                Ok(None)
            }
            Err(fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                Ok(Some(holder.trim().to_string()))
            }
            Err(fs::TryLockError::Error(source)) => Err(LakeError::Read { path, source }),
        }
    }

    /// Takes the run's lock, or fails at once with [`LakeError::RunLocked`] naming the process that holds
    /// it.
    pub fn lock_run(&self, run_id: &str) -> Result<RunLock> {
        let dir = self.run_dir(run_id);
        fs::create_dir_all(&dir).map_err(|source| LakeError::Write {
            path: dir.clone(),
            source,
        })?;
        let path = dir.join("lock");
        let write_err = |source| LakeError::Write {
            path: path.clone(),
            source,
        };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(write_err)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(fs::TryLockError::WouldBlock) => {
                let mut holder = String::new();
                let _ = file.read_to_string(&mut holder);
                return Err(LakeError::RunLocked {
                    run_id: run_id.to_string(),
                    path,
                    holder: holder.trim().to_string(),
                });
            }
            Err(fs::TryLockError::Error(source)) => return Err(write_err(source)),
        }
        let holder = format!(
            "pid {} on {} since {}",
            std::process::id(),
            host_name(),
            chrono::Utc::now().to_rfc3339()
        );
        file.set_len(0).map_err(write_err)?;
        file.rewind().map_err(write_err)?;
        file.write_all(holder.as_bytes()).map_err(write_err)?;
        file.sync_all().map_err(write_err)?;
        Ok(RunLock { file, path })
    }
}
