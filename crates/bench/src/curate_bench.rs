//! `demo-score bench curate`: the whole curation (3 candidates trained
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
use demo_score_curate::{curate, CurateConfig, Kernel, RolloutSet};
use serde::Serialize;

/// The curation benchmark's size (the paper's scale by default).
#[derive(Debug, Clone)]
pub struct CurateBenchConfig {
    /// Synthetic rollouts per checkpoint.
    pub rollouts_per_checkpoint: usize,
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
}

impl Default for CurateBenchConfig {
    fn default() -> Self {
        CurateBenchConfig {
            rollouts_per_checkpoint: 100,
            checkpoints: 4,
            steps: 400,
            dims: 14,
            epochs: 3000,
            reference_epochs: 300,
            threads: 2,
            with_reference: true,
            kernel: Kernel::Lanes,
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
    /// Our whole curation's wall time.
    pub curate_seconds: f64,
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
}

fn write_f32(path: &Path, v: &[f32]) -> std::io::Result<()> {
    let bytes: Vec<u8> = v.iter().flat_map(|x| x.to_le_bytes()).collect();
    std::fs::write(path, bytes)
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
                demos: 60,
                success_rate: 0.9,
            },
            Strategy {
                name: "unreliable".into(),
                demos: 40,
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
    let t = Instant::now();
    let last = std::sync::atomic::AtomicUsize::new(0);
    let result = curate(&demos, train, val.first(), &ccfg, &|p| {
        if p.candidate == 0
            && p.epoch % 500 == 0
            && last.swap(p.epoch, std::sync::atomic::Ordering::Relaxed) != p.epoch
        {
            eprintln!(
                "[bench curate] candidate 0: epoch {}/{} ({:.0} s)",
                p.epoch,
                p.epochs,
                t.elapsed().as_secs_f64()
            );
        }
    })?;
    let curate_seconds = t.elapsed().as_secs_f64();
    let trained: usize = result
        .candidates
        .iter()
        .map(|c| c.train_states * cfg.epochs)
        .sum();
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
        states_trained_per_s: trained as f64 / curate_seconds,
        scoring_states_per_s: scoring,
        reference_seconds_measured: measured,
        reference_epochs: cfg.with_reference.then_some(cfg.reference_epochs),
        reference_seconds_at_full_epochs: at_full,
        speedup: at_full.map(|r| r / curate_seconds),
        threads: cfg.threads,
        demos_kept: result.demo_keep.iter().filter(|&&k| k).count(),
        demos_total: result.demo_keep.len(),
    })
}

/// The report as a table.
pub fn format_report(r: &CurateBenchReport) -> String {
    let mut s = format!(
        "Demo-SCORE curation: {} rollouts ({} states), {} epochs, {} threads\n",
        r.rollouts, r.states, r.epochs, r.threads
    );
    s += &format!(
        "demo-score curate (train 3 candidates + cross-val + γ + scoring): {:.1} s\n",
        r.curate_seconds
    );
    s += &format!(
        "  states trained: {:.2} M/s   scoring: {:.1} M states/s\n",
        r.states_trained_per_s / 1e6,
        r.scoring_states_per_s / 1e6
    );
    s += &format!("  demos kept {} / {}\n", r.demos_kept, r.demos_total);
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
            ..Default::default()
        };
        let r = run(&cfg, dir.path(), &mut |_| {}).unwrap();
        assert_eq!(r.states, 4 * 12 * 20);
        assert!(r.states_trained_per_s > 0.0 && r.scoring_states_per_s > 0.0);
        assert!(r.speedup.is_none());
    }
}
