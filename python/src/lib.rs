//! `demo_score._native`: the Rust side of the Python package.
//!
//! It runs the same [`demo_score_curate::job`] as the CLI's `curate` — the
//! same checks, errors and output folder — and hands the result back as the
//! typed `scores.json` text plus numpy arrays. `demo_score/__init__.py` turns
//! that into a `Curation` with pandas DataFrames; users call that layer.
//!
//! The GIL is released while classifiers train, so a notebook's other threads
//! (and the progress callback, from the training threads) keep running.

use std::path::PathBuf;
use std::time::Instant;

use demo_score_curate::job::{InputPaths, Inputs};
use demo_score_curate::output::OutputOptions;
use demo_score_curate::scorers::PolicyProbe;
use demo_score_curate::signal::Verdict;
use demo_score_curate::{
    ClassifierKind, CurateConfig, CurateResult, Level, OnNoSignal, Progress, Scorer, ScoresFile,
    Selection, Threshold,
};
use demo_score_data::keys::STATE;
use demo_score_data::{DataError, Dataset, Episode, FeatureSpec, Format, Location};
use numpy::{PyArray1, PyReadonlyArray2};
use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

create_exception!(
    _native,
    DemoScoreError,
    PyException,
    "A curation failed (the CLI would exit 1)."
);
create_exception!(
    _native,
    BadInputError,
    DemoScoreError,
    "The input or an option is wrong; the message names the file, episode and field (the CLI would exit 2)."
);
create_exception!(
    _native,
    NoSignalError,
    DemoScoreError,
    "require_signal=True and the chosen classifier has no signal; nothing was written."
);

fn py_err(e: DataError) -> PyErr {
    if e.is_bad_input() {
        BadInputError::new_err(e.to_string())
    } else {
        DemoScoreError::new_err(e.to_string())
    }
}

fn bad_option(key: &str, message: impl std::fmt::Display) -> PyErr {
    BadInputError::new_err(format!("option '{key}': {message}"))
}

/// A [`CurateConfig`] from the CLI's options as keyword arguments
/// (`lr=3e-4`, `hidden=[8, 8]`, `select="auc"`), validated as the CLI does.
fn config_from(options: Option<&Bound<'_, PyDict>>) -> PyResult<CurateConfig> {
    // As `demo-score curate`: a signal that is not informative keeps every demo.
    let mut cfg = CurateConfig {
        on_no_signal: OnNoSignal::RECOMMENDED,
        ..CurateConfig::default()
    };
    let Some(options) = options else {
        return Ok(cfg);
    };
    for (k, v) in options.iter() {
        let key: String = k.extract()?;
        let get = |what: &str| bad_option(&key, format!("expected {what}, got {v}"));
        match key.as_str() {
            "features" => {
                cfg.features = match v.extract::<String>() {
                    Ok(s) => s.split(',').map(str::to_string).collect(),
                    Err(_) => v.extract().map_err(|_| get("a list of feature keys"))?,
                }
            }
            "rollout_features" => {
                cfg.rollout_features = match v.extract::<String>() {
                    Ok(s) => s.split(',').map(str::to_string).collect(),
                    Err(_) => v.extract().map_err(|_| get("a list of feature keys"))?,
                }
            }
            "normalize" => cfg.normalize = v.extract().map_err(|_| get("a bool"))?,
            "classifier" => {
                cfg.classifier = match v.extract::<String>().map_err(|_| get("a string"))?.as_str()
                {
                    "step" => ClassifierKind::Step,
                    "trajectory" => ClassifierKind::Trajectory,
                    _ => return Err(get("'step' or 'trajectory'")),
                }
            }
            "hidden" => cfg.hidden = v.extract().map_err(|_| get("a list of layer sizes"))?,
            "dropout" => cfg.dropout = v.extract().map_err(|_| get("a number"))?,
            "lr" => cfg.lr = v.extract().map_err(|_| get("a number"))?,
            "weight_decay" => cfg.weight_decay = v.extract().map_err(|_| get("a number"))?,
            "epochs" => cfg.epochs = v.extract().map_err(|_| get("a positive integer"))?,
            "batch" => cfg.batch = v.extract().map_err(|_| get("a positive integer"))?,
            "success_weight" => cfg.success_weight = v.extract().map_err(|_| get("a number"))?,
            "level" => {
                cfg.level = match v.extract::<String>().map_err(|_| get("a string"))?.as_str() {
                    "episode" => Level::Episode,
                    "chunk" => Level::Chunk,
                    _ => return Err(get("'episode' or 'chunk'")),
                }
            }
            "chunk_len" => cfg.chunk_len = v.extract().map_err(|_| get("a positive integer"))?,
            "threshold" => {
                cfg.threshold = match v.extract::<f32>() {
                    Ok(g) => Threshold::Fixed(g),
                    Err(_) => {
                        let s: String = v
                            .extract()
                            .map_err(|_| get("'gamma', 'gamma-states' or a number"))?;
                        Threshold::parse(&s)
                            .ok_or_else(|| get("'gamma', 'gamma-states' or a number"))?
                    }
                }
            }
            "keep_fraction" => cfg.keep_fraction = v.extract().map_err(|_| get("a number"))?,
            "traj_steps" => cfg.traj_steps = v.extract().map_err(|_| get("a positive integer"))?,
            "no_cross_val" => {
                cfg.cross_val = !v.extract::<bool>().map_err(|_| get("a bool"))?;
            }
            "select" => {
                cfg.select = match v.extract::<String>().map_err(|_| get("a string"))?.as_str() {
                    "loss" => Selection::Loss,
                    "auc" => Selection::Auc,
                    "loss-refit" | "loss_refit" => Selection::LossRefit,
                    _ => return Err(get("'loss', 'auc' or 'loss-refit'")),
                }
            }
            "seed" => cfg.seed = v.extract().map_err(|_| get("a non-negative integer"))?,
            "threads" => {
                let t: usize = v.extract().map_err(|_| get("a non-negative integer"))?;
                let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
                cfg.threads = t.min(cores);
            }
            "stability" => cfg.stability = v.extract().map_err(|_| get("a non-negative integer"))?,
            "stability_fraction" => {
                cfg.stability_fraction = v.extract().map_err(|_| get("a number"))?
            }
            "on_no_signal" => {
                cfg.on_no_signal = match v.extract::<String>().map_err(|_| get("a string"))?.as_str() {
                    "threshold" => OnNoSignal::Threshold,
                    "keep-all" | "keep_all" => OnNoSignal::KeepAll,
                    "keep-all-unless-informative" | "keep_all_unless_informative" => {
                        OnNoSignal::KeepAllUnlessInformative
                    }
                    _ => return Err(get("'threshold', 'keep-all' or 'keep-all-unless-informative'")),
                }
            }
            "scorer" => {
                let name: String = v.extract().map_err(|_| get("a string"))?;
                cfg.scorer = Scorer::parse(&name.replace('_', "-")).ok_or_else(|| {
                    get("'demo-score', 'bagged', 'rollout-similarity', 'mutual-info', 'policy-loss', 'gradient-similarity', 'ensemble', 'length', 'random' or 'auto'")
                })?
            }
            "compare_scorers" => cfg.compare_scorers = v.extract().map_err(|_| get("a bool"))?,
            "bags" => cfg.bags = v.extract().map_err(|_| get("a positive integer"))?,
            "bag_keep_frequency" => {
                cfg.bag_keep_frequency = v.extract().map_err(|_| get("a number"))?
            }
            "bag_pool" => {
                cfg.bag_pool = match v.extract::<String>().map_err(|_| get("a string"))?.as_str() {
                    "all" => demo_score_curate::BagPool::All,
                    "informative" => demo_score_curate::BagPool::Informative,
                    _ => return Err(get("'all' or 'informative'")),
                }
            }
            "bag_fraction" => cfg.bag_fraction = v.extract().map_err(|_| get("a number"))?,
            "gradient_ridge" => cfg.gradient_ridge = v.extract().map_err(|_| get("a number"))?,
            "gradient_dims" => cfg.gradient_dims = v.extract().map_err(|_| get("a positive integer"))?,
            "probe_windows" => cfg.probe_windows = v.extract().map_err(|_| get("a positive integer"))?,
            "loss_draws" => cfg.loss_draws = v.extract().map_err(|_| get("a positive integer"))?,
            _ => {
                return Err(bad_option(
                    &key,
                    "unknown; the options are curate's flags with '_' for '-': features, rollout_features, normalize, classifier, hidden, dropout, lr, weight_decay, epochs, batch, success_weight, level, chunk_len, threshold, keep_fraction, traj_steps, no_cross_val, select, seed, threads, stability, stability_fraction, on_no_signal, scorer, compare_scorers, bags, bag_keep_frequency, bag_pool, bag_fraction, gradient_ridge, gradient_dims, probe_windows, loss_draws",
                ))
            }
        }
    }
    cfg.validate()
        .map_err(|e| BadInputError::new_err(e.to_string()))?;
    Ok(cfg)
}

/// The progress callback, called from the training threads with the GIL
/// taken for the call only. Its exceptions are printed, not raised: a
/// broken progress display must not lose a curation.
fn progress_fn(cb: &Option<Py<PyAny>>) -> impl Fn(Progress) + Sync + '_ {
    move |p: Progress| {
        if let Some(cb) = cb {
            Python::attach(|py| {
                if let Err(e) = cb.call1(py, (p.candidate, p.epoch, p.epochs, p.val_loss)) {
                    e.print(py);
                }
            });
        }
    }
}

/// The user's own policy as curate's policy probe: a Python object with
/// `frame_losses(dataset, episodes)` (one 1-D array per episode: its
/// per-frame training loss) and `gradients(dataset, episodes, prefix)` (an
/// episodes × d array: each episode's loss gradient over its first `prefix`
/// frames, all when None, projected the same way every call). `dataset`
/// names what is asked about: "demos", or "rollouts[k]" for the k-th
/// rollout set in the order given (a `val` set last). Called with the GIL
/// taken for the call only.
struct PyProbe<'a> {
    obj: &'a Py<PyAny>,
    /// Each dataset's address and name (addresses as integers, so the probe
    /// can cross into the GIL-free section).
    names: Vec<(usize, String)>,
}

impl<'a> PyProbe<'a> {
    fn new(obj: &'a Py<PyAny>, inputs: &Inputs) -> PyProbe<'a> {
        let mut names = vec![(
            &inputs.demos as *const Dataset as usize,
            "demos".to_string(),
        )];
        for (k, (_, d)) in inputs.sets.iter().enumerate() {
            names.push((d as *const Dataset as usize, format!("rollouts[{k}]")));
        }
        PyProbe { obj, names }
    }

    fn name(&self, ds: &Dataset) -> Result<&str, DataError> {
        let at = ds as *const Dataset as usize;
        self.names
            .iter()
            .find(|(p, _)| *p == at)
            .map(|(_, n)| n.as_str())
            .ok_or_else(|| {
                DataError::runtime("policy_probe", "asked about a dataset it was not given")
            })
    }

    fn failed(method: &str, e: impl std::fmt::Display) -> DataError {
        DataError::runtime(format!("policy_probe.{method}"), e)
    }
}

impl PolicyProbe for PyProbe<'_> {
    fn frame_losses(&self, ds: &Dataset, episodes: &[usize]) -> Result<Vec<Vec<f32>>, DataError> {
        let name = self.name(ds)?;
        let out: Vec<Vec<f32>> = Python::attach(|py| {
            self.obj
                .call_method1(py, "frame_losses", (name, episodes.to_vec()))
                .and_then(|r| r.extract::<Vec<Vec<f32>>>(py))
        })
        .map_err(|e| PyProbe::failed("frame_losses", e))?;
        if out.len() != episodes.len() {
            return Err(PyProbe::failed(
                "frame_losses",
                format!(
                    "{name}: asked for {} episodes, got {}",
                    episodes.len(),
                    out.len()
                ),
            ));
        }
        for (&e, f) in episodes.iter().zip(&out) {
            let len = ds.episodes.get(e).map_or(0, |ep| ep.len);
            if f.len() != len {
                return Err(PyProbe::failed(
                    "frame_losses",
                    format!("{name} episode {e}: {len} frames, got {} losses", f.len()),
                ));
            }
        }
        Ok(out)
    }

    fn gradients(
        &self,
        ds: &Dataset,
        episodes: &[usize],
        prefix: Option<usize>,
    ) -> Result<Vec<Vec<f32>>, DataError> {
        let name = self.name(ds)?;
        let out: Vec<Vec<f32>> = Python::attach(|py| {
            self.obj
                .call_method1(py, "gradients", (name, episodes.to_vec(), prefix))
                .and_then(|r| r.extract::<Vec<Vec<f32>>>(py))
        })
        .map_err(|e| PyProbe::failed("gradients", e))?;
        let d = out.first().map_or(0, Vec::len);
        if out.len() != episodes.len() || d == 0 || out.iter().any(|g| g.len() != d) {
            return Err(PyProbe::failed(
                "gradients",
                format!(
                    "{name}: expected {} rows of one width ≥ 1, got {} rows",
                    episodes.len(),
                    out.len()
                ),
            ));
        }
        Ok(out)
    }
}

/// What to write, and when to refuse to.
struct Writing {
    out: Option<PathBuf>,
    dry_run: bool,
    report: bool,
    require_signal: bool,
}

/// Curate, write when asked, and return what `Curation` is built from.
fn run(
    py: Python<'_>,
    inputs: Inputs,
    cfg: CurateConfig,
    writing: Writing,
    progress: Option<Py<PyAny>>,
    policy_probe: Option<Py<PyAny>>,
) -> PyResult<Py<PyDict>> {
    let Writing {
        out,
        dry_run,
        report,
        require_signal,
    } = writing;
    if report && out.is_none() {
        return Err(BadInputError::new_err(
            "report: the report is written into the output folder; give out=PATH",
        ));
    }
    let readiness = inputs.readiness().lines();
    let started = Instant::now();
    let result: CurateResult = py
        .detach(|| {
            let probe = policy_probe.as_ref().map(|obj| PyProbe::new(obj, &inputs));
            inputs.curate(
                &cfg,
                probe.as_ref().map(|p| p as &dyn PolicyProbe),
                &progress_fn(&progress),
            )
        })
        .map_err(py_err)?;
    let elapsed = started.elapsed().as_secs_f64();
    if require_signal && result.signal.verdict == Verdict::NoSignal {
        return Err(NoSignalError::new_err(format!(
            "require_signal: the chosen classifier has no signal; nothing was written ({})",
            result.signal.line()
        )));
    }
    let file = match &out {
        Some(dir) => {
            let written = py
                .detach(|| inputs.write(dir, &result, &cfg, &OutputOptions { dry_run, report }))
                .map_err(py_err)?;
            ScoresFile::new(&inputs.demos, &result, written.summary)
        }
        None => inputs.scores(&result, &cfg),
    };
    let json = serde_json::to_string(&file)
        .map_err(|e| DemoScoreError::new_err(format!("serialising the scores: {e}")))?;
    let d = PyDict::new(py);
    d.set_item("scores_json", json)?;
    let steps = PyList::empty(py);
    for s in &result.step_scores {
        steps.append(PyArray1::from_slice(py, s))?;
    }
    d.set_item("step_scores", steps)?;
    let curves = PyList::empty(py);
    for c in &result.candidates {
        curves.append((c.name.clone(), c.curve.clone()))?;
    }
    d.set_item("loss_curves", curves)?;
    d.set_item("readiness", readiness)?;
    d.set_item("elapsed_s", elapsed)?;
    d.set_item("out", out.map(|p| p.display().to_string()))?;
    Ok(d.unbind())
}

/// Curate datasets on disk, exactly as `demo-score curate` does.
#[pyfunction]
#[pyo3(signature = (demos, rollouts, val=None, labels=Vec::new(), success_reward=None, out=None, dry_run=false, report=false, require_signal=false, options=None, progress=None, policy_probe=None))]
#[allow(clippy::too_many_arguments)]
fn curate_paths(
    py: Python<'_>,
    demos: PathBuf,
    rollouts: Vec<PathBuf>,
    val: Option<PathBuf>,
    labels: Vec<PathBuf>,
    success_reward: Option<f32>,
    out: Option<PathBuf>,
    dry_run: bool,
    report: bool,
    require_signal: bool,
    options: Option<Bound<'_, PyDict>>,
    progress: Option<Py<PyAny>>,
    policy_probe: Option<Py<PyAny>>,
) -> PyResult<Py<PyDict>> {
    let cfg = config_from(options.as_ref())?;
    let paths = InputPaths {
        demos,
        rollouts,
        val,
        labels,
        success_reward,
    };
    let inputs = py.detach(|| paths.open(out.as_deref())).map_err(py_err)?;
    run(
        py,
        inputs,
        cfg,
        Writing {
            out,
            dry_run,
            report,
            require_signal,
        },
        progress,
        policy_probe,
    )
}

/// One in-memory dataset of `observation.state` episodes, labelled as errors
/// will name it (`demos`, `rollouts[1]`).
fn dataset_of(
    label: &str,
    episodes: &[PyReadonlyArray2<'_, f32>],
    success: Option<&[f32]>,
    strategies: Option<&[Option<String>]>,
    dims: &mut Option<usize>,
    fps: Option<f64>,
) -> PyResult<Dataset> {
    let at = |e: usize| Location::file(label).episode(e as i64).field(STATE);
    if episodes.is_empty() {
        return Err(py_err(DataError::bad(
            Location::file(label),
            "no episodes given",
        )));
    }
    for (what, n) in [
        ("success labels", success.map(<[f32]>::len)),
        ("strategies", strategies.map(<[Option<String>]>::len)),
    ] {
        if let Some(n) = n {
            if n != episodes.len() {
                return Err(py_err(DataError::bad(
                    Location::file(label),
                    format!("{} episodes but {n} {what}", episodes.len()),
                )));
            }
        }
    }
    let mut out = Vec::with_capacity(episodes.len());
    for (e, a) in episodes.iter().enumerate() {
        let (len, d) = a.as_array().dim();
        if len == 0 {
            return Err(py_err(DataError::bad(at(e), "the episode has no frames")));
        }
        match dims {
            Some(want) if *want != d => {
                return Err(py_err(DataError::bad(
                    at(e),
                    format!("{d} dims per frame, but the first demo has {want}"),
                )))
            }
            _ => *dims = Some(d),
        }
        let values: Vec<f32> = match a.as_slice() {
            Ok(s) => s.to_vec(),
            Err(_) => a.as_array().iter().copied().collect(),
        };
        let mut features = std::collections::BTreeMap::new();
        features.insert(STATE.to_string(), values);
        out.push(Episode {
            source_index: e as i64,
            len,
            features,
            task: None,
            success: success.map(|s| s[e]),
            checkpoint: None,
            strategy: strategies.and_then(|s| s[e].clone()),
        });
    }
    let mut ds = Dataset::new(
        Format::LeRobot,
        vec![FeatureSpec::new(STATE, dims.unwrap_or(0))],
    );
    ds.label = Some(label.to_string());
    ds.fps = fps;
    ds.episodes = out;
    ds.validate().map_err(py_err)?;
    Ok(ds)
}

/// Curate demos and rollouts given as arrays (frames × dims, float32), for
/// data in no format demo-score reads. The last rollout set is held out.
#[pyfunction]
#[pyo3(signature = (demos, rollouts, success, demo_strategies=None, val_given=false, fps=None, out=None, dry_run=false, report=false, require_signal=false, options=None, progress=None, policy_probe=None))]
#[allow(clippy::too_many_arguments)]
fn curate_arrays(
    py: Python<'_>,
    demos: Vec<PyReadonlyArray2<'_, f32>>,
    rollouts: Vec<Vec<PyReadonlyArray2<'_, f32>>>,
    success: Vec<Vec<f32>>,
    demo_strategies: Option<Vec<Option<String>>>,
    val_given: bool,
    fps: Option<f64>,
    out: Option<PathBuf>,
    dry_run: bool,
    report: bool,
    require_signal: bool,
    options: Option<Bound<'_, PyDict>>,
    progress: Option<Py<PyAny>>,
    policy_probe: Option<Py<PyAny>>,
) -> PyResult<Py<PyDict>> {
    let cfg = config_from(options.as_ref())?;
    if success.len() != rollouts.len() {
        return Err(BadInputError::new_err(format!(
            "success: {} rollout sets but {} lists of labels",
            rollouts.len(),
            success.len()
        )));
    }
    let mut dims = None;
    let demo_ds = dataset_of(
        "demos",
        &demos,
        None,
        demo_strategies.as_deref(),
        &mut dims,
        fps,
    )?;
    let mut sets = Vec::new();
    for (k, (eps, labels)) in rollouts.iter().zip(&success).enumerate() {
        let name = format!("rollouts[{k}]");
        let ds = dataset_of(&name, eps, Some(labels), None, &mut dims, fps)?;
        sets.push((name, ds));
    }
    let inputs = Inputs {
        demos: demo_ds,
        sets,
        val_given,
    };
    run(
        py,
        inputs,
        cfg,
        Writing {
            out,
            dry_run,
            report,
            require_signal,
        },
        progress,
        policy_probe,
    )
}

/// The extension module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(curate_paths, m)?)?;
    m.add_function(wrap_pyfunction!(curate_arrays, m)?)?;
    m.add("DemoScoreError", m.py().get_type::<DemoScoreError>())?;
    m.add("BadInputError", m.py().get_type::<BadInputError>())?;
    m.add("NoSignalError", m.py().get_type::<NoSignalError>())?;
    m.add("STATE_KEY", STATE)?;
    Ok(())
}
