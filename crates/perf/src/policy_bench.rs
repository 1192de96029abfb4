//! `demo-score perf policy`: training steps/s, peak memory and inference
//! latency per action chunk for each policy and preset (batch 256 for
//! diffusion, 64 for ACT; 14-d observations and actions, ALOHA's sizes),
//! beside a PyTorch-from-Python reference of the same network
//! (`tools/bench_policy_torch.py`).
//!
//! Every measurement runs in its own process (this binary re-invoked with
//! `--one`, or the Python script), so each peak RSS (VmHWM) is that network's
//! alone, LibTorch or PyTorch included.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Instant;

use demo_score_data::{Dataset, Episode, FeatureSpec, Format};
use demo_score_policy::config::{ActConfig, DiffusionConfig, PolicyConfig};
use demo_score_policy::train::{TrainRequest, Trainer};
use demo_score_policy::Loaded;
use serde::{Deserialize, Serialize};

/// The networks measured: the `cpu` and `paper` presets of both policies,
/// and Diffusion Policy's `resmlp` (what the ALOHA benches train).
pub const NETWORKS: [&str; 5] = [
    "diffusion-mlp-cpu",
    "diffusion-resmlp-cpu",
    "diffusion-unet-paper",
    "act-cpu",
    "act-paper",
];

const DIMS: usize = 14;

/// Networks measured when named (`--networks`): the `cpu-vision` presets,
/// on random 48×64 frames, at their own batch size.
pub const VISION_NETWORKS: [&str; 2] = ["diffusion-resmlp-cpu-vision", "act-cpu-vision"];

/// The network's config at the benchmark's batch size.
pub fn network(name: &str) -> Result<PolicyConfig, String> {
    match name {
        "diffusion-resmlp-cpu-vision" => {
            return Ok(PolicyConfig::Diffusion(DiffusionConfig::cpu_vision()))
        }
        "act-cpu-vision" => return Ok(PolicyConfig::Act(ActConfig::cpu_vision())),
        _ => {}
    }
    let mut c = match name {
        "diffusion-mlp-cpu" => PolicyConfig::Diffusion(DiffusionConfig::cpu()),
        "diffusion-resmlp-cpu" => PolicyConfig::Diffusion(DiffusionConfig::resmlp()),
        "diffusion-unet-paper" => PolicyConfig::Diffusion(DiffusionConfig::paper()),
        "act-cpu" => PolicyConfig::Act(ActConfig::cpu()),
        "act-paper" => PolicyConfig::Act(ActConfig::paper()),
        other => {
            return Err(format!(
                "unknown network {other:?} (one of {NETWORKS:?}, {VISION_NETWORKS:?})"
            ))
        }
    };
    c.optim_mut().batch = match c {
        PolicyConfig::Diffusion(_) => 256,
        PolicyConfig::Act(_) => 64,
    };
    Ok(c)
}

/// Default timed steps: the paper presets take seconds per step on a CPU.
pub fn default_steps(name: &str) -> usize {
    if name.ends_with("paper") {
        8
    } else {
        200
    }
}

/// One network's figures in one process.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Measurement {
    /// The network's name.
    pub network: String,
    /// Trainable parameters.
    pub parameters: i64,
    /// Training steps per second.
    pub steps_per_s: f64,
    /// Inference: milliseconds per action chunk.
    pub infer_ms_per_chunk: f64,
    /// Peak resident memory of the process (MB).
    pub peak_rss_mb: f64,
    /// The model's flops per training step (matmuls, convolutions,
    /// attention, forward and backward), as PyTorch's FlopCounterMode counts
    /// them on the reference twin (reference side only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub train_flops_per_step: Option<f64>,
    /// LibTorch's matmul rate at the network's main shape on the same
    /// threads, GFLOP/s (ours only): the ceiling for this kind of work.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub matmul_peak_gflops: Option<f64>,
    /// Where the timed steps' time went (ours only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub phases: Option<demo_score_policy::train::StepPhases>,
}

fn max_of(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(x), Some(y)) => Some(x.max(y)),
        (x, y) => x.or(y),
    }
}

/// The main matmul of `name`'s training step, (M × K) · (K × N): the batch
/// (× tokens for ACT) by the network's width.
pub fn main_shape(name: &str) -> (i64, i64, i64) {
    match name {
        "diffusion-mlp-cpu" => (256, 256, 256),
        "diffusion-resmlp-cpu" => (256, 256, 1024),
        // The U-Net's middle level: 1024 channels over 4 positions, 5-tap
        // convolutions as matmuls.
        "diffusion-unet-paper" => (256 * 4, 1024 * 5, 1024),
        "act-cpu" => (64 * 18, 64, 256),
        "act-paper" => (64 * 102, 512, 3200),
        _ => (256, 256, 256),
    }
}

/// LibTorch's float matmul rate for (m × k) · (k × n), GFLOP/s, best of a
/// few timed bursts of about 0.2 s.
pub fn matmul_peak_gflops(m: i64, k: i64, n: i64) -> f64 {
    let a = tch::Tensor::rand([m, k], (tch::Kind::Float, tch::Device::Cpu));
    let b = tch::Tensor::rand([k, n], (tch::Kind::Float, tch::Device::Cpu));
    let flops = 2.0 * (m * k * n) as f64;
    let _ = a.matmul(&b);
    let t = Instant::now();
    let _ = a.matmul(&b);
    let reps = ((0.2 / t.elapsed().as_secs_f64().max(1e-6)) as usize).clamp(1, 10_000);
    let mut best = 0f64;
    for _ in 0..3 {
        let t = Instant::now();
        for _ in 0..reps {
            let _ = a.matmul(&b);
        }
        best = best.max(flops * reps as f64 / t.elapsed().as_secs_f64() / 1e9);
    }
    best
}

fn synthetic(frames_per_episode: usize, episodes: usize) -> Dataset {
    let mut ds = Dataset::new(
        Format::LeRobot,
        vec![
            FeatureSpec::new(demo_score_data::keys::STATE, DIMS),
            FeatureSpec::new("action", DIMS),
        ],
    );
    let mut rng = demo_score_policy::rng::seeded(0);
    for e in 0..episodes {
        let n = frames_per_episode * DIMS;
        ds.episodes.push(Episode {
            source_index: e as i64,
            len: frames_per_episode,
            features: BTreeMap::from([
                (demo_score_data::keys::STATE.to_string(), rng.normals(n)),
                ("action".to_string(), rng.normals(n)),
            ]),
            ..Default::default()
        });
    }
    ds
}

/// Random 48×64 frames of a `top` camera (the vision networks' input).
struct NoiseFrames;

impl demo_score_data::FrameSource for NoiseFrames {
    fn cameras(&self) -> Vec<String> {
        vec!["top".into()]
    }
    fn frame_shape(&self) -> (usize, usize) {
        (48, 64)
    }
    fn render(&mut self, ep: &Episode, out: &mut [Vec<u8>]) -> Result<(), String> {
        let mut x = ep.source_index as u64 ^ 0x9e37_79b9_7f4a_7c15;
        out[0].clear();
        for _ in 0..ep.len * 48 * 64 * 3 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            out[0].push((x >> 56) as u8);
        }
        Ok(())
    }
}

/// This process's peak resident memory (VmHWM), in MB.
pub fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(f64::NAN)
}

/// Measure one network in this process (what `--one` runs).
pub fn measure(
    name: &str,
    steps: usize,
    warmup: usize,
    infer: usize,
) -> Result<Measurement, String> {
    let config = network(name)?;
    let ds = synthetic(100, 50);
    let req = TrainRequest {
        config,
        steps: warmup + steps,
        checkpoints: vec![],
        obs_keys: vec![demo_score_data::keys::STATE.into()],
        action_key: "action".into(),
        seed: 0,
        success_flag: false,
        init_from: None,
    };
    let mut noise = NoiseFrames;
    let frames = req
        .config
        .vision()
        .map(|_| &mut noise as &mut dyn demo_score_data::FrameSource);
    let mut trainer = Trainer::new_seeing(&ds, &req, None, frames, tch::Device::Cpu)
        .map_err(|e| e.to_string())?;
    for _ in 0..warmup {
        trainer.step();
    }
    let mut phases = demo_score_policy::train::StepPhases::default();
    let t = Instant::now();
    for _ in 0..steps {
        trainer.step_timed(&mut phases);
    }
    let steps_per_s = steps as f64 / t.elapsed().as_secs_f64();
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let ckpt = dir.path().join("ckpt");
    trainer.save(&ckpt).map_err(|e| e.to_string())?;
    let policy = Loaded::load(&ckpt).map_err(|e| e.to_string())?;
    let history = vec![0.1f32; policy.meta.config.obs_horizon() * DIMS];
    let mut rng = demo_score_policy::rng::seeded(1);
    policy.sample(&history, &mut rng);
    let t = Instant::now();
    for _ in 0..infer {
        policy.sample(&history, &mut rng);
    }
    Ok(Measurement {
        network: name.to_string(),
        parameters: trainer.parameters(),
        steps_per_s,
        infer_ms_per_chunk: 1000.0 * t.elapsed().as_secs_f64() / infer.max(1) as f64,
        peak_rss_mb: peak_rss_mb(),
        matmul_peak_gflops: Some({
            let (m, k, n) = main_shape(name);
            matmul_peak_gflops(m, k, n)
        }),
        phases: Some(phases),
        train_flops_per_step: dense_flops(name, &trainer),
    })
}

/// The MLP denoisers' flops per training step, counted from their weights:
/// each linear layer (`[out, in]`) costs 2·batch·in·out forward and twice
/// that backward. `None` for the U-Net and ACT, whose weights are reused
/// across positions (the reference's count covers them).
fn dense_flops(name: &str, trainer: &Trainer) -> Option<f64> {
    if !name.starts_with("diffusion-mlp") && !name.starts_with("diffusion-resmlp") {
        return None;
    }
    let batch = network(name).ok()?.optim().batch as f64;
    let per_sample: f64 = trainer
        .parameter_shapes()
        .iter()
        .filter(|s| s.len() == 2)
        .map(|s| (s[0] * s[1]) as f64)
        .sum();
    Some(6.0 * batch * per_sample)
}

/// One network: ours beside the PyTorch reference.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The network's name.
    pub network: String,
    /// Timed training steps.
    pub steps: usize,
    /// Our figures.
    pub ours: Measurement,
    /// The reference's figures, when run.
    pub reference: Option<Measurement>,
    /// ours / reference steps per second.
    pub train_speedup: Option<f64>,
    /// reference / ours latency.
    pub infer_speedup: Option<f64>,
    /// Our training GFLOP/s (the reference's flop count × our steps/s).
    pub gflops: Option<f64>,
    /// The reference's training GFLOP/s.
    pub reference_gflops: Option<f64>,
}

fn run_json(cmd: &mut Command, what: &str) -> Result<Measurement, String> {
    let out = cmd
        .output()
        .map_err(|e| format!("{what}: could not start: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "{what} failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or("");
    serde_json::from_str(line).map_err(|e| format!("{what}: unreadable output ({e}): {text}"))
}

/// Measure `networks`, each in a child process of `exe`, and the PyTorch
/// reference with `python` (skipped when `None`).
#[allow(clippy::too_many_arguments)]
pub fn run(
    exe: &Path,
    networks: &[String],
    steps: Option<usize>,
    repeats: usize,
    threads: usize,
    python: Option<&Path>,
    tools: &Path,
    log: &dyn Fn(&str),
) -> Result<Vec<Row>, String> {
    let mut rows = Vec::new();
    for name in networks {
        network(name)?;
        let steps = steps.unwrap_or_else(|| default_steps(name));
        let warmup = 3.min(steps);
        let infer = if name.ends_with("paper") { 5 } else { 50 };
        // Alternate ours and the reference `repeats` times and keep each one's
        // best run: the usual guard against a noisy shared machine.
        let mut ours: Option<Measurement> = None;
        let mut reference: Option<Measurement> = None;
        let best = |a: Option<Measurement>, b: Measurement| match a {
            Some(a) if a.steps_per_s >= b.steps_per_s => Some(Measurement {
                infer_ms_per_chunk: a.infer_ms_per_chunk.min(b.infer_ms_per_chunk),
                matmul_peak_gflops: max_of(a.matmul_peak_gflops, b.matmul_peak_gflops),
                ..a
            }),
            Some(a) => Some(Measurement {
                infer_ms_per_chunk: a.infer_ms_per_chunk.min(b.infer_ms_per_chunk),
                matmul_peak_gflops: max_of(a.matmul_peak_gflops, b.matmul_peak_gflops),
                ..b
            }),
            None => Some(b),
        };
        // Both sides take the same timing flags.
        let shared = [
            "--threads".to_string(),
            threads.to_string(),
            "--steps".into(),
            steps.to_string(),
            "--warmup".into(),
            warmup.to_string(),
            "--infer".into(),
            infer.to_string(),
        ];
        for r in 0..repeats.max(1) {
            log(&format!(
                "{name}: demo-score, {steps} steps (run {}) ...",
                r + 1
            ));
            let m = run_json(
                Command::new(exe)
                    .args(["perf", "policy", "--one", name])
                    .args(&shared),
                &format!("demo-score on {name}"),
            )?;
            ours = best(ours, m);
            if let Some(py) = python {
                log(&format!("{name}: PyTorch reference (run {}) ...", r + 1));
                let m = run_json(
                    Command::new(py)
                        .arg(tools.join("bench_policy_torch.py"))
                        .args(["--network", name])
                        .args(&shared),
                    &format!("PyTorch reference on {name} (`make bench-setup` installs it)"),
                )?;
                reference = best(reference, m);
            }
        }
        let ours = ours.ok_or_else(|| format!("{name}: no measurement"))?;
        let flops = reference
            .as_ref()
            .and_then(|r| r.train_flops_per_step)
            .or(ours.train_flops_per_step);
        rows.push(Row {
            gflops: flops.map(|f| f * ours.steps_per_s / 1e9),
            reference_gflops: flops
                .zip(reference.as_ref())
                .map(|(f, r)| f * r.steps_per_s / 1e9),
            network: name.clone(),
            steps,
            train_speedup: reference.as_ref().map(|r| ours.steps_per_s / r.steps_per_s),
            infer_speedup: reference
                .as_ref()
                .map(|r| r.infer_ms_per_chunk / ours.infer_ms_per_chunk),
            ours,
            reference,
        });
    }
    Ok(rows)
}

/// The rows as a table.
pub fn format_report(rows: &[Row], threads: usize) -> String {
    let mut s = format!(
        "policy training and inference, {threads} threads, CPU (14-d observations and actions; batch 256 diffusion, 64 ACT)\n\n\
         | network | params | steps/s ours | steps/s PyTorch | × | peak RSS ours / PyTorch (MB) | ms/chunk ours | ms/chunk PyTorch | × |\n\
         |---|---|---|---|---|---|---|---|---|\n"
    );
    for r in rows {
        let (rs, rm, ri) = match &r.reference {
            Some(m) => (
                format!("{:.2}", m.steps_per_s),
                format!("{:.0}", m.peak_rss_mb),
                format!("{:.2}", m.infer_ms_per_chunk),
            ),
            None => ("–".into(), "–".into(), "–".into()),
        };
        let x = |v: Option<f64>| v.map(|v| format!("{v:.2}")).unwrap_or_else(|| "–".into());
        s.push_str(&format!(
            "| {} | {:.2} M | {:.2} | {rs} | {} | {:.0} / {rm} | {:.2} | {ri} | {} |\n",
            r.network,
            r.ours.parameters as f64 / 1e6,
            r.ours.steps_per_s,
            x(r.train_speedup),
            r.ours.peak_rss_mb,
            r.ours.infer_ms_per_chunk,
            x(r.infer_speedup),
        ));
    }
    s.push_str(
        "\nwhere a training step's time goes (ours, share of the timed steps' wall time)\n\n\
         | network | ms/step | batch | forward + loss | backward | AdamW | EMA |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let Some(p) = &r.ours.phases else { continue };
        let total = p.batch + p.forward + p.backward + p.optimizer + p.ema;
        let pc = |x: f64| format!("{:.0}%", 100.0 * x / total.max(1e-12));
        s.push_str(&format!(
            "| {} | {:.1} | {} | {} | {} | {} | {} |\n",
            r.network,
            1000.0 * total / p.steps.max(1) as f64,
            pc(p.batch),
            pc(p.forward),
            pc(p.backward),
            pc(p.optimizer),
            pc(p.ema),
        ));
    }
    s.push_str(
        "\ntraining arithmetic (flops per step counted by PyTorch's FlopCounterMode on the twin network) beside LibTorch's matmul at the network's main shape\n\n\
         | network | GFLOP per step | GFLOP/s ours | GFLOP/s PyTorch | main matmul (M × K × N) | its GFLOP/s | ours, % of it |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        let flops = r
            .reference
            .as_ref()
            .and_then(|m| m.train_flops_per_step)
            .or(r.ours.train_flops_per_step);
        let peak = r.ours.matmul_peak_gflops;
        let (m, k, n) = main_shape(&r.network);
        let g = |v: Option<f64>| v.map(|v| format!("{v:.1}")).unwrap_or_else(|| "–".into());
        s.push_str(&format!(
            "| {} | {} | {} | {} | {m} × {k} × {n} | {} | {} |\n",
            r.network,
            flops
                .map(|f| format!("{:.3}", f / 1e9))
                .unwrap_or_else(|| "– (needs the reference)".into()),
            g(r.gflops),
            g(r.reference_gflops),
            g(peak),
            r.gflops
                .zip(peak)
                .map(|(a, p)| format!("{:.0}%", 100.0 * a / p.max(1e-9)))
                .unwrap_or_else(|| "–".into()),
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn measures_a_small_network() {
        tch::set_num_threads(1);
        let m = measure("act-cpu", 2, 1, 2).unwrap();
        assert!(m.steps_per_s > 0.0 && m.infer_ms_per_chunk > 0.0);
        assert!(m.parameters > 10_000 && m.peak_rss_mb > 1.0);
        assert!(m.matmul_peak_gflops.is_some_and(|g| g > 0.0));
        let p = m.phases.unwrap();
        assert_eq!(p.steps, 2);
        assert!(p.forward > 0.0 && p.backward > 0.0 && p.optimizer > 0.0);
        // ACT reuses its weights across tokens: no count from the weights.
        assert_eq!(m.train_flops_per_step, None);
        assert!(network("resnet").is_err());
        // The MLP denoiser's count: 6 · batch · in · out over its four layers
        // ([chunk + cond + temb] → 256 → 256 → 256 → chunk; 14-d, horizons 2 and 16).
        let m = measure("diffusion-mlp-cpu", 1, 0, 1).unwrap();
        let (chunk, cond, temb) = (16 * 14, 2 * 14, 64);
        let macs = (chunk + cond + temb) * 256 + 256 * 256 * 2 + 256 * chunk;
        assert_eq!(m.train_flops_per_step, Some(6.0 * 256.0 * macs as f64));
    }
}

/// How LibTorch's OpenMP threads wait, as the contention benchmark compares.
pub const WAIT_POLICIES: [(&str, &str, &str); 3] = [
    ("spin (LibTorch's own default)", "GOMP_SPINCOUNT", "300000"),
    (
        "short spin (demo-score's default)",
        "GOMP_SPINCOUNT",
        "3000",
    ),
    ("passive", "OMP_WAIT_POLICY", "PASSIVE"),
];

/// One wait policy's training speed alone and with a second, identical
/// training on the same cores.
#[derive(Debug, Clone, Serialize)]
pub struct ContentionRow {
    /// The wait policy.
    pub policy: String,
    /// Training steps per second alone.
    pub solo_steps_per_s: f64,
    /// Each of two trainings at once (the slower of the two).
    pub side_by_side_steps_per_s: f64,
}

impl ContentionRow {
    /// How many times longer a training takes beside another one.
    pub fn slowdown(&self) -> f64 {
        self.solo_steps_per_s / self.side_by_side_steps_per_s.max(1e-12)
    }
}

/// Train `network` for `steps` in child processes (`exe perf policy --one`)
/// under each wait policy: once alone, then two at once.
pub fn contention(
    exe: &Path,
    network: &str,
    steps: usize,
    threads: usize,
    log: &dyn Fn(&str),
) -> Result<Vec<ContentionRow>, String> {
    let child = |var: &str, value: &str| {
        let mut c = std::process::Command::new(exe);
        c.args(["perf", "policy", "--no-reference", "--one", network])
            .args([
                "--steps",
                &steps.to_string(),
                "--threads",
                &threads.to_string(),
            ])
            .env_remove("GOMP_SPINCOUNT")
            .env_remove("OMP_WAIT_POLICY")
            .env(var, value)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::null());
        c.spawn()
            .map_err(|e| format!("running {}: {e}", exe.display()))
    };
    let speed = |c: std::process::Child| -> Result<f64, String> {
        let o = c.wait_with_output().map_err(|e| e.to_string())?;
        if !o.status.success() {
            return Err(format!("a {network} training child failed"));
        }
        let m: Measurement = serde_json::from_slice(&o.stdout).map_err(|e| e.to_string())?;
        Ok(m.steps_per_s)
    };
    let mut rows = Vec::new();
    for (name, var, value) in WAIT_POLICIES {
        log(&format!("{name}: alone"));
        let solo = speed(child(var, value)?)?;
        log(&format!("{name}: two at once"));
        let (a, b) = (child(var, value)?, child(var, value)?);
        let pair = speed(a)?.min(speed(b)?);
        rows.push(ContentionRow {
            policy: name.into(),
            solo_steps_per_s: solo,
            side_by_side_steps_per_s: pair,
        });
    }
    Ok(rows)
}

/// The contention table.
pub fn format_contention(rows: &[ContentionRow], network: &str, threads: usize) -> String {
    let mut s = format!(
        "Training {network} ({threads} LibTorch threads) alone and beside an identical training on the same cores:\n\n\
         | OpenMP wait | alone, steps/s | two at once, steps/s each | slowdown |\n|---|---|---|---|\n"
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {:.0} | {:.0} | {:.1}× |\n",
            r.policy,
            r.solo_steps_per_s,
            r.side_by_side_steps_per_s,
            r.slowdown()
        ));
    }
    s
}
