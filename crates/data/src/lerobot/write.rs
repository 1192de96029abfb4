//! Writing LeRobot v3.0 trees: either a filtered/combined copy of existing
//! LeRobot datasets (every column carried, indices renumbered) or a new dataset
//! from in-memory episodes.
//!
//! What a correct subset must rewrite (see shared/reference/dataset-formats.md
//! §1.8): `episode_index` 0..K−1, `index` 0..F−1, `task_index` through a new task
//! table, episode ranges, totals, splits and stats. Video files are copied whole
//! and each kept episode keeps its original `from/to_timestamp`, which the
//! LeRobot reader accepts (it only ever seeks to `from_timestamp + timestamp`).

use std::collections::BTreeMap;
use std::fs::File;
use std::path::Path;
use std::sync::Arc;

use arrow_array::builder::{
    Float32Builder, Float64Builder, Int64Builder, ListBuilder, StringBuilder,
};
use arrow_array::cast::AsArray;
use arrow_array::types::Float64Type;
use arrow_array::{
    Array, ArrayRef, BooleanArray, FixedSizeListArray, Float32Array, Float64Array, Int64Array,
    RecordBatch, StringArray, UInt32Array,
};
use arrow_schema::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::basic::Compression;
use parquet::file::properties::WriterProperties;
use serde_json::{json, Map, Value};

use super::info::{FeatureDecl, Info, DEFAULT_COLUMNS};
use super::read::Tables;
use super::{META_CHECKPOINT, META_STRATEGY, META_SUCCESS};
use crate::error::{DataError, Location, Result};
use crate::model::Dataset;

const V3_DATA_PATH: &str = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet";
const V3_VIDEO_PATH: &str = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";

/// A parquet error while doing `what` to the file at `path` (disk full names the file).
fn prt(what: &str, path: &Path) -> impl Fn(parquet::errors::ParquetError) -> DataError {
    let context = format!("{what} {}", path.display());
    move |e| DataError::runtime(context.clone(), e)
}
fn art(context: &str) -> impl Fn(arrow_schema::ArrowError) -> DataError + '_ {
    move |e| DataError::runtime(context.to_string(), e)
}

/// Per-episode facts the writer needs besides the rows.
#[derive(Default, Clone)]
struct EpisodeExtra {
    strategy: Option<String>,
    checkpoint: Option<String>,
    success: Option<f32>,
}

struct EpisodeRow {
    tasks: Vec<String>,
    length: usize,
    chunk: i64,
    file: i64,
    from: i64,
    stats: BTreeMap<String, Stats>,
    extra: EpisodeExtra,
}

/// LeRobot 0.4.4's quantile stats (`DEFAULT_QUANTILES`): quantile
/// normalisation reads them.
const QUANTILES: [(&str, f64); 5] = [
    ("q01", 0.01),
    ("q10", 0.10),
    ("q50", 0.50),
    ("q90", 0.90),
    ("q99", 0.99),
];

/// min/max/mean/std/count and the quantiles per dim, as LeRobot stores them.
#[derive(Clone, Debug)]
struct Stats {
    min: Vec<f64>,
    max: Vec<f64>,
    mean: Vec<f64>,
    std: Vec<f64>,
    count: i64,
    /// One per [`QUANTILES`], each per dim.
    quantiles: Vec<Vec<f64>>,
}

/// The `q` quantile of sorted values, interpolating linearly (numpy's default).
fn quantile_of_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return 0.0;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    sorted[lo] + (sorted[hi] - sorted[lo]) * (pos - lo as f64)
}

impl Stats {
    #[allow(clippy::needless_range_loop)] // parallel per-dim arrays
    fn of(values: &[f64], dims: usize) -> Stats {
        let n = values.len() / dims.max(1);
        let mut s = Stats {
            min: vec![f64::INFINITY; dims],
            max: vec![f64::NEG_INFINITY; dims],
            mean: vec![0.0; dims],
            std: vec![0.0; dims],
            count: n as i64,
            quantiles: Vec::new(),
        };
        for row in values.chunks_exact(dims) {
            for d in 0..dims {
                s.min[d] = s.min[d].min(row[d]);
                s.max[d] = s.max[d].max(row[d]);
                s.mean[d] += row[d];
            }
        }
        for d in 0..dims {
            s.mean[d] /= n.max(1) as f64;
        }
        for row in values.chunks_exact(dims) {
            for d in 0..dims {
                s.std[d] += (row[d] - s.mean[d]).powi(2);
            }
        }
        for d in 0..dims {
            s.std[d] = (s.std[d] / n.max(1) as f64).sqrt();
        }
        // Exact per episode; LeRobot's own are histogram estimates of the same.
        let mut column = Vec::with_capacity(n);
        s.quantiles = vec![vec![0.0; dims]; QUANTILES.len()];
        for d in 0..dims {
            column.clear();
            column.extend(values.chunks_exact(dims).map(|row| row[d]));
            column.sort_by(f64::total_cmp);
            for (k, (_, q)) in QUANTILES.iter().enumerate() {
                s.quantiles[k][d] = quantile_of_sorted(&column, *q);
            }
        }
        s
    }

    /// LeRobot's aggregation: element-wise min/max, count-weighted mean,
    /// pooled variance, count-weighted quantiles.
    fn aggregate(parts: &[&Stats]) -> Stats {
        let dims = parts[0].mean.len();
        let total: i64 = parts.iter().map(|p| p.count).sum();
        let mut out = Stats {
            min: vec![f64::INFINITY; dims],
            max: vec![f64::NEG_INFINITY; dims],
            mean: vec![0.0; dims],
            std: vec![0.0; dims],
            count: total,
            quantiles: vec![vec![0.0; dims]; QUANTILES.len()],
        };
        for p in parts {
            let w = p.count as f64 / total.max(1) as f64;
            for d in 0..dims {
                out.min[d] = out.min[d].min(p.min[d]);
                out.max[d] = out.max[d].max(p.max[d]);
                out.mean[d] += p.mean[d] * w;
                for k in 0..QUANTILES.len() {
                    out.quantiles[k][d] += p.quantiles[k][d] * w;
                }
            }
        }
        for p in parts {
            for d in 0..dims {
                let var = p.std[d].powi(2) + (p.mean[d] - out.mean[d]).powi(2);
                out.std[d] += var * p.count as f64 / total.max(1) as f64;
            }
        }
        for d in 0..dims {
            out.std[d] = out.std[d].sqrt();
        }
        out
    }

    fn to_json(&self) -> Value {
        let mut v = json!({"min": self.min, "max": self.max, "mean": self.mean, "std": self.std, "count": [self.count]});
        for ((name, _), q) in QUANTILES.iter().zip(&self.quantiles) {
            v[*name] = json!(q);
        }
        v
    }
}

/// Streams episodes into `data/chunk-*/file-*.parquet`, one row group per
/// episode, and collects what the metadata files need.
struct V3Writer<'a> {
    root: &'a Path,
    schema: SchemaRef,
    decls: Vec<FeatureDecl>,
    file_limit_bytes: usize,
    chunks_size: i64,
    writer: Option<ArrowWriter<File>>,
    /// The file `writer` writes.
    current: std::path::PathBuf,
    chunk: i64,
    file: i64,
    bytes_in_file: usize,
    next_index: i64,
    tasks: Vec<String>,
    rows: Vec<EpisodeRow>,
}

impl<'a> V3Writer<'a> {
    fn new(
        root: &'a Path,
        schema: SchemaRef,
        decls: Vec<FeatureDecl>,
        file_limit_mb: f64,
        chunks_size: i64,
    ) -> Self {
        V3Writer {
            root,
            schema,
            decls,
            file_limit_bytes: (file_limit_mb * 1024.0 * 1024.0) as usize,
            chunks_size: chunks_size.max(1),
            writer: None,
            current: std::path::PathBuf::new(),
            chunk: 0,
            file: 0,
            bytes_in_file: 0,
            next_index: 0,
            tasks: Vec::new(),
            rows: Vec::new(),
        }
    }

    fn task_id(&mut self, task: &str) -> i64 {
        match self.tasks.iter().position(|t| t == task) {
            Some(i) => i as i64,
            None => {
                self.tasks.push(task.to_string());
                (self.tasks.len() - 1) as i64
            }
        }
    }

    fn open_file(&mut self) -> Result<()> {
        let rel = format!("data/chunk-{:03}/file-{:03}.parquet", self.chunk, self.file);
        let path = self.root.join(rel);
        if let Some(p) = path.parent() {
            std::fs::create_dir_all(p)
                .map_err(|e| DataError::io(format!("creating {}", p.display()), e))?;
        }
        let f = File::create(&path)
            .map_err(|e| DataError::io(format!("creating {}", path.display()), e))?;
        let props = WriterProperties::builder()
            .set_compression(Compression::SNAPPY)
            .build();
        self.writer = Some(
            ArrowWriter::try_new(f, self.schema.clone(), Some(props))
                .map_err(prt("opening a parquet writer for", &path))?,
        );
        self.current = path;
        self.bytes_in_file = 0;
        Ok(())
    }

    fn roll_over(&mut self) -> Result<()> {
        if let Some(w) = self.writer.take() {
            w.close().map_err(prt("closing", &self.current))?;
        }
        self.file += 1;
        if self.file >= self.chunks_size {
            self.file = 0;
            self.chunk += 1;
        }
        self.open_file()
    }

    /// Append one episode: `rows` in the output schema, `task_of_row` the task
    /// string of each row.
    fn push(
        &mut self,
        rows: RecordBatch,
        task_of_row: &dyn Fn(usize) -> Result<String>,
        extra: EpisodeExtra,
    ) -> Result<()> {
        let n = rows.num_rows();
        let episode = self.rows.len() as i64;
        let mut task_ids = Vec::with_capacity(n);
        let mut tasks = Vec::new();
        for r in 0..n {
            let t = task_of_row(r)?;
            let id = self.task_id(&t);
            if !tasks.contains(&t) {
                tasks.push(t);
            }
            task_ids.push(id);
        }
        let from = self.next_index;
        let mut columns: Vec<ArrayRef> = rows.columns().to_vec();
        for (i, field) in self.schema.fields().iter().enumerate() {
            let replacement: Option<ArrayRef> = match field.name().as_str() {
                "episode_index" => Some(Arc::new(Int64Array::from(vec![episode; n]))),
                "index" => Some(Arc::new(Int64Array::from_iter_values(
                    from..from + n as i64,
                ))),
                "task_index" => Some(Arc::new(Int64Array::from(task_ids.clone()))),
                _ => None,
            };
            if let Some(col) = replacement {
                columns[i] = arrow_cast::cast(&col, field.data_type())
                    .map_err(art("rewriting index columns"))?;
            }
        }
        let batch = RecordBatch::try_new(self.schema.clone(), columns)
            .map_err(art("building output rows"))?;
        let size = batch.get_array_memory_size();
        if self.writer.is_none() {
            self.open_file()?;
        } else if self.bytes_in_file > 0 && self.bytes_in_file + size > self.file_limit_bytes {
            self.roll_over()?;
        }
        let w = self.writer.as_mut().expect("writer opened above");
        w.write(&batch)
            .map_err(prt("writing rows to", &self.current))?;
        w.flush()
            .map_err(prt("writing a row group to", &self.current))?;
        self.bytes_in_file += size;
        self.next_index += n as i64;

        let mut stats = BTreeMap::new();
        for d in &self.decls {
            if !d.is_numeric() {
                continue;
            }
            let Some(dims) = d.vector_dims() else {
                continue;
            };
            let Some(col) = batch.column_by_name(&d.name) else {
                continue;
            };
            if let Some(values) = column_f64(col) {
                if values.len() == n * dims && n > 0 {
                    stats.insert(d.name.clone(), Stats::of(&values, dims));
                }
            }
        }
        self.rows.push(EpisodeRow {
            tasks,
            length: n,
            chunk: self.chunk,
            file: self.file,
            from,
            stats,
            extra,
        });
        Ok(())
    }

    fn close(&mut self) -> Result<()> {
        if let Some(w) = self.writer.take() {
            w.close().map_err(prt("closing", &self.current))?;
        }
        Ok(())
    }
}

fn column_f64(col: &ArrayRef) -> Option<Vec<f64>> {
    let flat: ArrayRef = match col.data_type() {
        DataType::FixedSizeList(_, n) => {
            let fsl = col.as_fixed_size_list();
            fsl.values()
                .slice(fsl.offset() * *n as usize, fsl.len() * *n as usize)
        }
        DataType::List(_) => {
            let l = col.as_list::<i32>();
            let o = l.value_offsets();
            l.values()
                .slice(o[0] as usize, (o[l.len()] - o[0]) as usize)
        }
        _ => col.clone(),
    };
    let c = arrow_cast::cast(&flat, &DataType::Float64).ok()?;
    Some(c.as_primitive::<Float64Type>().values().to_vec())
}

/// Columns carried verbatim from a single source's `meta/episodes` rows:
/// video pointers and stats of features we do not recompute (images, videos).
struct Carried<'t> {
    batch: &'t RecordBatch,
    rows: Vec<u32>,
    columns: Vec<String>,
}

fn write_metadata(
    root: &Path,
    w: &V3Writer,
    mut info: Map<String, Value>,
    carried: Option<Carried>,
    carried_stats: Map<String, Value>,
) -> Result<()> {
    let meta = root.join("meta");
    let ep_dir = meta.join("episodes").join("chunk-000");
    std::fs::create_dir_all(&ep_dir)
        .map_err(|e| DataError::io(format!("creating {}", ep_dir.display()), e))?;

    // meta/tasks.parquet, as LeRobot writes it (`pd.DataFrame({"task_index":
    // ...}, index=tasks).to_parquet`): the task strings are the pandas index,
    // which LeRobot looks tasks up by (`tasks.loc[task]`, `tasks.iloc[i].name`).
    let tasks_schema = Arc::new(
        Schema::new(vec![
            Field::new("task_index", DataType::Int64, false),
            Field::new(TASK_INDEX_COLUMN, DataType::Utf8, false),
        ])
        .with_metadata(
            [("pandas".to_string(), PANDAS_TASKS_METADATA.to_string())]
                .into_iter()
                .collect::<std::collections::HashMap<String, String>>(),
        ),
    );
    let tasks_batch = RecordBatch::try_new(
        tasks_schema.clone(),
        vec![
            Arc::new(Int64Array::from_iter_values(0..w.tasks.len() as i64)),
            Arc::new(StringArray::from(w.tasks.clone())),
        ],
    )
    .map_err(art("building tasks table"))?;
    write_single_parquet(&meta.join("tasks.parquet"), &tasks_batch)?;

    // meta/episodes/chunk-000/file-000.parquet
    let n = w.rows.len();
    let mut fields: Vec<Field> = Vec::new();
    let mut cols: Vec<ArrayRef> = Vec::new();
    let mut push = |f: Field, c: ArrayRef| {
        fields.push(f);
        cols.push(c);
    };
    let int_col = |f: &dyn Fn(&EpisodeRow) -> i64| -> ArrayRef {
        Arc::new(Int64Array::from_iter_values(w.rows.iter().map(f)))
    };
    push(
        Field::new("episode_index", DataType::Int64, false),
        Arc::new(Int64Array::from_iter_values(0..n as i64)),
    );
    let mut tasks = ListBuilder::new(StringBuilder::new());
    for r in &w.rows {
        for t in &r.tasks {
            tasks.values().append_value(t);
        }
        tasks.append(true);
    }
    let tasks = tasks.finish();
    push(
        Field::new("tasks", tasks.data_type().clone(), true),
        Arc::new(tasks),
    );
    push(
        Field::new("length", DataType::Int64, false),
        int_col(&|r| r.length as i64),
    );
    push(
        Field::new("data/chunk_index", DataType::Int64, false),
        int_col(&|r| r.chunk),
    );
    push(
        Field::new("data/file_index", DataType::Int64, false),
        int_col(&|r| r.file),
    );
    push(
        Field::new("dataset_from_index", DataType::Int64, false),
        int_col(&|r| r.from),
    );
    push(
        Field::new("dataset_to_index", DataType::Int64, false),
        int_col(&|r| r.from + r.length as i64),
    );
    if let Some(c) = &carried {
        let idx = UInt32Array::from(c.rows.clone());
        for name in &c.columns {
            if let Some(col) = c.batch.column_by_name(name) {
                let taken = arrow_select::take::take(col.as_ref(), &idx, None)
                    .map_err(art("carrying episode metadata"))?;
                push(Field::new(name, taken.data_type().clone(), true), taken);
            }
        }
    }
    let stat_keys: Vec<String> = w
        .decls
        .iter()
        .filter(|d| w.rows.iter().all(|r| r.stats.contains_key(&d.name)))
        .map(|d| d.name.clone())
        .collect();
    for key in &stat_keys {
        let names = ["min", "max", "mean", "std"]
            .into_iter()
            .chain(QUANTILES.iter().map(|(n, _)| *n));
        for (i, stat) in names.enumerate() {
            let mut b = ListBuilder::new(Float64Builder::new());
            for r in &w.rows {
                let s = &r.stats[key];
                let v = match i {
                    0 => &s.min,
                    1 => &s.max,
                    2 => &s.mean,
                    3 => &s.std,
                    k => &s.quantiles[k - 4],
                };
                b.values().append_slice(v);
                b.append(true);
            }
            let a = b.finish();
            push(
                Field::new(format!("stats/{key}/{stat}"), a.data_type().clone(), true),
                Arc::new(a),
            );
        }
        let mut b = ListBuilder::new(Int64Builder::new());
        for r in &w.rows {
            b.values().append_value(r.stats[key].count);
            b.append(true);
        }
        let a = b.finish();
        push(
            Field::new(format!("stats/{key}/count"), a.data_type().clone(), true),
            Arc::new(a),
        );
    }
    push(
        Field::new("meta/episodes/chunk_index", DataType::Int64, false),
        int_col(&|_| 0),
    );
    push(
        Field::new("meta/episodes/file_index", DataType::Int64, false),
        int_col(&|_| 0),
    );
    if w.rows.iter().any(|r| r.extra.strategy.is_some()) {
        let a = StringArray::from(
            w.rows
                .iter()
                .map(|r| r.extra.strategy.clone())
                .collect::<Vec<_>>(),
        );
        push(Field::new(META_STRATEGY, DataType::Utf8, true), Arc::new(a));
    }
    if w.rows.iter().any(|r| r.extra.checkpoint.is_some()) {
        let a = StringArray::from(
            w.rows
                .iter()
                .map(|r| r.extra.checkpoint.clone())
                .collect::<Vec<_>>(),
        );
        push(
            Field::new(META_CHECKPOINT, DataType::Utf8, true),
            Arc::new(a),
        );
    }
    if w.rows.iter().any(|r| r.extra.success.is_some()) {
        let mut b = Float32Builder::new();
        for r in &w.rows {
            b.append_option(r.extra.success);
        }
        push(
            Field::new(META_SUCCESS, DataType::Float32, true),
            Arc::new(b.finish()),
        );
    }
    let ep_batch = RecordBatch::try_new(Arc::new(Schema::new(fields)), cols)
        .map_err(art("building episode metadata"))?;
    write_single_parquet(&ep_dir.join("file-000.parquet"), &ep_batch)?;

    // meta/stats.json
    let mut stats = carried_stats;
    for key in &stat_keys {
        let parts: Vec<&Stats> = w.rows.iter().map(|r| &r.stats[key]).collect();
        stats.insert(key.clone(), Stats::aggregate(&parts).to_json());
    }
    write_json(&meta.join("stats.json"), &Value::Object(stats))?;

    // meta/info.json
    let total_frames: usize = w.rows.iter().map(|r| r.length).sum();
    info.insert("codebase_version".into(), json!("v3.0"));
    info.insert("total_episodes".into(), json!(n));
    info.insert("total_frames".into(), json!(total_frames));
    info.insert("total_tasks".into(), json!(w.tasks.len()));
    info.insert("chunks_size".into(), json!(w.chunks_size));
    info.entry("data_files_size_in_mb").or_insert(json!(100));
    info.entry("video_files_size_in_mb").or_insert(json!(200));
    info.insert("data_path".into(), json!(V3_DATA_PATH));
    let has_video = w.decls.iter().any(|d| d.dtype == "video");
    info.insert(
        "video_path".into(),
        if has_video {
            json!(V3_VIDEO_PATH)
        } else {
            Value::Null
        },
    );
    info.remove("total_chunks");
    info.remove("total_videos");
    info.insert("splits".into(), json!({"train": format!("0:{n}")}));
    write_json(&meta.join("info.json"), &Value::Object(info))
}

/// The column pandas stores an unnamed index in.
const TASK_INDEX_COLUMN: &str = "__index_level_0__";

/// The `pandas` schema metadata of a frame with an int64 `task_index` column
/// and an unnamed string index (pandas 2's spelling, which pandas 3 reads too).
const PANDAS_TASKS_METADATA: &str = r#"{"index_columns": ["__index_level_0__"], "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}], "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null}, {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}], "creator": {"library": "demo-score", "version": "0.1.0"}, "pandas_version": "2.2.3"}"#;

fn write_single_parquet(path: &Path, batch: &RecordBatch) -> Result<()> {
    let f =
        File::create(path).map_err(|e| DataError::io(format!("creating {}", path.display()), e))?;
    let props = WriterProperties::builder()
        .set_compression(Compression::SNAPPY)
        .build();
    let mut w = ArrowWriter::try_new(f, batch.schema(), Some(props))
        .map_err(prt("opening a parquet writer for", path))?;
    w.write(batch).map_err(prt("writing", path))?;
    w.close().map_err(prt("closing", path))?;
    Ok(())
}

fn write_json(path: &Path, v: &Value) -> Result<()> {
    let text =
        serde_json::to_string_pretty(v).map_err(|e| DataError::runtime("serialising JSON", e))?;
    std::fs::write(path, text + "\n")
        .map_err(|e| DataError::io(format!("writing {}", path.display()), e))
}

/// Make vector columns fixed-size lists as `info.json` declares them, so a
/// source without the embedded Arrow schema comes out with one.
fn normalize_schema(schema: &Schema, decls: &[FeatureDecl]) -> Schema {
    let fields: Vec<Field> = schema
        .fields()
        .iter()
        .map(|f| {
            let decl = decls.iter().find(|d| d.name == *f.name());
            match (
                f.data_type(),
                decl.and_then(|d| d.vector_dims()),
                decl.map(|d| d.shape.len()),
            ) {
                (DataType::List(child) | DataType::LargeList(child), Some(n), Some(1)) => f
                    .as_ref()
                    .clone()
                    .with_data_type(DataType::FixedSizeList(child.clone(), n as i32)),
                _ => f.as_ref().clone(),
            }
        })
        .collect();
    Schema::new_with_metadata(fields, schema.metadata().clone())
}

fn conform(batch: &RecordBatch, schema: &SchemaRef) -> Result<RecordBatch> {
    let mut cols = Vec::with_capacity(schema.fields().len());
    for f in schema.fields() {
        let col = batch.column_by_name(f.name()).ok_or_else(|| {
            DataError::runtime("conforming rows", format!("column {} missing", f.name()))
        })?;
        cols.push(if col.data_type() == f.data_type() {
            col.clone()
        } else {
            arrow_cast::cast(col, f.data_type()).map_err(art("converting list columns"))?
        });
    }
    RecordBatch::try_new(schema.clone(), cols).map_err(art("conforming rows"))
}

fn features_signature(info: &Info) -> Vec<(String, String, Vec<usize>)> {
    info.features
        .iter()
        .map(|f| (f.name.clone(), f.dtype.clone(), f.shape.clone()))
        .collect()
}

/// Write the episodes `parts[i].1` (positions in `parts[i].0`) of LeRobot
/// sources into a new v3.0 tree at `root`. All sources must declare the same
/// features. Metadata produced by demo-score (strategy, checkpoint, success)
/// comes from the in-memory datasets, so callers may relabel episodes.
pub fn write_subset(root: &Path, parts: &[(&Dataset, &[usize])]) -> Result<()> {
    let mut tables = Vec::new();
    for (ds, _) in parts {
        let src = ds.source.as_ref().ok_or_else(|| {
            DataError::runtime(
                "writing a LeRobot subset",
                "the dataset was not read from disk",
            )
        })?;
        tables.push(Tables::read(src)?);
    }
    let first = &tables[0];
    let sig = features_signature(&first.info);
    for t in &tables[1..] {
        if features_signature(&t.info) != sig {
            return Err(DataError::bad(
                Location::file(t.root.join("meta/info.json")).field("features"),
                format!("features differ from those of {}; datasets can only be combined when they declare the same features", first.root.display()),
            ));
        }
    }
    let visual: Vec<&FeatureDecl> = first
        .info
        .features
        .iter()
        .filter(|f| f.is_visual())
        .collect();
    let with_rows = parts.iter().filter(|(_, sel)| !sel.is_empty()).count();
    if !visual.is_empty() && with_rows > 1 {
        return Err(DataError::bad(
            Location::file(first.root.join("meta/info.json")).field(visual[0].name.clone()),
            "combining several LeRobot datasets that have image/video features is not supported; write them separately",
        ));
    }
    if visual.iter().any(|f| f.dtype == "video") && first.info.is_v2() {
        return Err(DataError::bad(
            Location::file(first.root.join("meta/info.json")).field("codebase_version"),
            "writing a v2.1 dataset with videos is not supported; convert it to v3.0 with lerobot first",
        ));
    }
    let schema = Arc::new(normalize_schema(&first.schema, &first.info.features));
    let size_mb = first
        .info
        .raw
        .get("data_files_size_in_mb")
        .and_then(Value::as_f64)
        .unwrap_or(100.0);
    let mut w = V3Writer::new(
        root,
        schema.clone(),
        first.info.features.clone(),
        size_mb,
        first.info.chunks_size as i64,
    );
    let mut carried_rows = Vec::new();
    let mut carried_from: Option<usize> = None;
    for (p, ((ds, selection), t)) in parts.iter().zip(&tables).enumerate() {
        // Positions in the in-memory dataset map to source episodes by id.
        let by_id: BTreeMap<i64, usize> = t
            .episodes
            .iter()
            .enumerate()
            .map(|(i, m)| (m.episode_index, i))
            .collect();
        for &pos in selection.iter() {
            let ep = ds.episodes.get(pos).ok_or_else(|| {
                DataError::runtime(
                    "writing a LeRobot subset",
                    format!("episode position {pos} out of range"),
                )
            })?;
            let &meta_row = by_id.get(&ep.source_index).ok_or_else(|| {
                DataError::bad(
                    Location::file(&t.root).episode(ep.source_index),
                    "episode not found in the source dataset (was it modified?)",
                )
            })?;
            let rows = conform(&t.episode_rows(meta_row)?, &schema)?;
            let task_idx = super::columns::int64_column(&rows, "task_index", &t.root)?;
            let task_of_row = |r: usize| -> Result<String> {
                let i = task_idx[r];
                t.tasks.get(i.max(0) as usize).cloned().ok_or_else(|| {
                    DataError::bad(
                        Location::file(&t.root)
                            .episode(ep.source_index)
                            .field("task_index"),
                        format!("task_index {i} not in the task table"),
                    )
                })
            };
            let extra = EpisodeExtra {
                strategy: ep.strategy.clone(),
                checkpoint: ep.checkpoint.clone(),
                success: ep.success,
            };
            w.push(rows, &task_of_row, extra)?;
            carried_rows.push(meta_row as u32);
            carried_from = Some(p);
        }
    }
    w.close()?;
    if w.rows.is_empty() {
        return Err(DataError::bad(
            Location::file(root),
            "no episodes selected: refusing to write an empty dataset",
        ));
    }
    // Carry video pointers and the stats of visual features from the one source that has them.
    let mut carried = None;
    let mut carried_stats = Map::new();
    if let (false, Some(p)) = (visual.is_empty(), carried_from) {
        let t = &tables[p];
        if let Some(batch) = &t.episodes_batch {
            let columns = batch
                .schema()
                .fields()
                .iter()
                .map(|f| f.name().clone())
                .filter(|n| {
                    n.starts_with("videos/")
                        || visual
                            .iter()
                            .any(|v| n.starts_with(&format!("stats/{}/", v.name)))
                })
                .collect();
            carried = Some(Carried {
                batch,
                rows: carried_rows,
                columns,
            });
        }
        if let Ok(text) = std::fs::read_to_string(t.root.join("meta/stats.json")) {
            if let Ok(Value::Object(src_stats)) = serde_json::from_str::<Value>(&text) {
                for v in &visual {
                    if let Some(s) = src_stats.get(&v.name) {
                        carried_stats.insert(v.name.clone(), s.clone());
                    }
                }
            }
        }
        let videos = t.root.join("videos");
        if videos.is_dir() {
            copy_dir(&videos, &root.join("videos"))?;
        }
    }
    write_metadata(root, &w, first.info.raw.clone(), carried, carried_stats)
}

fn copy_dir(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to)
        .map_err(|e| DataError::io(format!("creating {}", to.display()), e))?;
    for entry in std::fs::read_dir(from)
        .map_err(|e| DataError::io(format!("listing {}", from.display()), e))?
    {
        let entry = entry.map_err(|e| DataError::io(format!("listing {}", from.display()), e))?;
        let p = entry.path();
        let dest = to.join(entry.file_name());
        if p.is_dir() {
            copy_dir(&p, &dest)?;
        } else {
            std::fs::copy(&p, &dest)
                .map_err(|e| DataError::io(format!("copying {}", p.display()), e))?;
        }
    }
    Ok(())
}

fn dtype_arrow(dtype: &str) -> DataType {
    match dtype {
        "float64" => DataType::Float64,
        "int64" | "int32" | "int16" | "int8" | "uint8" | "uint16" | "uint32" | "uint64" => {
            DataType::Int64
        }
        "bool" => DataType::Boolean,
        _ => DataType::Float32,
    }
}

fn values_array(values: &[f32], dtype: &DataType) -> ArrayRef {
    match dtype {
        DataType::Float64 => Arc::new(Float64Array::from_iter_values(
            values.iter().map(|&v| v as f64),
        )),
        DataType::Int64 => Arc::new(Int64Array::from_iter_values(
            values.iter().map(|&v| v as i64),
        )),
        DataType::Boolean => Arc::new(BooleanArray::from(
            values.iter().map(|&v| v != 0.0).collect::<Vec<_>>(),
        )),
        _ => Arc::new(Float32Array::from(values.to_vec())),
    }
}

/// Write an in-memory dataset as a new LeRobot v3.0 tree. Vector features become
/// `FixedSizeList` columns, 1-dim features scalar columns (LeRobot's `shape [1]`).
pub fn write_new(root: &Path, ds: &Dataset) -> Result<()> {
    write_new_with_frames(root, ds, None)
}

/// [`write_new`], and with `frames`, each camera's images as LeRobot keeps
/// them: a `video` feature `observation.images.<camera>`, its frames in AV1
/// mp4 files encoded as LeRobot encodes them ([`super::video_write`]), the
/// episodes' clips in `meta/episodes`, and per-channel statistics in
/// `meta/stats.json`. Needs `ffmpeg` with libsvtav1 (`DEMO_SCORE_FFMPEG`, or
/// on `PATH`).
pub fn write_new_with_frames(
    root: &Path,
    ds: &Dataset,
    mut frames: Option<&mut dyn crate::FrameSource>,
) -> Result<()> {
    let fps = ds.fps.unwrap_or(50.0);
    let mut cameras: Vec<super::video_write::CameraVideos> = Vec::new();
    if let Some(src) = frames.as_deref() {
        let ffmpeg = super::video_write::find_ffmpeg().ok_or_else(|| {
            DataError::bad(
                Location::file(root),
                "camera videos are encoded by ffmpeg (with libsvtav1, as LeRobot encodes them), and none was found on PATH or in DEMO_SCORE_FFMPEG (apt install ffmpeg)",
            )
        })?;
        let (h, w) = src.frame_shape();
        if h < super::video_write::MIN_SIDE || w < super::video_write::MIN_SIDE {
            return Err(DataError::bad(
                Location::file(root),
                format!(
                    "camera images of {h}×{w}: LeRobot's encoder (SVT-AV1) takes frames of at least {0}×{0}",
                    super::video_write::MIN_SIDE
                ),
            ));
        }
        for cam in src.cameras() {
            cameras.push(super::video_write::CameraVideos::new(
                &ffmpeg,
                root,
                &format!("{}.{cam}", crate::keys::IMAGES),
                src.frame_shape(),
                fps,
                200.0,
                1000,
            ));
        }
    }
    let mut fields = Vec::new();
    let mut features = Map::new();
    for spec in &ds.features {
        let elem = dtype_arrow(&spec.dtype);
        let dt = if spec.dims == 1 {
            elem.clone()
        } else {
            DataType::FixedSizeList(
                Arc::new(Field::new("item", elem.clone(), true)),
                spec.dims as i32,
            )
        };
        fields.push(Field::new(&spec.key, dt, true));
        let mut decl = json!({"dtype": spec.dtype, "shape": [spec.dims], "names": spec.names.clone().unwrap_or(Value::Null)});
        decl["fps"] = json!(fps);
        features.insert(spec.key.clone(), decl);
    }
    for cam in &cameras {
        features.insert(cam.key.clone(), cam.feature_json());
    }
    for (name, dt, dtype) in [
        ("timestamp", DataType::Float32, "float32"),
        ("frame_index", DataType::Int64, "int64"),
        ("episode_index", DataType::Int64, "int64"),
        ("index", DataType::Int64, "int64"),
        ("task_index", DataType::Int64, "int64"),
    ] {
        fields.push(Field::new(name, dt, false));
        features.insert(
            name.into(),
            json!({"dtype": dtype, "shape": [1], "names": null, "fps": fps}),
        );
    }
    let schema = Arc::new(Schema::new(fields));
    let decls = Info::from_json(
        json!({"codebase_version": "v3.0", "fps": fps, "total_episodes": 0, "total_frames": 0, "data_path": V3_DATA_PATH, "features": features.clone()})
            .as_object()
            .cloned()
            .unwrap_or_default(),
        root,
    )?
    .features;
    let mut w = V3Writer::new(root, schema.clone(), decls, 100.0, 1000);
    for ep in &ds.episodes {
        let n = ep.len;
        let mut cols: Vec<ArrayRef> = Vec::new();
        for (spec, field) in ds.features.iter().zip(schema.fields()) {
            let values = ep.feature(&spec.key).ok_or_else(|| {
                DataError::bad(
                    Location::file(root)
                        .episode(ep.source_index)
                        .field(spec.key.clone()),
                    "feature missing in this episode",
                )
            })?;
            let elem = dtype_arrow(&spec.dtype);
            let flat = values_array(values, &elem);
            cols.push(if spec.dims == 1 {
                flat
            } else {
                let DataType::FixedSizeList(child, _) = field.data_type() else {
                    unreachable!("built as a fixed-size list above")
                };
                Arc::new(
                    FixedSizeListArray::try_new(child.clone(), spec.dims as i32, flat, None)
                        .map_err(art("building a vector column"))?,
                )
            });
        }
        cols.push(Arc::new(Float32Array::from_iter_values(
            (0..n).map(|t| (t as f64 / fps) as f32),
        )));
        cols.push(Arc::new(Int64Array::from_iter_values(0..n as i64)));
        for _ in 0..3 {
            cols.push(Arc::new(Int64Array::from(vec![0i64; n])));
        }
        let batch =
            RecordBatch::try_new(schema.clone(), cols).map_err(art("building episode rows"))?;
        let task = ep.task.clone().unwrap_or_else(|| {
            ds.attrs
                .get("task")
                .cloned()
                .unwrap_or_else(|| "default".into())
        });
        let extra = EpisodeExtra {
            strategy: ep.strategy.clone(),
            checkpoint: ep.checkpoint.clone(),
            success: ep.success,
        };
        w.push(batch, &|_| Ok(task.clone()), extra)?;
        if let Some(src) = frames.as_deref_mut() {
            let mut rendered: Vec<Vec<u8>> = vec![Vec::new(); cameras.len()];
            src.render(ep, &mut rendered).map_err(|e| {
                DataError::bad(
                    Location::file(root).episode(ep.source_index),
                    format!("rendering camera images: {e}"),
                )
            })?;
            for (cam, img) in cameras.iter_mut().zip(&rendered) {
                cam.push_episode(img, n).map_err(|e| match e {
                    DataError::BadInput { message, .. } => DataError::bad(
                        Location::file(root)
                            .episode(ep.source_index)
                            .field(cam.key.clone()),
                        message,
                    ),
                    other => other,
                })?;
            }
        }
    }
    w.close()?;
    for cam in &mut cameras {
        cam.finish()?;
    }
    let video_batch = video_columns(&cameras)?;
    let carried = video_batch.as_ref().map(|b| Carried {
        batch: b,
        rows: (0..ds.episodes.len() as u32).collect(),
        columns: b
            .schema()
            .fields()
            .iter()
            .map(|f| f.name().clone())
            .collect(),
    });
    let mut carried_stats = Map::new();
    for cam in &cameras {
        carried_stats.insert(cam.key.clone(), cam.total_stats().to_json());
    }
    let mut info = Map::new();
    info.insert("codebase_version".into(), json!("v3.0"));
    info.insert(
        "robot_type".into(),
        ds.attrs
            .get("robot_type")
            .map(|s| json!(s))
            .unwrap_or(Value::Null),
    );
    info.insert("fps".into(), json!(fps));
    info.insert("features".into(), Value::Object(features));
    let _ = DEFAULT_COLUMNS;
    write_metadata(root, &w, info, carried, carried_stats)
}

/// `meta/episodes`' columns for the cameras: each episode's clip
/// (`videos/<key>/{chunk_index, file_index, from_timestamp, to_timestamp}`)
/// and its image statistics (`stats/<key>/<stat>`, (3, 1, 1) lists), in the
/// order LeRobot writes them; `None` without cameras.
fn video_columns(cameras: &[super::video_write::CameraVideos]) -> Result<Option<RecordBatch>> {
    if cameras.is_empty() {
        return Ok(None);
    }
    let mut fields: Vec<Field> = Vec::new();
    let mut cols: Vec<ArrayRef> = Vec::new();
    for cam in cameras {
        let k = &cam.key;
        let ints = |f: &dyn Fn(&super::video_write::ClipRow) -> i64| -> ArrayRef {
            Arc::new(Int64Array::from_iter_values(cam.rows.iter().map(f)))
        };
        let floats = |f: &dyn Fn(&super::video_write::ClipRow) -> f64| -> ArrayRef {
            Arc::new(Float64Array::from_iter_values(cam.rows.iter().map(f)))
        };
        for (name, col) in [
            (format!("videos/{k}/chunk_index"), ints(&|r| r.chunk)),
            (format!("videos/{k}/file_index"), ints(&|r| r.file)),
            (
                format!("videos/{k}/from_timestamp"),
                floats(&|r| r.from_timestamp),
            ),
            (
                format!("videos/{k}/to_timestamp"),
                floats(&|r| r.to_timestamp),
            ),
        ] {
            fields.push(Field::new(name, col.data_type().clone(), false));
            cols.push(col);
        }
    }
    for cam in cameras {
        let per_episode: Vec<Value> = cam.stats.iter().map(|s| s.to_json()).collect();
        for stat in [
            "min", "max", "mean", "std", "q01", "q10", "q50", "q90", "q99",
        ] {
            let mut b = ListBuilder::new(ListBuilder::new(ListBuilder::new(Float64Builder::new())));
            for ep in &per_episode {
                for channel in ep[stat].as_array().into_iter().flatten() {
                    for row in channel.as_array().into_iter().flatten() {
                        for v in row.as_array().into_iter().flatten() {
                            b.values()
                                .values()
                                .values()
                                .append_value(v.as_f64().unwrap_or(0.0));
                        }
                        b.values().values().append(true);
                    }
                    b.values().append(true);
                }
                b.append(true);
            }
            let a = b.finish();
            fields.push(Field::new(
                format!("stats/{}/{stat}", cam.key),
                a.data_type().clone(),
                true,
            ));
            cols.push(Arc::new(a));
        }
        let mut b = ListBuilder::new(Int64Builder::new());
        for s in &cam.stats {
            b.values().append_value(s.frames() as i64);
            b.append(true);
        }
        let a = b.finish();
        fields.push(Field::new(
            format!("stats/{}/count", cam.key),
            a.data_type().clone(),
            true,
        ));
        cols.push(Arc::new(a));
    }
    RecordBatch::try_new(Arc::new(Schema::new(fields)), cols)
        .map(Some)
        .map_err(art("building the video columns"))
}
