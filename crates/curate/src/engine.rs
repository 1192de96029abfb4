//! Algorithm 1, steps 3–5: train one classifier per training checkpoint,
//! choose (checkpoint, epoch) by held-out BCE (or AUROC), set γ, score and filter.

use demo_score_data::{DataError, Dataset, Location};
use rayon::prelude::*;
use serde::Serialize;

use crate::config::{ClassifierKind, CurateConfig, Kernel, Level, Selection, Threshold};
use crate::coverage::{coverage, Coverage};
use crate::features::{check_same_dims, Normalizer, StateMatrix};
use crate::lanes;
use crate::mlp::{AdamW, Grads, Mlp, Trainer};
use crate::rng::Rng;
use crate::selection::held_out_criterion;
pub use crate::selection::{auroc, CandidateReport, Progress};
use crate::signal::{measure, Signal};
#[cfg(feature = "trajectory")]
use crate::traj;

/// (rollout set, episodes in it).
type EpisodeList = (usize, Vec<usize>);

/// A labelled rollout dataset from one checkpoint.
pub struct RolloutSet<'a> {
    /// How the set is named in reports (its path or checkpoint id).
    pub name: String,
    /// The rollouts, labelled.
    pub data: &'a Dataset,
}

/// A successful rollout's score, and whether it clears γ.
#[derive(Debug, Clone, Serialize)]
pub struct RolloutScore {
    /// Index into the rollout sets as given (validation set last).
    pub set: usize,
    /// Position of the episode in its set.
    pub episode: usize,
    /// Its score (mean state probability).
    pub score: f32,
    /// Whether it is kept (score above γ).
    pub keep: bool,
    /// Median distance of its frames to the nearest demo frame, in units of
    /// the demos' own spacing (coverage reversed: 1 = as close as one demo is
    /// to the others; far rollouts show the policy doing what no demo did).
    pub distance_to_demos: f32,
}

/// Fill each successful rollout's distance to the demos.
fn rollout_distances(set_m: &[StateMatrix], scores: &mut [RolloutScore], demos: &StateMatrix) {
    if scores.is_empty() || demos.episodes() < 2 {
        return;
    }
    let mut all = StateMatrix {
        dims: demos.dims,
        values: Vec::new(),
        offsets: vec![0],
    };
    for r in scores.iter() {
        let m = &set_m[r.set];
        all.values.extend_from_slice(m.episode(r.episode));
        all.offsets
            .push(all.offsets.last().unwrap_or(&0) + m.episode_len(r.episode));
    }
    let c = coverage(&all, demos);
    for (r, d) in scores.iter_mut().zip(&c.distance) {
        r.distance_to_demos = *d;
    }
}

/// A kept policy-training window of a demo (`level = chunk`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Window {
    /// The demo (position in the demos).
    pub episode: usize,
    /// First frame.
    pub start: usize,
    /// One past the last frame.
    pub end: usize,
}

/// A whole curation: the chosen classifier, γ, every demo's score and keep flag.
#[derive(Debug, Clone)]
pub struct CurateResult {
    /// The threshold γ.
    pub gamma: f32,
    /// Index of the chosen candidate in `candidates`.
    pub chosen: usize,
    /// Every candidate classifier, in checkpoint order.
    pub candidates: Vec<CandidateReport>,
    /// Per demo: its score.
    pub demo_scores: Vec<f32>,
    /// Per demo: kept (score above γ)?
    pub demo_keep: Vec<bool>,
    /// Per demo, per frame: classifier probability.
    pub step_scores: Vec<Vec<f32>>,
    /// Per demo, per frame: training weight (keep flag of the episode, or of the
    /// window starting at that frame at chunk level).
    pub weights: Vec<Vec<f32>>,
    /// Chunk level: the kept training windows.
    pub kept_windows: Vec<Window>,
    /// Chunk level: training windows in all.
    pub windows_total: usize,
    /// Every successful rollout's score and keep flag.
    pub rollout_scores: Vec<RolloutScore>,
    /// The input standardisation, with `normalize`.
    pub normalizer: Option<Normalizer>,
    /// The feature keys used (after defaulting) and their total width.
    pub features: Vec<String>,
    /// Total width of `features`.
    pub input_dims: usize,
    /// How much of each demo lies outside the chosen classifier's training
    /// rollouts (where its score is extrapolation).
    pub coverage: Coverage,
    /// Whether the chosen classifier knows anything, from the held-out rollouts.
    pub signal: Signal,
    /// Everything was kept because the verdict was *no signal* and
    /// `on_no_signal` is `keep-all`.
    pub kept_all_for_no_signal: bool,
    /// The keep set's agreement across subsamples of the rollouts, when
    /// `stability` asked for it ([`crate::job::Inputs::curate`] measures it).
    pub stability: Option<crate::stability::Stability>,
    /// The chosen classifier on the held-out rollouts, per frame: what the
    /// other scorers' held-out check compares against ([`crate::scorers`]).
    pub held_out: HeldOutScores,
    /// Every scorer side by side and the one whose keep set this is, when
    /// `scorer` or `compare_scorers` asked for them ([`crate::job`] sets it).
    pub scorers: Option<crate::scorers::Comparison>,
}

/// The held-out rollouts as the chosen classifier scored them.
#[derive(Debug, Clone, Default)]
pub struct HeldOutScores {
    /// Index of their rollout set (the last with cross-validation).
    pub set: usize,
    /// Their positions in that set.
    pub episodes: Vec<usize>,
    /// Per held-out rollout, per frame: the classifier's probability (the
    /// trajectory classifier's one probability repeated on every frame).
    pub probs: Vec<Vec<f32>>,
    /// Per held-out rollout: its success label.
    pub labels: Vec<f32>,
}

/// Why a build without the `trajectory` feature refuses the trajectory classifier.
pub const TRAJECTORY_MISSING: &str = "the trajectory classifier needs LibTorch, and this build has no `trajectory` feature (the Python package leaves LibTorch out so it never loads a second one beside your torch): run it with the demo-score CLI";

fn bad(ds: &Dataset, message: impl Into<String>) -> DataError {
    DataError::bad(Location::file(ds.origin()), message)
}

/// Episode labels of a rollout set, checked: every episode labelled, and both
/// outcomes present.
fn labels_of(set: &RolloutSet, need_both: bool) -> Result<Vec<f32>, DataError> {
    let mut labels = Vec::with_capacity(set.data.episodes.len());
    for ep in &set.data.episodes {
        let l = ep.success.ok_or_else(|| {
            DataError::bad(
                Location::file(set.data.origin())
                    .episode(ep.source_index)
                    .field("success"),
                "rollout has no success label (use next.success, --success-reward or --labels)",
            )
        })?;
        labels.push(l);
    }
    if need_both {
        let successes = labels.iter().filter(|&&l| l >= 0.5).count();
        if successes == 0 || successes == labels.len() {
            return Err(bad(
                set.data,
                format!(
                    "rollout set of checkpoint '{}' has only {} ({} rollouts); the classifier needs both successes and failures",
                    set.name,
                    if successes == 0 { "failures" } else { "successes" },
                    labels.len()
                ),
            ));
        }
    }
    Ok(labels)
}

/// Per-state training data of one candidate.
struct TrainData {
    states: Vec<f32>,
    labels: Vec<f32>,
    weights: Vec<f32>,
    /// Episode boundaries, for γ.
    offsets: Vec<usize>,
    rollouts: usize,
    successes: usize,
}

/// The frames of `episodes` of `m`, as a matrix of their own.
#[cfg(feature = "trajectory")]
fn select(m: &StateMatrix, episodes: &[usize]) -> StateMatrix {
    let mut out = StateMatrix {
        dims: m.dims,
        values: Vec::new(),
        offsets: vec![0],
    };
    for &e in episodes {
        out.values.extend_from_slice(m.episode(e));
        out.offsets
            .push(out.offsets.last().unwrap_or(&0) + m.episode_len(e));
    }
    out
}

fn gather(m: &StateMatrix, labels: &[f32], episodes: &[usize], cfg: &CurateConfig) -> TrainData {
    let mut d = TrainData {
        states: Vec::new(),
        labels: Vec::new(),
        weights: Vec::new(),
        offsets: vec![0],
        rollouts: episodes.len(),
        successes: 0,
    };
    for &e in episodes {
        let len = m.episode_len(e);
        d.states.extend_from_slice(m.episode(e));
        d.labels.extend(std::iter::repeat_n(labels[e], len));
        d.weights
            .extend(std::iter::repeat_n(cfg.state_weight(labels[e]), len));
        d.offsets.push(d.offsets.last().unwrap_or(&0) + len);
        if labels[e] >= 0.5 {
            d.successes += 1;
        }
    }
    d
}

struct Trained {
    model: Mlp,
    report: CandidateReport,
}

/// The held-out rollouts every candidate is scored on after each epoch,
/// packed once for the lane kernels.
struct HeldOut<'a> {
    data: &'a TrainData,
    packed: Option<lanes::Packed>,
}

impl HeldOut<'_> {
    /// (BCE or bias-refit BCE, AUROC where the rule needs it) of `model`.
    fn criterion(&self, model: &Mlp, cfg: &CurateConfig, buf: &mut [f32]) -> (f64, Option<f64>) {
        let (states, labels) = (&self.data.states, &self.data.labels);
        let logits = |buf: &mut [f32]| match &self.packed {
            Some(p) => lanes::logits(model, p, buf),
            None => model.logits_per_state(states, buf),
        };
        let loss = match (cfg.select, &self.packed) {
            (Selection::LossRefit, _) => {
                logits(buf);
                crate::selection::bias_refit_bce(buf, labels)
            }
            (_, Some(p)) => lanes::bce_sum(model, p, labels) / labels.len().max(1) as f64,
            (_, None) => model.mean_bce_per_state(states, labels),
        };
        let auc = (cfg.select == Selection::Auc).then(|| {
            logits(buf);
            buf.iter_mut().for_each(|z| *z = crate::mlp::sigmoid(*z));
            auroc(buf, labels)
        });
        (loss, auc)
    }
}

/// How a candidate computes its gradients: per state (any shape, and the
/// reference), or sixteen states at a time (the [8, 8] shape).
enum Stepper {
    PerState {
        trainer: Trainer,
        x: Vec<f32>,
        y: Vec<f32>,
        w: Vec<f32>,
    },
    Lanes {
        batch: lanes::Batch,
        acc: Box<lanes::Accumulators>,
        grads: Grads,
    },
}

/// One candidate's training, resumable between chunks of epochs so that the
/// worker threads can take turns on the candidates ([`train_all`]).
struct CandidateRun<'a> {
    k: usize,
    name: &'a str,
    train: &'a TrainData,
    rng: Rng,
    model: Mlp,
    opt: AdamW,
    stepper: Stepper,
    order: Vec<u32>,
    epoch: usize,
    epochs: usize,
    /// (criterion loss, AUROC, epoch, model) of the best epoch so far.
    best: (f64, Option<f64>, usize, Mlp),
    curve: Vec<f64>,
    val_buf: Vec<f32>,
}

impl<'a> CandidateRun<'a> {
    fn new(
        k: usize,
        name: &'a str,
        dims: usize,
        train: &'a TrainData,
        val_len: usize,
        cfg: &CurateConfig,
    ) -> Self {
        let mut rng = Rng::derive(cfg.seed, k as u64 + 1);
        let model = Mlp::new(dims, &cfg.hidden, &mut rng);
        let opt = AdamW::new(&model, cfg.lr, cfg.weight_decay);
        let batch = cfg.batch.max(1);
        let stepper = if cfg.kernel == Kernel::Lanes && lanes::handles(&model) {
            Stepper::Lanes {
                batch: lanes::Batch::new(batch, dims),
                acc: Box::new(lanes::Accumulators::new(dims)),
                grads: lanes::grads_for(&model),
            }
        } else {
            Stepper::PerState {
                trainer: Trainer::new(&model, batch, cfg.dropout),
                x: vec![0f32; batch * dims],
                y: vec![0f32; batch],
                w: vec![0f32; batch],
            }
        };
        let epochs = cfg.epochs();
        CandidateRun {
            k,
            name,
            train,
            best: (f64::INFINITY, None, 0, model.clone()),
            rng,
            model,
            opt,
            stepper,
            order: (0..train.labels.len() as u32).collect(),
            epoch: 0,
            epochs,
            curve: Vec::with_capacity(epochs),
            val_buf: vec![0f32; val_len],
        }
    }

    fn remaining(&self) -> usize {
        self.epochs - self.epoch
    }

    /// Train up to `n` more epochs, each followed by the held-out pass.
    fn run_epochs(
        &mut self,
        n: usize,
        val: &HeldOut,
        cfg: &CurateConfig,
        progress: &(dyn Fn(Progress) + Sync),
    ) {
        let dims = self.model.input_dims();
        let batch = cfg.batch.max(1);
        let t = self.train;
        for _ in 0..n.min(self.remaining()) {
            self.rng.shuffle(&mut self.order);
            for chunk in self.order.chunks(batch) {
                match &mut self.stepper {
                    Stepper::Lanes { batch, acc, grads } => {
                        batch.fill(
                            chunk,
                            &t.states,
                            &t.labels,
                            &t.weights,
                            cfg.dropout,
                            &mut self.rng,
                        );
                        lanes::train_step(&self.model, batch, cfg.dropout, acc, grads);
                        self.opt.update(&mut self.model, grads);
                    }
                    Stepper::PerState { trainer, x, y, w } => {
                        let b = chunk.len();
                        for (r, &i) in chunk.iter().enumerate() {
                            let i = i as usize;
                            x[r * dims..(r + 1) * dims]
                                .copy_from_slice(&t.states[i * dims..(i + 1) * dims]);
                            y[r] = t.labels[i];
                            w[r] = t.weights[i];
                        }
                        trainer.step(&self.model, &x[..b * dims], &y[..b], &w[..b], &mut self.rng);
                        self.opt.update(&mut self.model, &trainer.grads);
                    }
                }
            }
            self.epoch += 1;
            let (loss, auc) = val.criterion(&self.model, cfg, &mut self.val_buf);
            self.curve.push(loss);
            // Strictly better only: ties keep the earlier epoch, deterministically.
            if held_out_criterion(loss, auc) < held_out_criterion(self.best.0, self.best.1) {
                self.best = (loss, auc, self.epoch, self.model.clone());
            }
            progress(Progress {
                candidate: self.k,
                epoch: self.epoch,
                epochs: self.epochs,
                val_loss: loss,
            });
        }
    }

    fn finish(self) -> Trained {
        let (best_loss, best_auc, best_epoch, model) = self.best;
        Trained {
            model,
            report: CandidateReport {
                checkpoint: self.k,
                name: self.name.to_string(),
                train_rollouts: self.train.rollouts,
                train_states: self.train.labels.len(),
                train_successes: self.train.successes,
                best_epoch,
                best_loss,
                best_auc,
                curve: self.curve,
            },
        }
    }
}

/// Epochs a worker trains a candidate before it may switch to another.
const EPOCHS_PER_TURN: usize = 25;

/// Train every candidate on `threads` workers. Candidates are resumable, so
/// a worker that finishes a turn takes whichever waiting candidate has the
/// most epochs left: three candidates on two cores keep both busy to the
/// end (1.5 candidates' time, not 2). A candidate's arithmetic does not
/// depend on which worker ran it, so the results are the same for any
/// thread count.
fn train_all(
    mut runs: Vec<CandidateRun>,
    threads: usize,
    val: &HeldOut,
    cfg: &CurateConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Vec<Trained> {
    use std::sync::{Condvar, Mutex};
    let total = runs.len();
    if threads <= 1 || total <= 1 {
        for r in &mut runs {
            let n = r.remaining();
            r.run_epochs(n, val, cfg, progress);
        }
        return runs.into_iter().map(CandidateRun::finish).collect();
    }
    struct Queue<'a> {
        waiting: Vec<CandidateRun<'a>>,
        done: Vec<CandidateRun<'a>>,
    }
    let queue = Mutex::new(Queue {
        waiting: runs,
        done: Vec::new(),
    });
    let turn_over = Condvar::new();
    std::thread::scope(|scope| {
        for _ in 0..threads.min(total) {
            scope.spawn(|| loop {
                let mut run = {
                    let mut q = queue.lock().unwrap_or_else(|e| e.into_inner());
                    loop {
                        if q.done.len() == total {
                            return;
                        }
                        let most = (0..q.waiting.len()).max_by_key(|&i| {
                            (q.waiting[i].remaining(), std::cmp::Reverse(q.waiting[i].k))
                        });
                        if let Some(i) = most {
                            break q.waiting.swap_remove(i);
                        }
                        // Every unfinished candidate is being trained elsewhere.
                        q = turn_over.wait(q).unwrap_or_else(|e| e.into_inner());
                    }
                };
                run.run_epochs(EPOCHS_PER_TURN, val, cfg, progress);
                let mut q = queue.lock().unwrap_or_else(|e| e.into_inner());
                if run.remaining() == 0 {
                    q.done.push(run);
                } else {
                    q.waiting.push(run);
                }
                turn_over.notify_all();
            });
        }
    });
    let mut done = queue.into_inner().unwrap_or_else(|e| e.into_inner()).done;
    done.sort_by_key(|r| r.k);
    done.into_iter().map(CandidateRun::finish).collect()
}

impl CandidateReport {
    /// What the choice between candidates minimises at `best_epoch`.
    pub fn criterion(&self) -> f64 {
        held_out_criterion(self.best_loss, self.best_auc)
    }
}

/// Mean of per-episode means (`Gamma`) or of all states (`GammaStates`).
pub fn gamma_from(probs: &[f32], offsets: &[usize], threshold: Threshold) -> f32 {
    match threshold {
        Threshold::Fixed(v) => v,
        Threshold::GammaStates => {
            (probs.iter().map(|&p| p as f64).sum::<f64>() / probs.len().max(1) as f64) as f32
        }
        Threshold::Gamma => {
            let eps = offsets.len().saturating_sub(1);
            let mut total = 0f64;
            for e in 0..eps {
                let s = &probs[offsets[e]..offsets[e + 1]];
                total += s.iter().map(|&p| p as f64).sum::<f64>() / s.len().max(1) as f64;
            }
            (total / eps.max(1) as f64) as f32
        }
    }
}

/// Keep rule: score > γ, or the top `fraction` of demos by score (ties by index).
pub fn keep_rule(scores: &[f32], gamma: f32, keep_fraction: Option<f32>) -> Vec<bool> {
    match keep_fraction {
        None => scores.iter().map(|&s| s > gamma).collect(),
        Some(f) => top_k(
            scores,
            ((f.clamp(0.0, 1.0) as f64) * scores.len() as f64).ceil() as usize,
        ),
    }
}

/// The `k` highest scores kept (ties by index).
pub(crate) fn top_k(scores: &[f32], k: usize) -> Vec<bool> {
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    let mut keep = vec![false; scores.len()];
    for &i in order.iter().take(k) {
        keep[i] = true;
    }
    keep
}

/// The mean step score of the window starting at each frame (length `len`,
/// clipped at the end).
fn window_means(step: &[f32], len: usize) -> Vec<f64> {
    let n = step.len();
    let mut prefix = vec![0f64; n + 1];
    for i in 0..n {
        prefix[i + 1] = prefix[i] + step[i] as f64;
    }
    (0..n)
        .map(|t| {
            let end = (t + len.max(1)).min(n);
            (prefix[end] - prefix[t]) / (end - t) as f64
        })
        .collect()
}

/// Chunk level: the window starting at each frame (length `len`, clipped at the
/// end) is kept when its mean step score ≥ γ. Returns per-frame flags.
pub fn window_flags(step: &[f32], len: usize, gamma: f32) -> Vec<bool> {
    window_means(step, len)
        .into_iter()
        .map(|mean| mean >= gamma as f64)
        .collect()
}

/// Per demo, the window flags as (keep, per-frame weights, kept windows).
pub(crate) fn kept_windows(
    flags: &[Vec<bool>],
    len: usize,
) -> (Vec<bool>, Vec<Vec<f32>>, Vec<Window>) {
    let mut windows = Vec::new();
    for (e, f) in flags.iter().enumerate() {
        for (t, _) in f.iter().enumerate().filter(|(_, &k)| k) {
            windows.push(Window {
                episode: e,
                start: t,
                end: (t + len.max(1)).min(f.len()),
            });
        }
    }
    let keep = flags.iter().map(|f| f.iter().any(|&k| k)).collect();
    let weights = flags
        .iter()
        .map(|f| f.iter().map(|&k| if k { 1.0 } else { 0.0 }).collect())
        .collect();
    (keep, weights, windows)
}

/// Chunk level for a scorer other than the classifier: the `k` windows (of
/// length `len`, one starting at each frame) with the highest mean frame
/// score, ties at the cut kept. Frame scores of different scorers are on
/// different scales, so the cut is a count (demo-score's, as at the episode
/// level), not γ. Returns (per-demo keep, per-frame weights, windows, total).
pub fn top_windows(
    frame_scores: &[Vec<f32>],
    len: usize,
    k: usize,
) -> (Vec<bool>, Vec<Vec<f32>>, Vec<Window>, usize) {
    let means: Vec<Vec<f64>> = frame_scores.iter().map(|s| window_means(s, len)).collect();
    let mut all: Vec<f64> = means.iter().flatten().copied().collect();
    let total = all.len();
    all.sort_by(|a, b| b.total_cmp(a));
    let cut = match k {
        0 => f64::INFINITY,
        k if k >= total => f64::NEG_INFINITY,
        k => all[k - 1],
    };
    let flags: Vec<Vec<bool>> = means
        .iter()
        .map(|m| m.iter().map(|&x| x >= cut).collect())
        .collect();
    let (keep, weights, windows) = kept_windows(&flags, len);
    (keep, weights, windows, total)
}

/// Score every frame of `m` with `model`, in parallel.
pub fn score_states(model: &Mlp, m: &StateMatrix) -> Vec<f32> {
    let mut out = vec![0f32; m.frames()];
    const CHUNK: usize = 4096;
    out.par_chunks_mut(CHUNK)
        .zip(m.values.par_chunks(CHUNK * m.dims))
        .for_each(|(o, x)| model.predict(x, o));
    out
}

fn episode_means(probs: &[f32], offsets: &[usize]) -> Vec<f32> {
    (0..offsets.len() - 1)
        .map(|e| {
            let s = &probs[offsets[e]..offsets[e + 1]];
            (s.iter().map(|&p| p as f64).sum::<f64>() / s.len().max(1) as f64) as f32
        })
        .collect()
}

/// Run Demo-SCORE. `train` are the rollout sets of the training checkpoints in
/// order; `val` the held-out set (required unless `cfg.cross_val` is false, in
/// which case `train` must hold exactly one set, split 50/50).
pub fn curate(
    demos: &Dataset,
    train: &[RolloutSet],
    val: Option<&RolloutSet>,
    cfg: &CurateConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<CurateResult, DataError> {
    let mut r = score(demos, train, val, cfg, progress)?;
    if cfg.on_no_signal.keeps_all(r.signal.verdict) {
        keep_everything(&mut r, cfg);
    }
    Ok(r)
}

/// Every demo (every window at chunk level) and every successful rollout
/// kept; the scores and γ stay as measured.
pub(crate) fn keep_everything(r: &mut CurateResult, cfg: &CurateConfig) {
    let all = CurateConfig {
        keep_fraction: None,
        ..cfg.clone()
    };
    let (keep, weights, windows, total) =
        decide(&r.demo_scores, &r.step_scores, f32::NEG_INFINITY, &all);
    r.demo_keep = keep;
    r.weights = weights;
    r.kept_windows = windows;
    r.windows_total = total;
    for s in &mut r.rollout_scores {
        s.keep = true;
    }
    r.kept_all_for_no_signal = true;
}

/// Train, choose and score: [`curate`] before `on_no_signal` applies.
fn score(
    demos: &Dataset,
    train: &[RolloutSet],
    val: Option<&RolloutSet>,
    cfg: &CurateConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<CurateResult, DataError> {
    if train.is_empty() {
        return Err(bad(demos, "no rollouts given: Demo-SCORE needs labelled rollouts of at least two checkpoints (or one with --no-cross-val)"));
    }
    if cfg.cross_val && val.is_none() {
        return Err(bad(train[0].data, "only one rollout set (checkpoint) given: cross-validation needs a held-out checkpoint; give rollouts of two or more checkpoints, --val PATH, or --no-cross-val"));
    }
    if !cfg.cross_val && train.len() != 1 {
        return Err(bad(
            train[0].data,
            "--no-cross-val trains on one checkpoint: give exactly one rollout set",
        ));
    }
    let keys = cfg.demo_keys(demos);
    let set_keys = cfg.rollout_keys(demos);
    let all_sets: Vec<&RolloutSet> = train.iter().chain(val).collect();
    for s in &all_sets {
        if s.data.format != demos.format && cfg.features.is_empty() {
            return Err(bad(
                s.data,
                format!(
                    "these rollouts are {} and the demos {}, whose default features differ ({} vs {}): name them with --features (the demos') and --rollout-features (the rollouts')",
                    s.data.format,
                    demos.format,
                    s.data.format.default_state_key(),
                    demos.format.default_state_key()
                ),
            ));
        }
        if set_keys == keys {
            check_same_dims(demos, s.data, &keys)?;
        }
    }
    let mut demo_m = StateMatrix::from_dataset(demos, &keys)?;
    let mut set_m: Vec<StateMatrix> = all_sets
        .iter()
        .map(|s| StateMatrix::from_dataset(s.data, &set_keys))
        .collect::<Result<_, _>>()?;
    for (s, m) in all_sets.iter().zip(&set_m) {
        if m.dims != demo_m.dims {
            return Err(bad(
                s.data,
                format!(
                    "features {set_keys:?} have {} dims here but {keys:?} have {} in the demos",
                    m.dims, demo_m.dims
                ),
            ));
        }
    }
    let labels: Vec<Vec<f32>> = all_sets
        .iter()
        .map(|s| labels_of(s, true))
        .collect::<Result<_, _>>()?;
    let dims = demo_m.dims;

    let normalizer = if cfg.normalize {
        let n = Normalizer::fit(dims, set_m[..train.len()].iter());
        n.apply(&mut demo_m);
        for m in &mut set_m {
            n.apply(m);
        }
        Some(n)
    } else {
        None
    };

    // Which (set, episodes) each candidate trains on, and the held-out ones.
    let every = |k: usize| (k, (0..set_m[k].episodes()).collect::<Vec<_>>());
    let (cand_eps, val_eps): (Vec<EpisodeList>, EpisodeList) = if cfg.cross_val {
        ((0..train.len()).map(every).collect(), every(train.len()))
    } else {
        let mut idx: Vec<usize> = (0..set_m[0].episodes()).collect();
        Rng::derive(cfg.seed, 0).shuffle(&mut idx);
        let half = (idx.len() / 2).max(1);
        let (mut a, mut b) = (idx[..half].to_vec(), idx[half..].to_vec());
        a.sort_unstable();
        b.sort_unstable();
        (vec![(0, a)], (0, b))
    };
    let names: Vec<String> = cand_eps
        .iter()
        .map(|(k, _)| all_sets[*k].name.clone())
        .collect();

    let prepared = Prepared {
        demos,
        keys: &keys,
        demo_m: &demo_m,
        set_m: &set_m,
        labels: &labels,
        cand_eps: &cand_eps,
        val_eps: &val_eps,
        names: &names,
    };
    let measured = if cfg.classifier == ClassifierKind::Trajectory {
        measure_trajectories(&prepared, cfg, progress)?
    } else {
        measure_frames(&prepared, cfg, progress)?
    };
    Ok(finish(
        measured, &demo_m, &set_m, &labels, normalizer, keys, cfg,
    ))
}

/// The checked, featurised (and normalised) inputs every classifier reads.
struct Prepared<'a> {
    demos: &'a Dataset,
    keys: &'a [String],
    demo_m: &'a StateMatrix,
    /// The training checkpoints' rollout sets, then the held-out one.
    set_m: &'a [StateMatrix],
    labels: &'a [Vec<f32>],
    /// Which (set, episodes) each candidate trains on.
    cand_eps: &'a [EpisodeList],
    val_eps: &'a EpisodeList,
    names: &'a [String],
}

/// What a classifier measured, before any keep rule: the chosen candidate,
/// γ, every demo's score (and each frame's), every rollout episode's score,
/// and the held-out check. Frame and trajectory classifiers both end here,
/// and [`finish`] turns either into a [`CurateResult`].
struct Measured {
    gamma: f32,
    chosen: usize,
    candidates: Vec<CandidateReport>,
    demo_scores: Vec<f32>,
    step_scores: Vec<Vec<f32>>,
    /// Per rollout set, per episode.
    rollout_episode_scores: Vec<Vec<f32>>,
    coverage: Coverage,
    signal: Signal,
    held_out: HeldOutScores,
}

/// The keep decisions, the kept successful rollouts and their distance to
/// the demos: the tail every classifier shares.
fn finish(
    m: Measured,
    demo_m: &StateMatrix,
    set_m: &[StateMatrix],
    labels: &[Vec<f32>],
    normalizer: Option<Normalizer>,
    features: Vec<String>,
    cfg: &CurateConfig,
) -> CurateResult {
    let (demo_keep, weights, kept_windows, windows_total) =
        decide(&m.demo_scores, &m.step_scores, m.gamma, cfg);
    let mut rollout_scores = Vec::new();
    for (si, scores) in m.rollout_episode_scores.iter().enumerate() {
        for (e, &score) in scores.iter().enumerate() {
            if labels[si][e] >= 0.5 {
                rollout_scores.push(RolloutScore {
                    set: si,
                    episode: e,
                    score,
                    keep: score > m.gamma,
                    distance_to_demos: f32::NAN,
                });
            }
        }
    }
    rollout_distances(set_m, &mut rollout_scores, demo_m);
    CurateResult {
        gamma: m.gamma,
        chosen: m.chosen,
        candidates: m.candidates,
        demo_scores: m.demo_scores,
        demo_keep,
        step_scores: m.step_scores,
        weights,
        kept_windows,
        windows_total,
        rollout_scores,
        normalizer,
        features,
        input_dims: demo_m.dims,
        coverage: m.coverage,
        signal: m.signal,
        kept_all_for_no_signal: false,
        stability: None,
        held_out: m.held_out,
        scorers: None,
    }
}

/// The trajectory classifier: one score per episode (demo or rollout).
#[cfg(not(feature = "trajectory"))]
fn measure_trajectories(
    p: &Prepared,
    _cfg: &CurateConfig,
    _progress: &(dyn Fn(Progress) + Sync),
) -> Result<Measured, DataError> {
    Err(bad(p.demos, TRAJECTORY_MISSING))
}

/// The trajectory classifier: one score per episode (demo or rollout).
#[cfg(feature = "trajectory")]
fn measure_trajectories(
    p: &Prepared,
    cfg: &CurateConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Measured, DataError> {
    let (demo_m, set_m, labels, cand_eps, val_eps) =
        (p.demo_m, p.set_m, p.labels, p.cand_eps, p.val_eps);
    let inputs = traj::Inputs {
        demos: demo_m,
        sets: set_m,
        labels,
        candidates: cand_eps,
        val: val_eps,
        names: p.names,
    };
    let (chosen, candidates, gamma, demo_scores, rollout_episode_scores) =
        traj::train_and_score(&inputs, cfg, progress)?;
    let (set, eps) = &cand_eps[chosen];
    let coverage = coverage(demo_m, &select(&set_m[*set], eps));
    let step_scores: Vec<Vec<f32>> = (0..demo_m.episodes())
        .map(|e| vec![demo_scores[e]; demo_m.episode_len(e)])
        .collect();
    // One "state" per held-out rollout: the trajectory classifier scores rollouts.
    let (vset, veps) = (&val_eps.0, &val_eps.1);
    let vp: Vec<f32> = veps
        .iter()
        .map(|&e| rollout_episode_scores[*vset][e])
        .collect();
    let vl: Vec<f32> = veps.iter().map(|&e| labels[*vset][e]).collect();
    let offsets: Vec<usize> = (0..=vp.len()).collect();
    let signal = measure(&vp, &vl, &offsets, cfg.seed);
    let held_out = HeldOutScores {
        set: *vset,
        episodes: veps.clone(),
        probs: veps
            .iter()
            .zip(&vp)
            .map(|(&e, &p)| vec![p; set_m[*vset].episode_len(e)])
            .collect(),
        labels: vl,
    };
    Ok(Measured {
        gamma,
        chosen,
        candidates,
        demo_scores,
        step_scores,
        rollout_episode_scores,
        coverage,
        signal,
        held_out,
    })
}

/// The paper's frame classifier: candidates trained per checkpoint, the
/// one with the lowest held-out criterion chosen, episodes scored by the
/// mean over their frames.
fn measure_frames(
    p: &Prepared,
    cfg: &CurateConfig,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Measured, DataError> {
    let (demos, keys, demo_m, set_m, labels, cand_eps, val_eps, names) = (
        p.demos, p.keys, p.demo_m, p.set_m, p.labels, p.cand_eps, p.val_eps, p.names,
    );
    let dims = demo_m.dims;
    let cand_data: Vec<TrainData> = cand_eps
        .iter()
        .map(|(k, eps)| gather(&set_m[*k], &labels[*k], eps, cfg))
        .collect();
    let val_data = gather(&set_m[val_eps.0], &labels[val_eps.0], &val_eps.1, cfg);

    let threads = if cfg.threads == 0 {
        rayon::current_num_threads()
    } else {
        cfg.threads
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| DataError::runtime("starting worker threads", e))?;
    let held_out = HeldOut {
        data: &val_data,
        packed: (cfg.kernel == Kernel::Lanes && cfg.hidden == [lanes::H, lanes::H])
            .then(|| lanes::Packed::from_rows(&val_data.states, dims)),
    };
    let runs: Vec<CandidateRun> = cand_data
        .iter()
        .enumerate()
        .map(|(k, d)| CandidateRun::new(k, &names[k], dims, d, val_data.labels.len(), cfg))
        .collect();
    let trained = train_all(runs, threads, &held_out, cfg, progress);
    let chosen = trained
        .iter()
        .enumerate()
        .min_by(|a, b| {
            let (ca, cb) = (a.1.report.criterion(), b.1.report.criterion());
            ca.total_cmp(&cb).then(a.0.cmp(&b.0))
        })
        .map(|(k, _)| k)
        .unwrap_or(0);
    let model = &trained[chosen].model;
    let val_m = StateMatrix {
        dims,
        values: val_data.states.clone(),
        offsets: val_data.offsets.clone(),
    };
    let val_probs = pool.install(|| score_states(model, &val_m));
    let signal = measure(&val_probs, &val_data.labels, &val_data.offsets, cfg.seed);
    let held_out = HeldOutScores {
        set: val_eps.0,
        episodes: val_eps.1.clone(),
        probs: val_data
            .offsets
            .windows(2)
            .map(|w| val_probs[w[0]..w[1]].to_vec())
            .collect(),
        labels: val_eps.1.iter().map(|&e| labels[val_eps.0][e]).collect(),
    };

    // γ from the chosen classifier's own training rollouts.
    let own = &cand_data[chosen];
    let own_m = StateMatrix {
        dims,
        values: own.states.clone(),
        offsets: own.offsets.clone(),
    };
    let own_probs = pool.install(|| score_states(model, &own_m));
    let gamma = gamma_from(&own_probs, &own.offsets, cfg.threshold);
    let coverage = pool.install(|| coverage(demo_m, &own_m));

    let demo_probs = pool.install(|| score_states(model, demo_m));
    if let Some(i) = demo_probs.iter().position(|p| !p.is_finite()) {
        return Err(DataError::bad(
            Location::file(demos.origin()).field(keys.join(",")),
            format!("the classifier produced a non-finite score at demo frame {i}; the inputs may be badly scaled: try --normalize or a smaller --lr"),
        ));
    }
    let demo_scores = episode_means(&demo_probs, &demo_m.offsets);
    let step_scores: Vec<Vec<f32>> = (0..demo_m.episodes())
        .map(|e| demo_probs[demo_m.offsets[e]..demo_m.offsets[e + 1]].to_vec())
        .collect();
    let rollout_episode_scores: Vec<Vec<f32>> = set_m
        .iter()
        .map(|m| episode_means(&pool.install(|| score_states(model, m)), &m.offsets))
        .collect();
    Ok(Measured {
        gamma,
        chosen,
        candidates: trained.into_iter().map(|t| t.report).collect(),
        demo_scores,
        step_scores,
        rollout_episode_scores,
        coverage,
        signal,
        held_out,
    })
}

/// Episode/chunk decisions from scores: (keep, per-frame weights, kept windows, total windows).
pub(crate) fn decide(
    scores: &[f32],
    step_scores: &[Vec<f32>],
    gamma: f32,
    cfg: &CurateConfig,
) -> (Vec<bool>, Vec<Vec<f32>>, Vec<Window>, usize) {
    match cfg.level {
        Level::Episode => {
            let keep = keep_rule(scores, gamma, cfg.keep_fraction);
            let weights = step_scores
                .iter()
                .zip(&keep)
                .map(|(s, &k)| vec![if k { 1.0 } else { 0.0 }; s.len()])
                .collect();
            (keep, weights, Vec::new(), 0)
        }
        Level::Chunk => {
            let flags: Vec<Vec<bool>> = step_scores
                .iter()
                .map(|s| window_flags(s, cfg.chunk_len, gamma))
                .collect();
            let total = flags.iter().map(Vec::len).sum();
            let (keep, weights, windows) = kept_windows(&flags, cfg.chunk_len);
            (keep, weights, windows, total)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auroc_counts_pairs_and_halves_ties() {
        assert_eq!(auroc(&[0.1, 0.2, 0.8, 0.9], &[0.0, 0.0, 1.0, 1.0]), 1.0);
        assert_eq!(auroc(&[0.9, 0.8, 0.2, 0.1], &[0.0, 0.0, 1.0, 1.0]), 0.0);
        // Pairs (pos, neg): (0.5, 0.5) tie = ½, (0.5, 0.1) = 1, (0.7, ·) = 2 → 3.5 / 4.
        let a = auroc(&[0.5, 0.7, 0.5, 0.1], &[1.0, 1.0, 0.0, 0.0]);
        assert!((a - 0.875).abs() < 1e-12, "{a}");
        assert_eq!(auroc(&[0.3, 0.4], &[1.0, 1.0]), 0.5);
    }

    #[test]
    fn gamma_by_episode_and_by_state() {
        // Two rollouts: [0.2, 0.4] (mean 0.3) and [0.9] (mean 0.9).
        let probs = [0.2, 0.4, 0.9];
        let offsets = [0, 2, 3];
        assert!((gamma_from(&probs, &offsets, Threshold::Gamma) - 0.6).abs() < 1e-6);
        assert!((gamma_from(&probs, &offsets, Threshold::GammaStates) - 0.5).abs() < 1e-6);
        assert_eq!(gamma_from(&probs, &offsets, Threshold::Fixed(0.42)), 0.42);
    }

    #[test]
    fn keep_is_strictly_above_gamma_or_top_fraction() {
        let s = [0.5, 0.7, 0.6, 0.6];
        assert_eq!(keep_rule(&s, 0.6, None), vec![false, true, false, false]);
        assert_eq!(
            keep_rule(&s, 0.0, Some(0.5)),
            vec![false, true, true, false],
            "ties broken by index"
        );
        assert_eq!(
            keep_rule(&s, 0.0, Some(0.6)),
            vec![false, true, true, true],
            "ceil(0.6·4) = 3"
        );
    }

    #[test]
    fn top_windows_keep_the_best_mean_windows_by_count() {
        // Windows of 2 (exact in binary): e0 [0.25, 0.75] means 0.5, 0.75;
        // e1 [0.75, 0.25, 0.375]: 0.5, 0.3125, 0.375.
        let s = vec![vec![0.25, 0.75], vec![0.75, 0.25, 0.375]];
        let (keep, w, win, total) = top_windows(&s, 2, 1);
        assert_eq!(total, 5);
        assert_eq!(keep, vec![true, false]);
        assert_eq!(w, vec![vec![0.0, 1.0], vec![0.0, 0.0, 0.0]]);
        assert_eq!(
            win,
            vec![Window {
                episode: 0,
                start: 1,
                end: 2
            }]
        );
        // A tie at the cut keeps both 0.5s.
        let (keep, _, win, _) = top_windows(&s, 2, 2);
        assert_eq!(keep, vec![true, true]);
        assert_eq!(win.len(), 3);
        assert!(top_windows(&s, 2, 0).2.is_empty());
        assert_eq!(top_windows(&s, 2, 9).2.len(), 5);
    }

    #[test]
    fn chunk_windows_use_mean_at_least_gamma() {
        // step scores (exact in binary), window length 2, γ = 0.5
        let s = [0.25, 0.75, 0.375, 0.125, 0.875];
        // windows: 0.5 ✓, 0.5625 ✓, 0.25 ✗, 0.5 ✓ (≥, not >), [0.875] clipped ✓
        assert_eq!(
            window_flags(&s, 2, 0.5),
            vec![true, true, false, true, true]
        );
        let cfg = CurateConfig {
            level: Level::Chunk,
            chunk_len: 2,
            ..Default::default()
        };
        let (keep, w, windows, total) = decide(&[0.5], &[s.to_vec()], 0.5, &cfg);
        assert_eq!(keep, vec![true]);
        assert_eq!(w[0], vec![1.0, 1.0, 0.0, 1.0, 1.0]);
        assert_eq!(total, 5);
        assert_eq!(
            windows[2],
            Window {
                episode: 0,
                start: 3,
                end: 5
            }
        );
        assert_eq!(
            windows[3],
            Window {
                episode: 0,
                start: 4,
                end: 5
            }
        );
    }
}
