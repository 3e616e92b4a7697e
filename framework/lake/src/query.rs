//! SQL over the lake's tables with polars, and rendering of query results as text.
//!
//! Each table `tables/<name>/run=<run>/shard=<n>/*.parquet` is scanned with hive
//! partitioning, so `run` (string) and `shard` (u32) are columns of every table.

use std::collections::BTreeSet;
use std::fmt::Write as _;
use std::fs::{self, File};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use polars::prelude::*;
use polars::sql::{SQLContext, extract_table_identifiers};

use crate::error::{LakeError, Result};
use crate::layout::Lake;

/// The `error_unit` of `surrogate_accuracy` rows whose error is a fraction of the CFD's value.
pub const RELATIVE_ERROR: &str = "relative";

/// An error of `surrogate_accuracy` as text by its `error_unit`: a [`RELATIVE_ERROR`] in percent, any other
/// unit (`rad`) named after the number, no unit (rows written before the column) the bare number.
pub fn format_error(error: f64, unit: &str) -> String {
    match unit {
        RELATIVE_ERROR => format!("{:.1}%", 100.0 * error),
        "" => format!("{error:.3}"),
        unit => format!("{error:.3} {unit}"),
    }
}

/// How [`format_frame`] renders a result.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputFormat {
    /// An aligned text table with every row and column (for terminals).
    Table,
    /// RFC 4180 CSV with a header row; nulls are empty fields.
    Csv,
    /// A JSON array of one object per row; nulls and non-finite numbers are `null`.
    Json,
}

/// A table of the lake and how many files it has.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TableInfo {
    /// Table name (folder under `tables/`).
    pub name: String,
    /// What a row is; "(undocumented)" for tables no linked crate registered ([`tables`]).
    pub description: &'static str,
    /// Parquet files it holds.
    pub files: usize,
}

/// A table and what one of its rows is. The crate that writes a table registers it with
/// [`register_table!`](crate::register_table), so that `wriggler tables` lists it while the lake names only
/// its own.
#[derive(Clone, Copy, Debug)]
pub struct TableDoc {
    /// Table name (folder under `tables/`).
    pub name: &'static str,
    /// What a row is.
    pub description: &'static str,
    /// Columns (all strings) the table gained after lakes had been written without them: a scan that
    /// checks the footers declares them, so that files written before read them as null and the views and
    /// reports that name them work on any lake.
    pub added_columns: &'static [&'static str],
    /// The crate that registered it (`CARGO_PKG_NAME`).
    pub crate_name: &'static str,
    /// The columns its writer writes (without `run` and `shard`, which come from the partition folders),
    /// from the same code that builds its rows, so that a lake where nothing has written the table yet
    /// still answers a query of it: zero rows, the right columns.
    pub schema: fn() -> arrow::datatypes::SchemaRef,
}

inventory::collect!(TableDoc);
inventory::collect!(View);

/// Registers a table from the crate that writes it:
/// `register_table!("my_table", "one row per ...", schema = my_table_schema)`, where `my_table_schema` is a
/// `fn() -> SchemaRef` giving the columns the writer writes; with `added_columns = ["attempt"]` after it for
/// columns older lakes lack.
#[macro_export]
macro_rules! register_table {
    ($name:expr, $description:expr, schema = $schema:expr) => {
        $crate::register_table!($name, $description, schema = $schema, added_columns = []);
    };
    ($name:expr, $description:expr, schema = $schema:expr, added_columns = [$($column:expr),* $(,)?]) => {
        $crate::inventory::submit! {
            $crate::TableDoc {
                name: $name,
                description: $description,
                added_columns: &[$($column),*],
                crate_name: env!("CARGO_PKG_NAME"),
                schema: $schema,
            }
        }
    };
}

/// Registers a [`View`] from the crate whose tables it reads.
#[macro_export]
macro_rules! register_view {
    ($view:expr) => {
        $crate::inventory::submit! { $view }
    };
}

/// Every registered table, sorted by name.
pub fn tables() -> Vec<&'static TableDoc> {
    let mut all: Vec<&'static TableDoc> = inventory::iter::<TableDoc>.into_iter().collect();
    all.sort_by_key(|t| t.name);
    all
}

/// Every registered view, sorted by name.
pub fn views() -> Vec<&'static View> {
    let mut all: Vec<&'static View> = inventory::iter::<View>.into_iter().collect();
    all.sort_by_key(|v| v.name);
    all
}

register_table!(
    "rollouts",
    "one row per rollout: identity, solver, gait p01..p12, status and reason, frames, displacement, heading change, mean speed, wall time, MCAP path, solver_setup (JSON)",
    schema = crate::table::rollouts_schema
);
register_table!(
    "frames",
    "one row per recorded frame of a rollout: time, centre-of-mass position and velocity, heading, speed, net force, torque",
    schema = crate::table::frames_schema
);
register_table!(
    "runs",
    "one row per attempt at a run: pipeline, config hash, git revision, seed, status, timestamps, overrides as typed, this run's sweep values",
    schema = crate::table::runs_schema,
    added_columns = ["assignments"]
);
register_table!(
    "steps",
    "one row per step of an attempt: plugin, step hash, status, cached or not, wall time",
    schema = crate::table::steps_schema
);

/// A ready-made view: a named query over the tables that [`sql`] registers like a table.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct View {
    /// Name to use in `FROM`.
    pub name: &'static str,
    /// What a row is.
    pub description: &'static str,
    /// The tables it reads (all must have files for the view to exist).
    pub tables: &'static [&'static str],
    /// Its query.
    pub query: &'static str,
}

register_view!(View {
    name: "run_summary",
    description: "one row per run (latest attempt): pipeline, status, times, rollouts, failed rollouts, best and mean displacement",
    tables: &["runs", "rollouts"],
    query: "SELECT r.run, r.pipeline, r.status, r.started_at, r.finished_at, \
            COALESCE(o.rollouts, 0) AS rollouts, COALESCE(o.failed, 0) AS failed, \
            o.best_displacement, o.mean_displacement \
            FROM (SELECT runs.* FROM runs JOIN (SELECT run, max(attempt) AS last FROM runs GROUP BY run) a \
                  ON runs.run = a.run AND runs.attempt = a.last) r \
            LEFT JOIN (SELECT run, count(*) AS rollouts, \
                       sum(CASE WHEN status = 'complete' THEN 0 ELSE 1 END) AS failed, \
                       max(displacement) AS best_displacement, avg(displacement) AS mean_displacement \
                       FROM rollouts GROUP BY run) o ON r.run = o.run \
            ORDER BY r.started_at",
});

const UNDOCUMENTED: &str = "(undocumented)";

fn read_dir_sorted(dir: &Path) -> Result<Vec<(String, PathBuf, bool)>> {
    let entries = match fs::read_dir(dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(LakeError::Read {
                path: dir.to_path_buf(),
                source,
            });
        }
    };
    let mut out = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|source| LakeError::Read {
            path: dir.to_path_buf(),
            source,
        })?;
        let path = entry.path();
        let is_dir = path.is_dir();
        out.push((
            entry.file_name().to_string_lossy().into_owned(),
            path,
            is_dir,
        ));
    }
    out.sort();
    Ok(out)
}

/// The Parquet files of a table, sorted: `run=*/shard=*/*.parquet`, skipping hidden
/// (temporary) files and anything outside the partition layout.
pub fn table_files(lake: &Lake, table: &str) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for (run, run_path, is_dir) in read_dir_sorted(&lake.table_root(table))? {
        if !is_dir || !run.starts_with("run=") {
            continue;
        }
        for (shard, shard_path, is_dir) in read_dir_sorted(&run_path)? {
            if !is_dir || !shard.starts_with("shard=") {
                continue;
            }
            for (name, path, is_dir) in read_dir_sorted(&shard_path)? {
                if !is_dir && !name.starts_with('.') && name.ends_with(".parquet") {
                    files.push(path);
                }
            }
        }
    }
    Ok(files)
}

/// Every documented table (with 0 files if it has none yet), then any other table folder.
pub fn list_tables(lake: &Lake) -> Result<Vec<TableInfo>> {
    let mut out = Vec::new();
    let documented = tables();
    for table in &documented {
        out.push(TableInfo {
            name: table.name.to_string(),
            description: table.description,
            files: table_files(lake, table.name)?.len(),
        });
    }
    for (name, _, is_dir) in read_dir_sorted(&lake.root().join("tables"))? {
        if is_dir && !name.starts_with('.') && !documented.iter().any(|t| t.name == name) {
            let files = table_files(lake, &name)?.len();
            out.push(TableInfo {
                name,
                description: UNDOCUMENTED,
                files,
            });
        }
    }
    Ok(out)
}

/// The statements a query may start with: reads. Anything else (`DROP`, `COPY`, `CREATE`, ...) would act
/// only on the in-memory SQL context, never on the lake, so it is refused rather than reported as done.
const READ_STATEMENTS: &[&str] = &["SELECT", "WITH", "SHOW", "EXPLAIN", "DESCRIBE", "("];

fn check_read_only(lake: &Lake, query: &str) -> Result<()> {
    let first = query
        .split_whitespace()
        .next()
        .unwrap_or_default()
        .to_ascii_uppercase();
    if first.is_empty() {
        return Err(query_error(lake, "the query is empty"));
    }
    if READ_STATEMENTS.iter().any(|k| first.starts_with(k)) {
        return Ok(());
    }
    Err(query_error(
        lake,
        format!(
            "`{first}` is not a read: `wriggler query` runs SELECT, WITH, SHOW, EXPLAIN or DESCRIBE \
             statements and never changes the lake (its files are the tables; remove a run's partition \
             folders to drop its rows)"
        ),
    ))
}

fn query_error(lake: &Lake, e: impl std::fmt::Display) -> LakeError {
    LakeError::Query {
        root: lake.root().to_path_buf(),
        message: e.to_string(),
    }
}

/// The column types of every file of a table, merged: a column missing from some files
/// (added by a later version) reads as null there. Reads only the files' footers, and is
/// where a corrupt file is caught and named.
/// Refuses a Parquet file that the lake did not write for `table` (dropped in by hand, or moved from
/// another table): its rows would otherwise be merged in as nulls.
fn check_written_for(path: &Path, table: &str) -> Result<()> {
    use parquet::file::reader::{FileReader, SerializedFileReader};
    let file = File::open(path).map_err(|source| LakeError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let reader = SerializedFileReader::new(file).map_err(|e| LakeError::CorruptParquet {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let written_for = reader
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .into_iter()
        .flatten()
        .find(|kv| kv.key == crate::layout::META_TABLE)
        .and_then(|kv| kv.value.clone());
    match written_for {
        Some(t) if t == table => Ok(()),
        found => Err(LakeError::ForeignFile {
            path: path.to_path_buf(),
            table: table.to_string(),
            found: found.map_or("no wriggler table metadata".into(), |t| {
                format!("written for table {t}")
            }),
        }),
    }
}

fn union_schema(table: &str, files: &[PathBuf]) -> Result<Schema> {
    let mut union = Schema::default();
    for path in files {
        check_written_for(path, table)?;
        let file = File::open(path).map_err(|source| LakeError::Read {
            path: path.clone(),
            source,
        })?;
        let arrow_schema =
            ParquetReader::new(file)
                .schema()
                .map_err(|e| LakeError::CorruptParquet {
                    path: path.clone(),
                    message: e.to_string(),
                })?;
        for (name, dtype) in Schema::from_arrow_schema(&arrow_schema).iter() {
            match union.get(name) {
                None => {
                    union.with_column(name.clone(), dtype.clone());
                }
                Some(seen) if seen == dtype => {}
                Some(seen) => {
                    return Err(LakeError::SchemaConflict {
                        path: path.clone(),
                        column: name.to_string(),
                        expected: seen.to_string(),
                        found: dtype.to_string(),
                    });
                }
            }
        }
    }
    Ok(union)
}

/// `k=v` folders above the table's own partitions: polars parses the whole path for hive
/// partitions, so these must be declared (and are dropped again) or they would break it.
fn foreign_hive_keys(table_root: &Path) -> Vec<String> {
    table_root
        .components()
        .filter_map(|c| {
            let part = c.as_os_str().to_str()?;
            let (k, v) = part.split_once('=')?;
            (!v.contains('=') && !v.contains('*')).then(|| k.to_string())
        })
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect()
}

fn scan(lake: &Lake, table: &str, files: &[PathBuf], validate: bool) -> Result<LazyFrame> {
    let schema = if validate {
        let mut schema = union_schema(table, files)?;
        let added = tables().into_iter().filter(|t| t.name == table);
        for &column in added.flat_map(|t| t.added_columns) {
            if schema.get(column).is_none() {
                schema.with_column(column.into(), DataType::String);
            }
        }
        Some(Arc::new(schema))
    } else {
        None
    };
    let foreign = foreign_hive_keys(&lake.table_root(table));
    let mut hive = Schema::default();
    for key in &foreign {
        hive.with_column(key.as_str().into(), DataType::String);
    }
    hive.with_column("run".into(), DataType::String);
    hive.with_column("shard".into(), DataType::UInt32);
    let args = ScanArgsParquet {
        schema,
        allow_missing_columns: true,
        // Paths are passed one by one; a '[' in the lake root must not be read as a glob.
        glob: false,
        hive_options: HiveOptions {
            enabled: Some(true),
            hive_start_idx: 0,
            schema: Some(Arc::new(hive)),
            try_parse_dates: false,
        },
        ..Default::default()
    };
    let paths: Vec<PlRefPath> = files
        .iter()
        .map(|p| PlRefPath::try_from_path(p))
        .collect::<PolarsResult<_>>()
        .map_err(|e| query_error(lake, e))?;
    let lf = LazyFrame::scan_parquet_files(paths.into(), args).map_err(|e| query_error(lake, e))?;
    Ok(if foreign.is_empty() {
        lf
    } else {
        lf.drop(by_name(foreign, true, false))
    })
}

/// A lazy scan of one table (with `run` and `shard` columns), or `None` if it has no files.
/// Every file's footer is checked, so a corrupt file is reported by name here.
pub fn scan_table(lake: &Lake, table: &str) -> Result<Option<LazyFrame>> {
    let files = table_files(lake, table)?;
    if files.is_empty() {
        return Ok(None);
    }
    scan(lake, table, &files, true).map(Some)
}

/// Names of the tables that have files.
fn tables_with_data(lake: &Lake) -> Result<Vec<(String, Vec<PathBuf>)>> {
    let mut out = Vec::new();
    for info in list_tables(lake)? {
        if info.files > 0 {
            let files = table_files(lake, &info.name)?;
            out.push((info.name, files));
        }
    }
    Ok(out)
}

/// Runs a SQL query over every table that has files.
///
/// A table the query names that has no files is an error listing the tables that do.
pub fn sql(lake: &Lake, query: &str) -> Result<DataFrame> {
    check_read_only(lake, query)?;
    let referenced: BTreeSet<String> = extract_table_identifiers(query, false, true)
        .map_err(|e| query_error(lake, e))?
        .into_iter()
        .collect();
    let tables = tables_with_data(lake)?;
    let available = || {
        let names: Vec<&str> = tables.iter().map(|(n, _)| n.as_str()).collect();
        if names.is_empty() {
            "none".to_string()
        } else {
            names.join(", ")
        }
    };
    let mut ctx = SQLContext::new();
    let views = views();
    let read = |name: &str| {
        referenced.contains(name)
            || views
                .iter()
                .any(|v| referenced.contains(v.name) && v.tables.contains(&name))
    };
    for (name, files) in &tables {
        // Only tables the query reads, itself or through a view, pay for reading every footer; the others
        // are registered too, so that e.g. SHOW TABLES sees them.
        let lf = scan(lake, name, files, read(name))?;
        ctx.register(name, lf);
    }
    // A registered table nothing has written yet is there with zero rows and its writer's columns.
    for doc in crate::query::tables() {
        if !tables.iter().any(|(n, _)| n == doc.name) && read(doc.name) {
            ctx.register(doc.name, empty_table(doc)?);
        }
    }
    let registered = ctx.get_tables();
    // Only the views the query names are planned: a lake whose tables lack a view's columns can still be
    // queried, and naming that view is then an error saying why.
    for view in views.iter().filter(|v| referenced.contains(v.name)) {
        if view
            .tables
            .iter()
            .all(|t| registered.iter().any(|n| n == t))
        {
            let lf = ctx
                .execute(view.query)
                .map_err(|e| query_error(lake, format!("view {}: {e}", view.name)))?;
            ctx.register(view.name, lf);
        }
    }
    let result = ctx.execute(query).and_then(|lf| lf.collect());
    result.map_err(|e| {
        let message = e.to_string();
        match unknown_relation(&message) {
            Some(table) => LakeError::UnknownTable {
                root: lake.root().to_path_buf(),
                table,
                available: available(),
            },
            None => query_error(lake, message),
        }
    })
}

/// A registered table with no rows: its writer's columns, typed as a Parquet file of them reads, then `run`
/// and `shard` as the partition folders give them.
fn empty_table(doc: &TableDoc) -> Result<LazyFrame> {
    let schema = (doc.schema)();
    let format = |message: String| LakeError::Format {
        message: format!("the columns registered for table {}: {message}", doc.name),
    };
    let mut bytes = Vec::new();
    let mut writer = parquet::arrow::ArrowWriter::try_new(&mut bytes, schema.clone(), None)
        .map_err(|e| format(e.to_string()))?;
    writer
        .write(&arrow::record_batch::RecordBatch::new_empty(schema))
        .map_err(|e| format(e.to_string()))?;
    writer.close().map_err(|e| format(e.to_string()))?;
    let mut frame = ParquetReader::new(std::io::Cursor::new(bytes))
        .finish()
        .map_err(|e| format(e.to_string()))?;
    for (name, dtype) in [("run", DataType::String), ("shard", DataType::UInt32)] {
        frame
            .with_column(Column::new_empty(name.into(), &dtype))
            .map_err(|e| format(e.to_string()))?;
    }
    Ok(frame.lazy())
}

/// The table name in polars' "relation 'x' was not found".
fn unknown_relation(message: &str) -> Option<String> {
    let rest = &message[message.find("relation '")? + "relation '".len()..];
    let end = rest.find("' was not found")?;
    Some(rest[..end].to_string())
}

/// A cell as text for the table view; strings unquoted, nulls as "null".
fn cell_text(v: &AnyValue) -> String {
    match v {
        AnyValue::Null => "null".to_string(),
        v => match v.get_str() {
            Some(s) => s.to_string(),
            None => v.to_string(),
        },
    }
}

fn column_values(df: &DataFrame) -> Result<Vec<Vec<AnyValue<'_>>>> {
    df.columns()
        .iter()
        .map(|c| {
            (0..df.height())
                .map(|i| c.get(i))
                .collect::<PolarsResult<Vec<_>>>()
        })
        .collect::<PolarsResult<Vec<_>>>()
        .map_err(|e| LakeError::Format {
            message: e.to_string(),
        })
}

/// Renders a query result.
///
/// `Table` draws every row and column in polars' style (name and type headers), without
/// polars' row and column limits; `Csv` and `Json` print numbers with full precision.
pub fn format_frame(df: &DataFrame, format: OutputFormat) -> Result<String> {
    let values = column_values(df)?;
    let names: Vec<&str> = df.columns().iter().map(|c| c.name().as_str()).collect();
    Ok(match format {
        OutputFormat::Table => render_table(df, &names, &values),
        OutputFormat::Csv => render_csv(df.height(), &names, &values),
        OutputFormat::Json => render_json(df.height(), &names, &values),
    })
}

fn render_table(df: &DataFrame, names: &[&str], values: &[Vec<AnyValue>]) -> String {
    let types: Vec<String> = df.columns().iter().map(|c| c.dtype().to_string()).collect();
    let cells: Vec<Vec<String>> = values
        .iter()
        .map(|col| col.iter().map(cell_text).collect())
        .collect();
    let width = |text: &str| text.chars().count();
    let widths: Vec<usize> = (0..names.len())
        .map(|j| {
            cells[j]
                .iter()
                .map(|c| width(c))
                .chain([width(names[j]), width(&types[j])])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let rule = |left: &str, mid: &str, right: &str, fill: &str| {
        let parts: Vec<String> = widths.iter().map(|w| fill.repeat(w + 2)).collect();
        format!("{left}{}{right}\n", parts.join(mid))
    };
    let line = |texts: &mut dyn Iterator<Item = &str>| {
        let mut s = String::from("│");
        for (text, w) in texts.zip(&widths) {
            let pad = w - width(text);
            let _ = write!(s, " {text}{} │", " ".repeat(pad));
        }
        s.push('\n');
        s
    };
    let mut out = format!("shape: ({}, {})\n", df.height(), names.len());
    if names.is_empty() {
        return out;
    }
    out += &rule("┌", "┬", "┐", "─");
    out += &line(&mut names.iter().copied());
    out += &line(&mut types.iter().map(String::as_str));
    out += &rule("╞", "╪", "╡", "═");
    for i in 0..df.height() {
        out += &line(&mut cells.iter().map(|col| col[i].as_str()));
    }
    out += &rule("└", "┴", "┘", "─");
    out
}

fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

/// A number or string cell as plain text with full float precision; `None` for null.
fn plain_text(v: &AnyValue) -> Option<String> {
    Some(match v {
        AnyValue::Null => return None,
        AnyValue::Float64(x) => x.to_string(),
        AnyValue::Float32(x) => x.to_string(),
        v => match v.get_str() {
            Some(s) => s.to_string(),
            None => v.to_string(),
        },
    })
}

fn render_csv(height: usize, names: &[&str], values: &[Vec<AnyValue>]) -> String {
    let mut out = names
        .iter()
        .map(|n| csv_field(n))
        .collect::<Vec<_>>()
        .join(",");
    out.push('\n');
    for i in 0..height {
        let row: Vec<String> = values
            .iter()
            .map(|col| {
                plain_text(&col[i])
                    .map(|t| csv_field(&t))
                    .unwrap_or_default()
            })
            .collect();
        out += &row.join(",");
        out.push('\n');
    }
    out
}

fn json_value(v: &AnyValue) -> serde_json::Value {
    use serde_json::Value;
    match v {
        AnyValue::Null => Value::Null,
        AnyValue::Boolean(b) => Value::Bool(*b),
        AnyValue::UInt8(x) => (*x).into(),
        AnyValue::UInt16(x) => (*x).into(),
        AnyValue::UInt32(x) => (*x).into(),
        AnyValue::UInt64(x) => (*x).into(),
        AnyValue::Int8(x) => (*x).into(),
        AnyValue::Int16(x) => (*x).into(),
        AnyValue::Int32(x) => (*x).into(),
        AnyValue::Int64(x) => (*x).into(),
        AnyValue::Float32(x) => serde_json::Number::from_f64(f64::from(*x))
            .map(Value::Number)
            .unwrap_or(Value::Null),
        AnyValue::Float64(x) => serde_json::Number::from_f64(*x)
            .map(Value::Number)
            .unwrap_or(Value::Null),
        v => Value::String(plain_text(v).unwrap_or_default()),
    }
}

fn render_json(height: usize, names: &[&str], values: &[Vec<AnyValue>]) -> String {
    let rows: Vec<serde_json::Value> = (0..height)
        .map(|i| {
            let obj: serde_json::Map<String, serde_json::Value> = names
                .iter()
                .zip(values)
                .map(|(n, col)| (n.to_string(), json_value(&col[i])))
                .collect();
            serde_json::Value::Object(obj)
        })
        .collect();
    let mut out =
        serde_json::to_string_pretty(&rows).expect("JSON values built here always serialise");
    out.push('\n');
    out
}

/// A query result's column as numbers (integers cast to f64; nulls as None), for steps that post-process
/// a query in Rust.
pub fn f64_column(df: &DataFrame, name: &str) -> std::result::Result<Vec<Option<f64>>, String> {
    let column = df
        .column(name)
        .and_then(|c| c.cast(&DataType::Float64))
        .map_err(|e| format!("column `{name}`: {e}"))?;
    Ok(column
        .f64()
        .map_err(|e| format!("column `{name}`: {e}"))?
        .iter()
        .collect())
}

/// A query result's column as text (nulls as None).
pub fn str_column(df: &DataFrame, name: &str) -> std::result::Result<Vec<Option<String>>, String> {
    let column = df
        .column(name)
        .and_then(|c| c.cast(&DataType::String))
        .map_err(|e| format!("column `{name}`: {e}"))?;
    Ok(column
        .str()
        .map_err(|e| format!("column `{name}`: {e}"))?
        .iter()
        .map(|v| v.map(str::to_string))
        .collect())
}
