//! Where everything lives in a lake folder, and the atomic primitives that write there.
//!
//! ```text
//! <root>/runs/<run_id>/...                                   run records (JSON, written by the pipeline)
//! <root>/mcap/run=<run_id>/<rollout_id>.mcap                 one recording per rollout
//! <root>/tables/<table>/run=<run_id>/shard=<n>/<stem>.parquet  hive-partitioned tables
//! <root>/cache/<kind>/<hash>.json                            content-addressed cache entries
//! <root>/reports/<target>/, <root>/views/<target>.rrd        default outputs of `wriggler report` / `view`
//! ```

use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use arrow::record_batch::RecordBatch;
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::WriterProperties;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::error::{LakeError, Result};

/// Most rows one Parquet row group holds; keeps readers' memory bounded on long rollouts.
pub const MAX_ROW_GROUP_ROWS: usize = 64 * 1024;

/// Parquet key-value metadata key naming the table a file belongs to.
pub const META_TABLE: &str = "wriggler.table";
/// Parquet key-value metadata key naming the run a file belongs to.
pub const META_RUN: &str = "wriggler.run";
/// Parquet key-value metadata key holding the configuration hash of what produced a file.
pub const META_CONFIG_HASH: &str = "wriggler.config_hash";

/// Distinguishes temporary files of concurrent writers within one process.
static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A lake folder, opened for writing or for reading only.
#[derive(Clone, Debug)]
pub struct Lake {
    root: PathBuf,
    read_only: bool,
}

impl Lake {
    /// Where a command's output for `target` (a run id or a `*` pattern) goes by default:
    /// `<root>/<kind>/<target>` with `*` and `/` as `_` (`kind` is e.g. `reports` or `views`).
    pub fn output_path(root: &Path, kind: &str, target: &str) -> PathBuf {
        root.join(kind).join(target.replace(['*', '/'], "_"))
    }

    /// Opens (creating if missing) a lake for writing.
    ///
    /// Writability is checked by really writing and removing a probe file, because
    /// permission bits lie (root ignores them; read-only mounts ignore them the other way).
    pub fn open(root: impl Into<PathBuf>) -> Result<Lake> {
        let root = root.into();
        if root.exists() && !root.is_dir() {
            return Err(LakeError::NotAFolder { path: root });
        }
        fs::create_dir_all(&root).map_err(|source| LakeError::CreateFolder {
            path: root.clone(),
            source,
        })?;
        let probe = root.join(temp_name(".write-probe"));
        let probed = File::create(&probe).and_then(|mut f| f.write_all(b"probe"));
        let _ = fs::remove_file(&probe);
        probed.map_err(|source| LakeError::NotWritable {
            path: root.clone(),
            source,
        })?;
        Ok(Lake {
            root,
            read_only: false,
        })
    }

    /// Opens an existing lake for reading only; the folder must exist.
    pub fn open_read_only(root: impl Into<PathBuf>) -> Result<Lake> {
        let root = root.into();
        match fs::metadata(&root) {
            Ok(m) if m.is_dir() => Ok(Lake {
                root,
                read_only: true,
            }),
            Ok(_) => Err(LakeError::NotAFolder { path: root }),
            Err(e) if e.kind() == io::ErrorKind::NotFound => Err(LakeError::Missing { path: root }),
            Err(source) => Err(LakeError::Read { path: root, source }),
        }
    }

    /// The lake folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Whether the lake was opened with [`Lake::open_read_only`].
    pub fn is_read_only(&self) -> bool {
        self.read_only
    }

    /// `root/runs/<run_id>`: the folder holding a run's records.
    pub fn run_dir(&self, run_id: &str) -> PathBuf {
        self.root.join("runs").join(run_id)
    }

    /// `root/mcap/run=<run_id>`: the folder holding a run's recordings.
    pub fn mcap_dir(&self, run_id: &str) -> PathBuf {
        self.root.join("mcap").join(format!("run={run_id}"))
    }

    /// `root/mcap/run=<run_id>/<rollout_id>.mcap`: a finished rollout's recording.
    pub fn mcap_path(&self, run_id: &str, rollout_id: &str) -> PathBuf {
        self.mcap_dir(run_id).join(format!("{rollout_id}.mcap"))
    }

    /// `root/tables/<table>`: every file of one table.
    pub fn table_root(&self, table: &str) -> PathBuf {
        self.root.join("tables").join(table)
    }

    /// `root/tables/<table>/run=<run_id>/shard=<shard>`: one hive partition of a table.
    pub fn table_dir(&self, table: &str, run_id: &str, shard: u32) -> PathBuf {
        self.table_root(table)
            .join(format!("run={run_id}"))
            .join(format!("shard={shard}"))
    }

    /// `root/cache/<kind>/<hash>.json`: one cache entry.
    pub fn cache_path(&self, kind: &str, hash: &str) -> PathBuf {
        self.root
            .join("cache")
            .join(kind)
            .join(format!("{hash}.json"))
    }

    /// Fails with [`LakeError::ReadOnly`] naming `path` when the lake may not be written.
    pub fn ensure_writable(&self, path: &Path) -> Result<()> {
        if self.read_only {
            return Err(LakeError::ReadOnly {
                path: path.to_path_buf(),
            });
        }
        Ok(())
    }

    /// Serialises `value` to pretty JSON under a temporary name in the same folder, fsyncs it
    /// and renames it over `path`, so readers see the old or the new file, never half of one.
    pub fn write_json_atomic(path: &Path, value: &impl Serialize) -> Result<()> {
        let mut bytes =
            serde_json::to_vec_pretty(value).map_err(|source| LakeError::SerializeJson {
                path: path.to_path_buf(),
                source,
            })?;
        bytes.push(b'\n');
        Self::write_bytes_atomic(path, &bytes)
    }

    /// Writes `bytes` to `path` through a temporary file and a rename, so that readers see the old
    /// file or the new one, never a torn one.
    pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
        let dir = parent_of(path);
        create_dir(&dir)?;
        let tmp = dir.join(temp_name(&file_name_of(path)));
        let written = (|| {
            let mut f = File::create(&tmp)?;
            f.write_all(bytes)?;
            f.sync_all()?;
            fs::rename(&tmp, path)
        })();
        if let Err(source) = written {
            let _ = fs::remove_file(&tmp);
            return Err(LakeError::Write {
                path: path.to_path_buf(),
                source,
            });
        }
        sync_dir(&dir);
        Ok(())
    }

    /// Writes an analysis step's Markdown report to `runs/<run>/reports/<step>.md` (atomically) and returns
    /// its path.
    pub fn write_report(&self, run_id: &str, step_id: &str, markdown: &str) -> Result<PathBuf> {
        let path = self
            .run_dir(run_id)
            .join("reports")
            .join(format!("{step_id}.md"));
        self.ensure_writable(&path)?;
        Self::write_bytes_atomic(&path, markdown.as_bytes())?;
        Ok(path)
    }

    /// Reads a JSON file: `None` if it does not exist, an error naming it if it is corrupt.
    pub fn read_json<T: DeserializeOwned>(path: &Path) -> Result<Option<T>> {
        let bytes = match fs::read(path) {
            Ok(b) => b,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(None),
            Err(source) => {
                return Err(LakeError::Read {
                    path: path.to_path_buf(),
                    source,
                });
            }
        };
        serde_json::from_slice(&bytes)
            .map(Some)
            .map_err(|source| LakeError::CorruptJson {
                path: path.to_path_buf(),
                source,
            })
    }

    /// Writes one Parquet file `table_dir(table, run_id, shard)/<file_stem>.parquet`.
    ///
    /// Zstd-compressed, row groups of at most [`MAX_ROW_GROUP_ROWS`] rows, key-value metadata
    /// [`META_TABLE`], [`META_RUN`] and the pairs in `meta`. The file appears atomically
    /// (temporary name, fsync, link into place) and an existing file is never overwritten:
    /// that is an error. `run` and `shard` must not be columns of `batch`: they come from the
    /// partition folders.
    pub fn write_table(
        &self,
        table: &str,
        run_id: &str,
        shard: u32,
        file_stem: &str,
        batch: &RecordBatch,
        meta: &[(String, String)],
    ) -> Result<PathBuf> {
        let dir = self.table_dir(table, run_id, shard);
        let path = dir.join(format!("{file_stem}.parquet"));
        self.ensure_writable(&path)?;
        check_name("table name", table, &path)?;
        check_name("run id", run_id, &path)?;
        check_name("file stem", file_stem, &path)?;
        for reserved in ["run", "shard"] {
            if batch.schema().column_with_name(reserved).is_some() {
                return Err(LakeError::InvalidName {
                    what: "column",
                    name: reserved.to_string(),
                    path,
                    reason: "`run` and `shard` come from the partition folders and cannot also be columns",
                });
            }
        }
        if path.exists() {
            return Err(LakeError::AlreadyExists { path });
        }
        create_dir(&dir)?;

        let mut kv = vec![
            KeyValue::new(META_TABLE.to_string(), table.to_string()),
            KeyValue::new(META_RUN.to_string(), run_id.to_string()),
        ];
        kv.extend(
            meta.iter()
                .map(|(k, v)| KeyValue::new(k.clone(), v.clone())),
        );
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::default()))
            .set_max_row_group_row_count(Some(MAX_ROW_GROUP_ROWS))
            .set_key_value_metadata(Some(kv))
            .build();

        // The temporary name starts with '.', which table scans skip, so a half-written
        // file is never queried.
        let tmp = dir.join(temp_name(&format!("{file_stem}.parquet")));
        let result = write_parquet(&tmp, batch, props, &path);
        if let Err(e) = result {
            let _ = fs::remove_file(&tmp);
            return Err(e);
        }
        let placed = place_without_overwrite(&tmp, &path);
        let _ = fs::remove_file(&tmp);
        placed?;
        sync_dir(&dir);
        Ok(path)
    }
}

/// Writes `batch` to `tmp` and fsyncs it; errors name `path`, the file the user will look for.
fn write_parquet(
    tmp: &Path,
    batch: &RecordBatch,
    props: WriterProperties,
    path: &Path,
) -> Result<()> {
    let file = File::create(tmp).map_err(|source| LakeError::Write {
        path: path.to_path_buf(),
        source,
    })?;
    let wrap = |source| LakeError::WriteParquet {
        path: path.to_path_buf(),
        source,
    };
    let mut writer =
        ArrowWriter::try_new(file, Arc::clone(&batch.schema()), Some(props)).map_err(wrap)?;
    writer.write(batch).map_err(wrap)?;
    let file = writer.into_inner().map_err(wrap)?;
    file.sync_all().map_err(|source| LakeError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Moves `tmp` to `path` unless `path` exists; a hard link is the atomic no-clobber rename.
fn place_without_overwrite(tmp: &Path, path: &Path) -> Result<()> {
    match fs::hard_link(tmp, path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => Err(LakeError::AlreadyExists {
            path: path.to_path_buf(),
        }),
        // Some filesystems cannot hard-link; there a check-then-rename is the best available.
        Err(_) => {
            if path.exists() {
                return Err(LakeError::AlreadyExists {
                    path: path.to_path_buf(),
                });
            }
            fs::rename(tmp, path).map_err(|source| LakeError::Write {
                path: path.to_path_buf(),
                source,
            })
        }
    }
}

/// Rejects names that would escape their folder, collide with hive partitioning or hide.
pub(crate) fn check_name(what: &'static str, name: &str, path: &Path) -> Result<()> {
    let reason = if name.is_empty() {
        Some("it is empty")
    } else if name.starts_with('.') {
        Some("it starts with '.', which marks temporary files")
    } else if name.contains(['/', '\\']) {
        Some("it contains a path separator")
    } else if name.contains(['=', '%', '*', '?', '[', ']']) {
        Some("it contains one of = % * ? [ ], which break hive partitions and globs")
    } else if name.chars().any(char::is_control) {
        Some("it contains a control character")
    } else {
        None
    };
    match reason {
        Some(reason) => Err(LakeError::InvalidName {
            what,
            name: name.to_string(),
            path: path.to_path_buf(),
            reason,
        }),
        None => Ok(()),
    }
}

/// `.<base>.tmp-<pid>-<n>`: unique per process and call, hidden from table scans.
pub(crate) fn temp_name(base: &str) -> String {
    let n = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    format!(".{base}.tmp-{}-{n}", std::process::id())
}

/// Creates `dir` and its parents, naming it on failure.
pub(crate) fn create_dir(dir: &Path) -> Result<()> {
    fs::create_dir_all(dir).map_err(|source| LakeError::CreateFolder {
        path: dir.to_path_buf(),
        source,
    })
}

/// The folder a file lives in (`.` for a bare file name).
pub(crate) fn parent_of(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

fn file_name_of(path: &Path) -> String {
    path.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "file".to_string())
}

/// Makes a rename durable; best effort, since some filesystems refuse to open folders.
pub(crate) fn sync_dir(dir: &Path) {
    if let Ok(d) = OpenOptions::new().read(true).open(dir) {
        let _ = d.sync_all();
    }
}

/// The values of the string column `column` of the Parquet file `path` (an absent column reads as none).
pub fn read_string_column(path: &Path, column: &str) -> Result<Vec<Option<String>>> {
    use arrow::array::{Array, StringArray};
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let corrupt = |message: String| LakeError::CorruptParquet {
        path: path.to_path_buf(),
        message,
    };
    let file = File::open(path).map_err(|source| LakeError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .and_then(|b| b.build())
        .map_err(|e| corrupt(e.to_string()))?;
    let mut out = Vec::new();
    for batch in reader {
        let batch = batch.map_err(|e| corrupt(e.to_string()))?;
        let Some(values) = batch.column_by_name(column) else {
            continue;
        };
        let values = values
            .as_any()
            .downcast_ref::<StringArray>()
            .ok_or_else(|| corrupt(format!("column {column} is not a string column")))?;
        out.extend(
            (0..values.len()).map(|i| values.is_valid(i).then(|| values.value(i).to_string())),
        );
    }
    Ok(out)
}
