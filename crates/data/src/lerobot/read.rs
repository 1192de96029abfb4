//! Reading LeRobot v3.0 and v2.1 trees.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use arrow_array::cast::AsArray;
use arrow_array::{Array, RecordBatch, RecordBatchReader};
use arrow_schema::{DataType, SchemaRef};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde_json::Value;

use super::columns::{column_to_f32, int64_column};
use super::info::{expand_template, Info, TemplateVar, DEFAULT_COLUMNS};
use super::{META_CHECKPOINT, META_STRATEGY, META_SUCCESS};
use crate::error::{bad_file, DataError, Location, Result};
use crate::model::{Dataset, Episode, FeatureSpec, Format, OtherFeature};

/// One data file, fully loaded, with the row range of each episode in it.
pub struct DataFile {
    /// The file.
    pub path: PathBuf,
    /// All its rows.
    pub batch: RecordBatch,
    /// source episode_index → (first row, row count)
    pub episodes: BTreeMap<i64, (usize, usize)>,
}

/// A LeRobot tree as tables: what both the reader and the subset writer start from.
pub struct Tables {
    /// The dataset folder.
    pub root: PathBuf,
    /// Its `meta/info.json`.
    pub info: Info,
    /// The data files' schema.
    pub schema: SchemaRef,
    /// The data files, loaded.
    pub files: Vec<DataFile>,
    /// Episode metadata in episode order (v3: the `meta/episodes` rows; v2.1: built
    /// from `episodes.jsonl`).
    pub episodes: Vec<EpisodeMeta>,
    /// v3 `meta/episodes` rows, concatenated, for carrying video/stats columns.
    pub episodes_batch: Option<RecordBatch>,
    /// Task strings by task_index.
    pub tasks: Vec<String>,
}

/// One episode's metadata.
pub struct EpisodeMeta {
    /// Its episode_index.
    pub episode_index: i64,
    /// Its frames.
    pub length: usize,
    /// Its task strings.
    pub tasks: Vec<String>,
    /// index into `Tables::files`
    pub file: usize,
    /// v3: its first global frame index.
    pub from_index: Option<i64>,
    /// The scripted strategy, where demo-score recorded one.
    pub strategy: Option<String>,
    /// The checkpoint of a rollout, where recorded.
    pub checkpoint: Option<String>,
    /// Its success label, where recorded.
    pub success: Option<f32>,
}

/// Read a whole parquet file into one batch.
pub fn read_parquet(path: &Path) -> Result<RecordBatch> {
    // The parquet crate asserts on some corrupt metadata (negative column
    // offsets) instead of returning an error: a corrupt file is bad input,
    // never a crash.
    crate::error::quietly(|| read_parquet_unguarded(path)).unwrap_or_else(|p| {
        let why = p
            .downcast_ref::<&str>()
            .map(|s| s.to_string())
            .or_else(|| p.downcast_ref::<String>().cloned())
            .unwrap_or_else(|| "the parquet reader failed".into());
        Err(DataError::bad(
            Location::file(path),
            format!("not a readable parquet file (corrupt metadata: {why})"),
        ))
    })
}

fn read_parquet_unguarded(path: &Path) -> Result<RecordBatch> {
    let file = File::open(path)
        .map_err(|e| DataError::bad(Location::file(path), format!("cannot open: {e}")))?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| {
            DataError::bad(
                Location::file(path),
                format!("not a readable parquet file: {e}"),
            )
        })?
        .with_batch_size(1 << 16)
        .build()
        .map_err(|e| DataError::bad(Location::file(path), format!("cannot read parquet: {e}")))?;
    let schema = reader.schema();
    let batches = reader
        .collect::<std::result::Result<Vec<_>, _>>()
        .map_err(|e| DataError::bad(Location::file(path), format!("cannot decode parquet: {e}")))?;
    arrow_select::concat::concat_batches(&schema, &batches).map_err(|e| {
        DataError::bad(
            Location::file(path),
            format!("cannot concatenate row groups: {e}"),
        )
    })
}

pub(crate) fn list_parquet(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let entries = std::fs::read_dir(&d)
            .map_err(|e| DataError::bad(Location::file(&d), format!("cannot list: {e}")))?;
        for entry in entries {
            let entry = entry.map_err(|e| DataError::io(format!("listing {}", d.display()), e))?;
            let p = entry.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "parquet") {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

fn read_tasks_v3(root: &Path) -> Result<Vec<String>> {
    let path = root.join("meta").join("tasks.parquet");
    let batch = read_parquet(&path)?;
    let idx = int64_column(&batch, "task_index", &path)?;
    let col = batch
        .column_by_name("task")
        .or_else(|| batch.column_by_name("__index_level_0__"))
        .ok_or_else(|| DataError::bad(Location::file(&path).field("task"), "column missing"))?;
    let col = arrow_cast::cast(col, &DataType::Utf8)
        .map_err(|e| DataError::bad(Location::file(&path).field("task"), e.to_string()))?;
    let strings = col.as_string::<i32>();
    let mut tasks = vec![String::new(); idx.len()];
    for (row, &i) in idx.iter().enumerate() {
        if i < 0 || i as usize >= tasks.len() {
            return bad_file(
                &path,
                format!("task_index {i} out of range 0..{}", tasks.len()),
            );
        }
        tasks[i as usize] = strings.value(row).to_string();
    }
    Ok(tasks)
}

fn read_jsonl(path: &Path) -> Result<Vec<Value>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| DataError::bad(Location::file(path), format!("cannot read: {e}")))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| {
                DataError::bad(
                    Location::file(path),
                    format!("line {}: invalid JSON: {e}", i + 1),
                )
            })
        })
        .collect()
}

fn optional_string_column(batch: &RecordBatch, name: &str) -> Option<Vec<Option<String>>> {
    let col = batch.column_by_name(name)?;
    let col = arrow_cast::cast(col, &DataType::Utf8).ok()?;
    let s = col.as_string::<i32>();
    Some(
        (0..s.len())
            .map(|i| (!s.is_null(i)).then(|| s.value(i).to_string()))
            .collect(),
    )
}

fn optional_f32_column(batch: &RecordBatch, name: &str) -> Option<Vec<Option<f32>>> {
    let col = batch.column_by_name(name)?;
    let col = arrow_cast::cast(col, &DataType::Float32).ok()?;
    let a = col.as_primitive::<arrow_array::types::Float32Type>();
    Some(
        (0..a.len())
            .map(|i| (!a.is_null(i)).then(|| a.value(i)))
            .collect(),
    )
}

fn string_list_column(batch: &RecordBatch, name: &str, path: &Path) -> Result<Vec<Vec<String>>> {
    let Some(col) = batch.column_by_name(name) else {
        return Ok(vec![Vec::new(); batch.num_rows()]);
    };
    let list = match col.data_type() {
        DataType::List(_) => col.as_list::<i32>(),
        other => {
            return Err(DataError::bad(
                Location::file(path).field(name),
                format!("expected list<string>, found {other}"),
            ))
        }
    };
    let mut out = Vec::with_capacity(list.len());
    for i in 0..list.len() {
        let v = list.value(i);
        let v = arrow_cast::cast(&v, &DataType::Utf8)
            .map_err(|e| DataError::bad(Location::file(path).field(name), e.to_string()))?;
        let s = v.as_string::<i32>();
        out.push((0..s.len()).map(|j| s.value(j).to_string()).collect());
    }
    Ok(out)
}

impl Tables {
    /// Read the tables of the LeRobot tree at `root`.
    pub fn read(root: &Path) -> Result<Tables> {
        let info = Info::read(root)?;
        if info.is_v2() {
            Self::read_v2(root, info)
        } else {
            Self::read_v3(root, info)
        }
    }

    fn read_v3(root: &Path, info: Info) -> Result<Tables> {
        let meta_dir = root.join("meta").join("episodes");
        let meta_files = list_parquet(&meta_dir)?;
        if meta_files.is_empty() {
            return bad_file(
                &meta_dir,
                "no episode metadata parquet files (meta/episodes/*/*.parquet)",
            );
        }
        let mut meta_batches = Vec::new();
        for p in &meta_files {
            meta_batches.push(read_parquet(p)?);
        }
        let meta_schema = meta_batches[0].schema();
        let episodes_batch = arrow_select::concat::concat_batches(&meta_schema, &meta_batches)
            .map_err(|e| {
                DataError::bad(
                    Location::file(&meta_dir),
                    format!("episode metadata files disagree: {e}"),
                )
            })?;
        let mpath = meta_files[0].clone();
        let ep_idx = int64_column(&episodes_batch, "episode_index", &mpath)?;
        let lengths = int64_column(&episodes_batch, "length", &mpath)?;
        let chunks = int64_column(&episodes_batch, "data/chunk_index", &mpath)?;
        let file_idx = int64_column(&episodes_batch, "data/file_index", &mpath)?;
        let from = int64_column(&episodes_batch, "dataset_from_index", &mpath)?;
        let tasks_col = string_list_column(&episodes_batch, "tasks", &mpath)?;
        let strategy = optional_string_column(&episodes_batch, META_STRATEGY);
        let checkpoint = optional_string_column(&episodes_batch, META_CHECKPOINT);
        let success = optional_f32_column(&episodes_batch, META_SUCCESS);
        if ep_idx.len() != info.total_episodes {
            return Err(DataError::bad(
                Location::file(root.join("meta/info.json")).field("total_episodes"),
                format!(
                    "info.json says {} episodes but meta/episodes has {} rows",
                    info.total_episodes,
                    ep_idx.len()
                ),
            ));
        }
        let tasks = read_tasks_v3(root)?;
        let mut files: Vec<DataFile> = Vec::new();
        let mut file_of: BTreeMap<(i64, i64), usize> = BTreeMap::new();
        let mut episodes = Vec::new();
        for row in 0..ep_idx.len() {
            if ep_idx[row] != row as i64 {
                return Err(DataError::bad(
                    Location::file(&mpath)
                        .episode(ep_idx[row])
                        .field("episode_index"),
                    format!(
                        "episode metadata row {row} has episode_index {}; rows must run 0..N-1",
                        ep_idx[row]
                    ),
                ));
            }
            let key = (chunks[row], file_idx[row]);
            let file = match file_of.get(&key) {
                Some(&f) => f,
                None => {
                    let rel = expand_template(
                        &info.data_path,
                        &[
                            ("chunk_index", TemplateVar::Int(key.0)),
                            ("file_index", TemplateVar::Int(key.1)),
                            ("episode_chunk", TemplateVar::Int(key.0)),
                            ("episode_index", TemplateVar::Int(ep_idx[row])),
                        ],
                    )
                    .ok_or_else(|| {
                        DataError::bad(
                            Location::file(root.join("meta/info.json")).field("data_path"),
                            format!("cannot expand template {:?}", info.data_path),
                        )
                    })?;
                    files.push(load_data_file(&root.join(rel))?);
                    file_of.insert(key, files.len() - 1);
                    files.len() - 1
                }
            };
            episodes.push(EpisodeMeta {
                episode_index: ep_idx[row],
                length: lengths[row].max(0) as usize,
                tasks: tasks_col[row].clone(),
                file,
                from_index: Some(from[row]),
                strategy: strategy.as_ref().and_then(|c| c[row].clone()),
                checkpoint: checkpoint.as_ref().and_then(|c| c[row].clone()),
                success: success.as_ref().and_then(|c| c[row]),
            });
        }
        let schema = files[0].batch.schema();
        Ok(Tables {
            root: root.to_path_buf(),
            info,
            schema,
            files,
            episodes,
            episodes_batch: Some(episodes_batch),
            tasks,
        })
    }

    fn read_v2(root: &Path, info: Info) -> Result<Tables> {
        let ep_path = root.join("meta").join("episodes.jsonl");
        let lines = read_jsonl(&ep_path)?;
        let task_lines = read_jsonl(&root.join("meta").join("tasks.jsonl"))?;
        let mut tasks = vec![String::new(); task_lines.len()];
        for t in &task_lines {
            let i = t.get("task_index").and_then(Value::as_u64);
            let s = t.get("task").and_then(Value::as_str);
            match (i, s) {
                (Some(i), Some(s)) if (i as usize) < tasks.len() => {
                    tasks[i as usize] = s.to_string()
                }
                _ => return bad_file(root.join("meta/tasks.jsonl"), format!("bad task line {t}")),
            }
        }
        if lines.len() != info.total_episodes {
            return Err(DataError::bad(
                Location::file(root.join("meta/info.json")).field("total_episodes"),
                format!(
                    "info.json says {} episodes but episodes.jsonl has {} lines",
                    info.total_episodes,
                    lines.len()
                ),
            ));
        }
        let mut files = Vec::new();
        let mut episodes = Vec::new();
        for (row, line) in lines.iter().enumerate() {
            let ep = line
                .get("episode_index")
                .and_then(Value::as_i64)
                .ok_or_else(|| {
                    DataError::bad(
                        Location::file(&ep_path).field("episode_index"),
                        format!("line {}: missing", row + 1),
                    )
                })?;
            let length = line.get("length").and_then(Value::as_u64).ok_or_else(|| {
                DataError::bad(
                    Location::file(&ep_path).episode(ep).field("length"),
                    "missing",
                )
            })? as usize;
            let ep_tasks = line
                .get("tasks")
                .and_then(Value::as_array)
                .map(|a| {
                    a.iter()
                        .filter_map(|v| v.as_str().map(str::to_string))
                        .collect()
                })
                .unwrap_or_default();
            let rel = expand_template(
                &info.data_path,
                &[
                    (
                        "episode_chunk",
                        TemplateVar::Int(ep / info.chunks_size as i64),
                    ),
                    ("episode_index", TemplateVar::Int(ep)),
                ],
            )
            .ok_or_else(|| {
                DataError::bad(
                    Location::file(root.join("meta/info.json")).field("data_path"),
                    format!("cannot expand template {:?}", info.data_path),
                )
            })?;
            files.push(load_data_file(&root.join(rel))?);
            episodes.push(EpisodeMeta {
                episode_index: ep,
                length,
                tasks: ep_tasks,
                file: files.len() - 1,
                from_index: None,
                strategy: None,
                checkpoint: None,
                success: None,
            });
        }
        let schema = files[0].batch.schema();
        Ok(Tables {
            root: root.to_path_buf(),
            info,
            schema,
            files,
            episodes,
            episodes_batch: None,
            tasks,
        })
    }

    /// The rows of one episode (index into `episodes`).
    pub fn episode_rows(&self, i: usize) -> Result<RecordBatch> {
        let meta = &self.episodes[i];
        let file = &self.files[meta.file];
        let &(start, count) = file.episodes.get(&meta.episode_index).ok_or_else(|| {
            DataError::bad(
                Location::file(&file.path)
                    .episode(meta.episode_index)
                    .field("episode_index"),
                "episode listed in the metadata has no rows in its data file",
            )
        })?;
        Ok(file.batch.slice(start, count))
    }

    /// Check the data rows against the metadata and build the in-memory dataset.
    pub fn to_dataset(&self) -> Result<Dataset> {
        let info = &self.info;
        let mut specs = Vec::new();
        for f in &info.features {
            if DEFAULT_COLUMNS.contains(&f.name.as_str()) || !f.is_numeric() {
                continue;
            }
            let Some(dims) = f.vector_dims() else {
                continue;
            };
            specs.push(FeatureSpec {
                key: f.name.clone(),
                dims,
                dtype: f.dtype.clone(),
                names: f.names.clone(),
            });
        }
        // Every declared column must exist in the data files, and vice versa for numeric ones.
        for file in &self.files {
            for f in &info.features {
                if f.dtype == "video" {
                    continue;
                }
                if file.batch.column_by_name(&f.name).is_none() {
                    return Err(DataError::bad(
                        Location::file(&file.path).field(f.name.clone()),
                        "feature declared in meta/info.json is missing from the data file",
                    ));
                }
            }
        }
        let mut total = 0usize;
        let mut ds = Dataset::new(Format::LeRobot, specs.clone());
        ds.other_features = info
            .features
            .iter()
            .filter(|f| {
                !DEFAULT_COLUMNS.contains(&f.name.as_str())
                    && !specs.iter().any(|s| s.key == f.name)
            })
            .map(|f| OtherFeature {
                key: f.name.clone(),
                dtype: f.dtype.clone(),
                shape: f.shape.clone(),
            })
            .collect();
        ds.version = Some(info.version.clone());
        ds.source = Some(self.root.clone());
        ds.fps = Some(info.fps);
        if let Some(Value::String(r)) = info.raw.get("robot_type") {
            ds.attrs.insert("robot_type".into(), r.clone());
        }
        for (i, meta) in self.episodes.iter().enumerate() {
            let file = &self.files[meta.file];
            let rows = self.episode_rows(i)?;
            let at = |field: &str| {
                Location::file(&file.path)
                    .episode(meta.episode_index)
                    .field(field)
            };
            if rows.num_rows() != meta.length {
                return Err(DataError::bad(
                    at("length"),
                    format!(
                        "metadata says {} frames but the data file has {} rows",
                        meta.length,
                        rows.num_rows()
                    ),
                ));
            }
            let frame_index = int64_column(&rows, "frame_index", &file.path)?;
            if let Some(pos) = frame_index
                .iter()
                .enumerate()
                .position(|(k, &f)| f != k as i64)
            {
                return Err(DataError::bad(
                    at("frame_index"),
                    format!(
                        "frame_index must run 0..{}; row {pos} has {}",
                        meta.length, frame_index[pos]
                    ),
                ));
            }
            if let Some(from) = meta.from_index {
                let index = int64_column(&rows, "index", &file.path)?;
                if index.first().is_some_and(|&v| v != from) {
                    return Err(DataError::bad(
                        at("index"),
                        format!(
                            "first global index is {} but dataset_from_index is {from}",
                            index[0]
                        ),
                    ));
                }
            }
            let task_index = int64_column(&rows, "task_index", &file.path)?;
            let task = match task_index.first() {
                Some(&t) if t >= 0 && (t as usize) < self.tasks.len() => {
                    Some(self.tasks[t as usize].clone())
                }
                Some(&t) => {
                    return Err(DataError::bad(
                        at("task_index"),
                        format!(
                            "task_index {t} is not in the task table ({} tasks)",
                            self.tasks.len()
                        ),
                    ))
                }
                None => meta.tasks.first().cloned(),
            };
            let mut ep = Episode {
                source_index: meta.episode_index,
                len: meta.length,
                task,
                strategy: meta.strategy.clone(),
                checkpoint: meta.checkpoint.clone(),
                success: meta.success,
                ..Default::default()
            };
            let ep_id = meta.episode_index;
            for spec in &specs {
                let col = rows.column_by_name(&spec.key).ok_or_else(|| {
                    DataError::bad(at(&spec.key), "feature column missing from the data file")
                })?;
                let values =
                    column_to_f32(col.as_ref(), spec.dims, &file.path, &spec.key, &|_| ep_id)?;
                ep.features.insert(spec.key.clone(), values);
            }
            if ep.success.is_none() {
                if let Some(s) = ep.feature(crate::keys::NEXT_SUCCESS) {
                    ep.success = Some(if s.iter().any(|&v| v != 0.0) {
                        1.0
                    } else {
                        0.0
                    });
                }
            }
            total += meta.length;
            ds.episodes.push(ep);
        }
        if total != info.total_frames {
            return Err(DataError::bad(
                Location::file(self.root.join("meta/info.json")).field("total_frames"),
                format!(
                    "info.json says {} frames but the data files hold {total}",
                    info.total_frames
                ),
            ));
        }
        ds.validate()?;
        Ok(ds)
    }
}

fn load_data_file(path: &Path) -> Result<DataFile> {
    let batch = read_parquet(path)?;
    let ep = int64_column(&batch, "episode_index", path)?;
    let mut episodes: BTreeMap<i64, (usize, usize)> = BTreeMap::new();
    let mut row = 0;
    while row < ep.len() {
        let e = ep[row];
        let start = row;
        while row < ep.len() && ep[row] == e {
            row += 1;
        }
        if episodes.insert(e, (start, row - start)).is_some() {
            return Err(DataError::bad(
                Location::file(path).episode(e).field("episode_index"),
                "episode rows are not contiguous in the data file",
            ));
        }
    }
    Ok(DataFile {
        path: path.to_path_buf(),
        batch,
        episodes,
    })
}

/// Read a LeRobot dataset at `root`.
pub fn read(root: &Path) -> Result<Dataset> {
    Tables::read(root)?.to_dataset()
}
