//! `demo-score perf curate`: the whole curation (3 candidates trained
//! concurrently, cross-validated, γ, scoring) at the paper's scale, beside a
//! straightforward PyTorch CPU implementation of the same training.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use demo_score_curate::engine::score_states;
use demo_score_curate::features::StateMatrix;
use demo_score_curate::mlp::Mlp;
use demo_score_curate::rng::Rng;
use demo_score_curate::synthetic::{generate, Strategy, SyntheticConfig};
use demo_score_curate::{curate, lanes, ClassifierKind, CurateConfig, Kernel, RolloutSet};
use serde::Serialize;

/// The curation benchmark's size (the paper's scale by default).
#[derive(Debug, Clone)]
pub struct CurateBenchConfig {
    /// Synthetic rollouts per checkpoint.
    pub rollouts_per_checkpoint: usize,
    /// Demos (60% of a reliable strategy, 40% of an unreliable one).
    pub demos: usize,
    /// Checkpoints (the last cross-validates).
    pub checkpoints: usize,
    /// States per rollout.
    pub steps: usize,
    /// State width.
    pub dims: usize,
    /// Classifier training epochs.
    pub epochs: usize,
    /// Epochs the PyTorch reference runs (its time is scaled to `epochs`).
    pub reference_epochs: usize,
    /// Worker threads for ours and the reference.
    pub threads: usize,
    /// Also run the PyTorch CPU reference.
    pub with_reference: bool,
    /// The classifier's kernels.
    pub kernel: Kernel,
    /// Curations timed (the median is reported).
    pub repeats: usize,
    /// Also run the per-state reference kernels once and compare results.
    pub compare_per_state: bool,
    /// Also time the trajectory classifier at its defaults.
    pub trajectory: bool,
}

impl Default for CurateBenchConfig {
    fn default() -> Self {
        CurateBenchConfig {
            rollouts_per_checkpoint: 100,
            demos: 100,
            checkpoints: 4,
            steps: 400,
            dims: 14,
            epochs: 3000,
            reference_epochs: 300,
            threads: 2,
            with_reference: true,
            kernel: Kernel::Lanes,
            repeats: 3,
            compare_per_state: true,
            trajectory: true,
        }
    }
}

/// What the curation benchmark measured.
#[derive(Debug, Clone, Serialize)]
pub struct CurateBenchReport {
    /// Rollouts in all.
    pub rollouts: usize,
    /// States in all.
    pub states: usize,
    /// Epochs trained.
    pub epochs: usize,
    /// Our whole curation's wall time (median of `curate_runs`).
    pub curate_seconds: f64,
    /// Each timed curation.
    pub curate_runs: Vec<f64>,
    /// The classifier's arithmetic in the median curation: training passes
    /// plus every epoch's held-out pass, an FMA counted as two flops.
    pub gflop: f64,
    /// `gflop` over the median time.
    pub gflops: f64,
    /// This machine's FMA peak on the same threads (`lanes::fma_peak_gflops`).
    pub peak_gflops: f64,
    /// The kernels' instruction set.
    pub isa: String,
    /// The chosen candidate.
    pub chosen: usize,
    /// The per-state reference kernels' time for the same curation.
    pub per_state_seconds: Option<f64>,
    /// Whether the reference chose the same candidate and kept the same demos.
    pub same_as_per_state: Option<bool>,
    /// Candidates whose best epoch differs between the kernels (a flat
    /// held-out minimum lets rounding move it), with both held-out BCEs.
    pub per_state_epochs_moved: Vec<String>,
    /// Largest difference of a demo score between the two kernels.
    pub per_state_max_score_diff: Option<f32>,
    /// The trajectory classifier at its defaults on the same rollouts.
    pub trajectory_seconds: Option<f64>,
    /// Classifier training throughput (states × epochs / s).
    pub states_trained_per_s: f64,
    /// Scoring throughput.
    pub scoring_states_per_s: f64,
    /// The reference's measured time (for `reference_epochs`).
    pub reference_seconds_measured: Option<f64>,
    /// Epochs the reference ran.
    pub reference_epochs: Option<usize>,
    /// Reference time scaled to `epochs` (per-epoch cost is constant).
    pub reference_seconds_at_full_epochs: Option<f64>,
    /// The reference's time scaled to our epochs, over ours.
    pub speedup: Option<f64>,
    /// Worker threads.
    pub threads: usize,
    /// Demos kept (a sanity figure).
    pub demos_kept: usize,
    /// Demos scored.
    pub demos_total: usize,
    /// This process's peak resident memory at the end (VmHWM), MB.
    pub peak_rss_mb: f64,
}

/// One size of `perf curate --scale`, measured in its own process.
#[derive(Debug, Clone, Serialize)]
pub struct ScaleRow {
    /// Demos.
    pub demos: usize,
    /// Rollouts per checkpoint (4 checkpoints).
    pub rollouts_per_checkpoint: usize,
    /// Frames per episode.
    pub steps: usize,
    /// Rollout frames in all.
    pub rollout_frames: usize,
    /// Whole curation, seconds.
    pub seconds: f64,
    /// Peak resident memory of the process, MB.
    pub peak_rss_mb: f64,
}

/// The sizes `--scale` runs: the default, then 5× and 20× the demos with
/// 2.5× and 5× the rollouts (up to 2,000 demos × 400 frames, 4 × 500 rollouts).
pub const SCALE_SIZES: [(usize, usize); 3] = [(100, 100), (500, 250), (2000, 500)];

/// Run each of [`SCALE_SIZES`] as `exe perf curate ... --json` in its own
/// process (so each peak memory is that size's alone).
pub fn scale(
    exe: &Path,
    base: &CurateBenchConfig,
    log: &mut dyn FnMut(&str),
) -> Result<Vec<ScaleRow>, Box<dyn std::error::Error>> {
    let mut rows = Vec::new();
    for (demos, rollouts) in SCALE_SIZES {
        log(&format!(
            "size: {demos} demos, 4 × {rollouts} rollouts × {} frames",
            base.steps
        ));
        let out = Command::new(exe)
            .args([
                "perf",
                "curate",
                "--json",
                "--repeats",
                "1",
                "--no-reference",
                "--no-compare",
                "--no-trajectory",
            ])
            .args(["--demos", &demos.to_string()])
            .args(["--rollouts-per-checkpoint", &rollouts.to_string()])
            .args([
                "--steps",
                &base.steps.to_string(),
                "--dims",
                &base.dims.to_string(),
            ])
            .args([
                "--epochs",
                &base.epochs.to_string(),
                "--threads",
                &base.threads.to_string(),
            ])
            .stderr(std::process::Stdio::inherit())
            .output()
            .map_err(|e| format!("running {}: {e}", exe.display()))?;
        if !out.status.success() {
            return Err(format!("perf curate at {demos} demos failed ({})", out.status).into());
        }
        let r: serde_json::Value = serde_json::from_slice(&out.stdout)?;
        let num = |k: &str| {
            r[k].as_f64()
                .ok_or_else(|| format!("the child's report has no {k}"))
        };
        rows.push(ScaleRow {
            demos,
            rollouts_per_checkpoint: rollouts,
            steps: base.steps,
            rollout_frames: 4 * rollouts * base.steps,
            seconds: num("curate_seconds")?,
            peak_rss_mb: num("peak_rss_mb")?,
        });
    }
    Ok(rows)
}

/// The scaling table, with each size's time and memory per million rollout frames.
pub fn format_scale(rows: &[ScaleRow]) -> String {
    let mut s = String::from(
        "| demos × frames | rollouts | rollout frames | curation s | peak RSS MB | s per M rollout frames | MB per M rollout frames |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let m = r.rollout_frames as f64 / 1e6;
        s += &format!(
            "| {} × {} | 4 × {} | {} | {:.1} | {:.0} | {:.1} | {:.0} |\n",
            r.demos,
            r.steps,
            r.rollouts_per_checkpoint,
            r.rollout_frames,
            r.seconds,
            r.peak_rss_mb,
            r.seconds / m,
            r.peak_rss_mb / m
        );
    }
    s
}

fn write_f32(path: &Path, v: &[f32]) -> std::io::Result<()> {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(path, bytes)
}

/// Flops of one state's training pass through the [8, 8] classifier of
/// `dims` inputs (forward, backward and weight gradients; an FMA is two).
pub fn train_flops_per_state(dims: usize) -> f64 {
    let h = 8.0;
    let d = dims as f64;
    let forward_fma = d * h + h * h + h;
    let backward_fma = h + 2.0 * h * h + d * h;
    let other = 4.0 * h + 6.0; // gates, output delta, hidden deltas
    2.0 * (forward_fma + backward_fma) + other
}

/// Flops of one state's held-out pass (forward and BCE, not counting the
/// exp/log polynomials).
pub fn held_out_flops_per_state(dims: usize) -> f64 {
    let h = 8.0;
    let d = dims as f64;
    2.0 * (d * h + h * h + h) + 2.0 * h + 4.0
}

/// Generate the synthetic data under `work`, curate it, run the reference; `log` gets progress lines.
pub fn run(
    cfg: &CurateBenchConfig,
    work: &Path,
    log: &mut dyn FnMut(&str),
) -> Result<CurateBenchReport, Box<dyn std::error::Error>> {
    let syn = SyntheticConfig {
        strategies: vec![
            Strategy {
                name: "reliable".into(),
                demos: cfg.demos * 3 / 5,
                success_rate: 0.9,
            },
            Strategy {
                name: "unreliable".into(),
                demos: cfg.demos - cfg.demos * 3 / 5,
                success_rate: 0.2,
            },
        ],
        state_dims: cfg.dims,
        episode_len: cfg.steps,
        checkpoints: cfg.checkpoints,
        rollouts_per_checkpoint: cfg.rollouts_per_checkpoint,
        seed: 0,
    };
    let (demos, sets) = generate(&syn);
    let named: Vec<RolloutSet> = sets
        .iter()
        .enumerate()
        .map(|(c, d)| RolloutSet {
            name: format!("checkpoint-{c}"),
            data: d,
        })
        .collect();
    let (train, val) = named.split_at(named.len() - 1);
    let ccfg = CurateConfig {
        epochs: Some(cfg.epochs),
        threads: cfg.threads,
        kernel: cfg.kernel,
        ..Default::default()
    };
    log(&format!(
        "curate: {} candidates × {} states × {} epochs on {} threads",
        train.len(),
        cfg.rollouts_per_checkpoint * cfg.steps,
        cfg.epochs,
        cfg.threads
    ));
    let run_once = |kernel: Kernel, classifier: ClassifierKind| {
        let cfg = CurateConfig {
            kernel,
            classifier,
            epochs: (classifier == ClassifierKind::Step).then_some(ccfg.epochs()),
            ..ccfg.clone()
        };
        let t = Instant::now();
        let last = std::sync::atomic::AtomicUsize::new(0);
        let result = curate(&demos, train, val.first(), &cfg, &|p| {
            if p.candidate == 0
                && p.epoch % 500 == 0
                && last.swap(p.epoch, std::sync::atomic::Ordering::Relaxed) != p.epoch
            {
                eprintln!(
                    "[perf curate] candidate 0: epoch {}/{} ({:.0} s)",
                    p.epoch,
                    p.epochs,
                    t.elapsed().as_secs_f64()
                );
            }
        });
        result.map(|r| (t.elapsed().as_secs_f64(), r))
    };
    let mut runs = Vec::new();
    let mut result = None;
    for k in 0..cfg.repeats.max(1) {
        let (secs, r) = run_once(cfg.kernel, ClassifierKind::Step)?;
        log(&format!("curate run {}: {secs:.2} s", k + 1));
        runs.push(secs);
        result = Some(r);
    }
    let result = result.ok_or("no curation ran")?;
    let mut sorted = runs.clone();
    sorted.sort_by(f64::total_cmp);
    let curate_seconds = sorted[sorted.len() / 2];
    let trained: usize = result
        .candidates
        .iter()
        .map(|c| c.train_states * cfg.epochs)
        .sum();
    let held_out_states =
        sets.last().map_or(0, |s| s.num_frames()) * result.candidates.len() * cfg.epochs;
    let gflop = (trained as f64 * train_flops_per_state(cfg.dims)
        + held_out_states as f64 * held_out_flops_per_state(cfg.dims))
        / 1e9;
    let peak_gflops = lanes::fma_peak_gflops(cfg.threads, 1.0);
    log(&format!(
        "arithmetic: {gflop:.0} GFLOP, {:.1} GFLOP/s; FMA peak on {} threads: {peak_gflops:.0} GFLOP/s",
        gflop / curate_seconds,
        cfg.threads
    ));
    let (mut per_state_seconds, mut same, mut diff) = (None, None, None);
    let mut epochs_moved = Vec::new();
    if cfg.compare_per_state && cfg.kernel == Kernel::Lanes {
        let (secs, r) = run_once(Kernel::PerState, ClassifierKind::Step)?;
        log(&format!(
            "per-state reference kernels: {secs:.1} s; chosen {} vs {}, best epochs {:?} vs {:?}, γ {} vs {}, {} keep flags differ",
            r.chosen,
            result.chosen,
            r.candidates.iter().map(|c| c.best_epoch).collect::<Vec<_>>(),
            result.candidates.iter().map(|c| c.best_epoch).collect::<Vec<_>>(),
            r.gamma,
            result.gamma,
            r.demo_keep.iter().zip(&result.demo_keep).filter(|(a, b)| a != b).count()
        ));
        per_state_seconds = Some(secs);
        let epochs = |c: &demo_score_curate::CurateResult| {
            c.candidates
                .iter()
                .map(|c| c.best_epoch)
                .collect::<Vec<_>>()
        };
        same = Some(r.chosen == result.chosen && r.demo_keep == result.demo_keep);
        epochs_moved = epochs(&r)
            .iter()
            .zip(epochs(&result))
            .zip(r.candidates.iter().zip(&result.candidates))
            .filter(|((a, b), _)| **a != *b)
            .map(|((a, b), (c, d))| {
                format!(
                    "candidate {}: epoch {a} vs {b}, held-out BCE {:.6} vs {:.6}",
                    c.checkpoint, c.best_loss, d.best_loss
                )
            })
            .collect();
        diff = Some(
            r.demo_scores
                .iter()
                .zip(&result.demo_scores)
                .map(|(a, b)| (a - b).abs())
                .fold(0f32, f32::max),
        );
    }
    let trajectory_seconds = if cfg.trajectory {
        let (secs, _) = run_once(cfg.kernel, ClassifierKind::Trajectory)?;
        log(&format!(
            "trajectory classifier at its defaults: {secs:.1} s"
        ));
        Some(secs)
    } else {
        None
    };
    log(&format!("curate: {curate_seconds:.1} s"));

    // Scoring throughput: every rollout state, repeatedly.
    let key = vec![demo_score_data::keys::STATE.to_string()];
    let all: Vec<StateMatrix> = sets
        .iter()
        .map(|s| StateMatrix::from_dataset(s, &key))
        .collect::<Result<_, _>>()?;
    let big = StateMatrix {
        dims: cfg.dims,
        values: all.iter().flat_map(|m| m.values.iter().copied()).collect(),
        offsets: vec![0, all.iter().map(|m| m.frames()).sum()],
    };
    let model = Mlp::new(cfg.dims, &[8, 8], &mut Rng::new(0));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(cfg.threads.max(1))
        .build()?;
    let reps = 20;
    let t = Instant::now();
    let mut checksum = 0f32;
    for _ in 0..reps {
        checksum += pool.install(|| score_states(&model, &big))[0];
    }
    let scoring = (big.frames() * reps) as f64 / t.elapsed().as_secs_f64();
    log(&format!(
        "scoring: {:.1} M states/s (checksum {checksum:.3})",
        scoring / 1e6
    ));

    let (mut measured, mut at_full) = (None, None);
    if cfg.with_reference {
        let dir = work.join("reference_data");
        std::fs::create_dir_all(&dir)?;
        let labels = |m: &StateMatrix, ds: &demo_score_data::Dataset| -> Vec<f32> {
            (0..m.episodes())
                .flat_map(|e| {
                    std::iter::repeat_n(ds.episodes[e].success.unwrap_or(0.0), m.episode_len(e))
                })
                .collect()
        };
        for (k, (m, ds)) in all.iter().zip(&sets).enumerate() {
            let name = if k + 1 == all.len() {
                "val".to_string()
            } else {
                format!("train{k}")
            };
            write_f32(&dir.join(format!("{name}_x.f32")), &m.values)?;
            write_f32(&dir.join(format!("{name}_y.f32")), &labels(m, ds))?;
        }
        std::fs::write(
            dir.join("meta.json"),
            serde_json::to_string(
                &serde_json::json!({"dims": cfg.dims, "candidates": all.len() - 1}),
            )?,
        )?;
        let script = crate::python::tools_dir().join("bench_curate_torch.py");
        let python = crate::python::torch_interpreter();
        log(&format!(
            "PyTorch reference ({}): {} epochs per candidate, scaled to {}",
            python.display(),
            cfg.reference_epochs,
            cfg.epochs
        ));
        let out = Command::new(&python)
            .arg(&script)
            .arg(&dir)
            .arg(cfg.reference_epochs.to_string())
            .arg(cfg.threads.to_string())
            .output()
            .map_err(|e| format!("running {}: {e}", python.display()))?;
        if !out.status.success() {
            return Err(format!(
                "PyTorch reference failed (install it with `make bench-setup`): {}",
                String::from_utf8_lossy(&out.stderr)
            )
            .into());
        }
        let v: serde_json::Value = serde_json::from_slice(&out.stdout)?;
        let secs = v["seconds"]
            .as_f64()
            .ok_or("reference printed no seconds")?;
        measured = Some(secs);
        at_full = Some(secs * cfg.epochs as f64 / cfg.reference_epochs.max(1) as f64);
    }
    Ok(CurateBenchReport {
        rollouts: cfg.rollouts_per_checkpoint * cfg.checkpoints,
        states: big.frames(),
        epochs: cfg.epochs,
        curate_seconds,
        curate_runs: runs,
        gflop,
        gflops: gflop / curate_seconds,
        peak_gflops,
        isa: lanes::isa().name().to_string(),
        chosen: result.chosen,
        per_state_seconds,
        same_as_per_state: same,
        per_state_max_score_diff: diff,
        per_state_epochs_moved: epochs_moved,
        trajectory_seconds,
        states_trained_per_s: trained as f64 / curate_seconds,
        scoring_states_per_s: scoring,
        reference_seconds_measured: measured,
        reference_epochs: cfg.with_reference.then_some(cfg.reference_epochs),
        reference_seconds_at_full_epochs: at_full,
        speedup: at_full.map(|r| r / curate_seconds),
        threads: cfg.threads,
        demos_kept: result.demo_keep.iter().filter(|&&k| k).count(),
        demos_total: result.demo_keep.len(),
        peak_rss_mb: crate::policy_bench::peak_rss_mb(),
    })
}

/// The report as a table.
pub fn format_report(r: &CurateBenchReport) -> String {
    let mut s = format!(
        "Demo-SCORE curation: {} rollouts ({} states), {} epochs, {} threads, {} kernels\n",
        r.rollouts, r.states, r.epochs, r.threads, r.isa
    );
    let runs: Vec<String> = r.curate_runs.iter().map(|x| format!("{x:.1}")).collect();
    s += &format!(
        "demo-score curate (train 3 candidates + cross-val + γ + scoring): {:.1} s (median of {} runs: {} s)\n",
        r.curate_seconds,
        r.curate_runs.len(),
        runs.join(", ")
    );
    s += &format!(
        "  states trained: {:.2} M/s   scoring: {:.1} M states/s\n",
        r.states_trained_per_s / 1e6,
        r.scoring_states_per_s / 1e6
    );
    s += &format!(
        "  arithmetic: {:.0} GFLOP at {:.1} GFLOP/s = {:.0}% of this machine's FMA peak ({:.0} GFLOP/s on {} threads)\n",
        r.gflop,
        r.gflops,
        100.0 * r.gflops / r.peak_gflops.max(1e-9),
        r.peak_gflops,
        r.threads
    );
    s += &format!(
        "  demos kept {} / {}, chosen candidate {}\n",
        r.demos_kept, r.demos_total, r.chosen
    );
    if let (Some(t), Some(same), Some(d)) = (
        r.per_state_seconds,
        r.same_as_per_state,
        r.per_state_max_score_diff,
    ) {
        s += &format!(
            "per-state reference kernels: {t:.1} s ({:.1}x slower); same chosen candidate and keep set: {}; largest demo-score difference {d:.1e}\n",
            t / r.curate_seconds,
            if same { "yes" } else { "NO" }
        );
        for m in &r.per_state_epochs_moved {
            s += &format!("  best epoch moved by rounding: {m}\n");
        }
    }
    if let Some(t) = r.trajectory_seconds {
        s += &format!("trajectory classifier at its defaults (300 epochs): {t:.1} s\n");
    }
    if let (Some(m), Some(e), Some(f)) = (
        r.reference_seconds_measured,
        r.reference_epochs,
        r.reference_seconds_at_full_epochs,
    ) {
        s += &format!(
            "PyTorch CPU reference: {m:.1} s for {e} epochs → {f:.0} s at {} epochs\n",
            r.epochs
        );
    }
    if let Some(x) = r.speedup {
        s += &format!("speed-up over the reference: {x:.1}x\n");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiny_curate_bench_reports_rates() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = CurateBenchConfig {
            rollouts_per_checkpoint: 12,
            steps: 20,
            dims: 4,
            epochs: 3,
            with_reference: false,
            repeats: 1,
            ..Default::default()
        };
        let r = run(&cfg, dir.path(), &mut |_| {}).unwrap();
        assert_eq!(r.states, 4 * 12 * 20);
        assert_eq!(r.same_as_per_state, Some(true));
        assert!(r.trajectory_seconds.is_some());
        assert!(r.gflops > 0.0 && r.peak_gflops > r.gflops);
        assert!(format_report(&r).contains("of this machine's FMA peak"));
        assert!(r.states_trained_per_s > 0.0 && r.scoring_states_per_s > 0.0);
        assert!(r.speedup.is_none());
    }
}
