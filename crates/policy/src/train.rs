//! Training a diffusion policy on a `Dataset`, with checkpoints at chosen
//! steps that resume after a crash.
//!
//! Run folder: `run.json` (the training request) and
//! `checkpoints/step_XXXXXXX/{model.safetensors (EMA weights), raw.safetensors,
//! config.json}`, each written atomically. A rerun with the same folder resumes
//! from the latest checkpoint (weights and EMA restored; AdamW moments restart,
//! which is recorded in `run.json`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use demo_score_data::{atomic, DataError, Dataset, Location};
use serde::{Deserialize, Serialize};
use tch::nn::{self, OptimizerConfig};
use tch::{Device, Kind, Tensor};

use crate::diffusion::{CheckpointMeta, DiffusionConfig, MlpDenoiser, Shapes};
use crate::normalize::MinMax;
use crate::rng::Rng;
use crate::schedule::alphas_cumprod;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainRequest {
    pub config: DiffusionConfig,
    pub steps: usize,
    /// Steps after which a checkpoint is saved (the last step always is).
    pub checkpoints: Vec<usize>,
    pub obs_keys: Vec<String>,
    pub action_key: String,
    pub seed: u64,
}

/// `c` evenly spaced checkpoints ending at `steps`.
pub fn even_checkpoints(steps: usize, c: usize) -> Vec<usize> {
    let c = c.max(1);
    (1..=c).map(|i| (steps * i).div_ceil(c)).collect()
}

#[derive(Debug, Clone, Copy)]
pub struct TrainProgress {
    pub step: usize,
    pub steps: usize,
    pub loss: f64,
    pub steps_per_s: f64,
}

/// Training windows: (episode, start frame); obs at t−1..t, actions t−1..t+H−2,
/// clamped at the episode's ends (Diffusion Policy's padding).
struct Windows {
    obs: Vec<Vec<f32>>,
    act: Vec<Vec<f32>>,
    index: Vec<(usize, usize)>,
    weights: Vec<f32>,
}

fn bad(ds: &Dataset, field: &str, msg: impl Into<String>) -> DataError {
    DataError::bad(
        Location::file(ds.source.clone().unwrap_or_default()).field(field),
        msg,
    )
}

fn windows(
    ds: &Dataset,
    req: &TrainRequest,
    obs_norm: &MinMax,
    act_norm: &MinMax,
    frame_weights: Option<&[Vec<f32>]>,
) -> Result<Windows, DataError> {
    let mut w = Windows {
        obs: Vec::new(),
        act: Vec::new(),
        index: Vec::new(),
        weights: Vec::new(),
    };
    for e in 0..ds.episodes.len() {
        let (mut o, _) = ds.episode_matrix(e, &req.obs_keys)?;
        let (mut a, _) = ds.episode_matrix(e, std::slice::from_ref(&req.action_key))?;
        obs_norm.normalize(&mut o);
        act_norm.normalize(&mut a);
        for t in 0..ds.episodes[e].len {
            let wt = frame_weights
                .map(|fw| fw[e].get(t).copied().unwrap_or(0.0))
                .unwrap_or(1.0);
            if wt > 0.0 {
                w.index.push((e, t));
                w.weights.push(wt);
            }
        }
        w.obs.push(o);
        w.act.push(a);
    }
    if w.index.is_empty() {
        return Err(bad(
            ds,
            &req.action_key,
            "no training samples (every episode empty or weighted 0)",
        ));
    }
    Ok(w)
}

fn batch(
    w: &Windows,
    picks: &[usize],
    cfg: &DiffusionConfig,
    shapes: &Shapes,
) -> (Tensor, Tensor, Tensor) {
    let (od, ad) = (shapes.obs_dims, shapes.action_dims);
    let mut obs = Vec::with_capacity(picks.len() * cfg.obs_horizon * od);
    let mut act = Vec::with_capacity(picks.len() * cfg.pred_horizon * ad);
    let mut wts = Vec::with_capacity(picks.len());
    for &p in picks {
        let (e, t) = w.index[p];
        let len = w.obs[e].len() / od;
        for k in 0..cfg.obs_horizon {
            let f = (t + k + 1).saturating_sub(cfg.obs_horizon).min(len - 1);
            obs.extend_from_slice(&w.obs[e][f * od..(f + 1) * od]);
        }
        for k in 0..cfg.pred_horizon {
            let f = (t + k).saturating_sub(cfg.obs_horizon - 1).min(len - 1);
            act.extend_from_slice(&w.act[e][f * ad..(f + 1) * ad]);
        }
        wts.push(w.weights[p]);
    }
    let b = picks.len() as i64;
    (
        Tensor::from_slice(&obs).view([b, -1]),
        Tensor::from_slice(&act).view([b, -1]),
        Tensor::from_slice(&wts),
    )
}

fn checkpoint_dir(run: &Path, step: usize) -> PathBuf {
    run.join("checkpoints").join(format!("step_{step:07}"))
}

/// Saved checkpoint steps in `run`, ascending.
pub fn saved_checkpoints(run: &Path) -> Vec<usize> {
    let mut v: Vec<usize> = std::fs::read_dir(run.join("checkpoints"))
        .map(|rd| {
            rd.filter_map(|e| {
                e.ok()?
                    .file_name()
                    .to_str()?
                    .strip_prefix("step_")?
                    .parse()
                    .ok()
            })
            .collect()
        })
        .unwrap_or_default();
    v.sort_unstable();
    v
}

/// The folder of checkpoint `step` (or the latest when `None`).
pub fn checkpoint_path(run: &Path, step: Option<usize>) -> Result<PathBuf, String> {
    let saved = saved_checkpoints(run);
    let step = match step {
        Some(s) if saved.contains(&s) => s,
        Some(s) => {
            return Err(format!(
                "{}: no checkpoint at step {s} (have {saved:?})",
                run.display()
            ))
        }
        None => *saved
            .last()
            .ok_or_else(|| format!("{}: no checkpoints", run.display()))?,
    };
    Ok(checkpoint_dir(run, step))
}

fn lr_at(cfg: &DiffusionConfig, step: usize, total: usize) -> f64 {
    if step < cfg.warmup_steps {
        return cfg.lr * (step + 1) as f64 / cfg.warmup_steps as f64;
    }
    let span = total.saturating_sub(cfg.warmup_steps).max(1) as f64;
    let progress = (step - cfg.warmup_steps) as f64 / span;
    cfg.lr * 0.5 * (1.0 + (std::f64::consts::PI * progress.min(1.0)).cos())
}

/// Train (or resume) into `run`. `frame_weights[e][t]` weights each training
/// sample (0 drops it): the loss-weighting baseline and chunk-level curation.
pub fn train(
    ds: &Dataset,
    req: &TrainRequest,
    run: &Path,
    frame_weights: Option<&[Vec<f32>]>,
    progress: &mut dyn FnMut(TrainProgress),
) -> Result<Vec<usize>, DataError> {
    let cfg = &req.config;
    let rt = |ctx: &str| {
        let ctx = ctx.to_string();
        move |e: tch::TchError| DataError::runtime(ctx.clone(), e)
    };
    std::fs::create_dir_all(run)
        .map_err(|e| DataError::io(format!("creating {}", run.display()), e))?;
    let run_json = run.join("run.json");
    if let Ok(text) = std::fs::read_to_string(&run_json) {
        let prev: TrainRequest = serde_json::from_str(&text)
            .map_err(|e| DataError::bad(Location::file(&run_json), e.to_string()))?;
        if &prev != req {
            return Err(DataError::bad(Location::file(&run_json), "this run folder was started with different settings; use a new --out or the same settings to resume"));
        }
    } else {
        std::fs::write(
            &run_json,
            serde_json::to_string_pretty(req).unwrap_or_default(),
        )
        .map_err(|e| DataError::io("writing run.json", e))?;
    }
    let obs_dims = ds.feature_dims(&req.obs_keys)?;
    let action_dims = ds.feature_dims(std::slice::from_ref(&req.action_key))?;
    let shapes = Shapes {
        obs_dims,
        action_dims,
    };
    let all = |keys: &[String]| -> Result<Vec<f32>, DataError> {
        Ok((0..ds.episodes.len())
            .map(|e| ds.episode_matrix(e, keys).map(|m| m.0))
            .collect::<Result<Vec<_>, _>>()?
            .concat())
    };
    let obs_norm = MinMax::fit(&all(&req.obs_keys)?, obs_dims);
    let act_norm = MinMax::fit(&all(std::slice::from_ref(&req.action_key))?, action_dims);
    let w = windows(ds, req, &obs_norm, &act_norm, frame_weights)?;

    tch::manual_seed(req.seed as i64);
    let mut vs = nn::VarStore::new(Device::Cpu);
    let net = MlpDenoiser::new(&vs.root(), cfg, &shapes);
    let mut ema = nn::VarStore::new(Device::Cpu);
    let _ema_net = MlpDenoiser::new(&ema.root(), cfg, &shapes);
    ema.copy(&vs).map_err(rt("initialising EMA"))?;
    let mut start = 0;
    if let Some(&last) = saved_checkpoints(run).last() {
        let dir = checkpoint_dir(run, last);
        vs.load(dir.join("raw.safetensors"))
            .map_err(rt("resuming raw weights"))?;
        ema.load(dir.join("model.safetensors"))
            .map_err(rt("resuming EMA weights"))?;
        start = last;
    }
    let mut opt = nn::AdamW {
        beta1: 0.95,
        beta2: 0.999,
        wd: cfg.weight_decay,
        ..Default::default()
    }
    .build(&vs, cfg.lr)
    .map_err(rt("building AdamW"))?;
    let alphas = alphas_cumprod(cfg.train_timesteps);
    let sqrt_a: Vec<f32> = alphas.iter().map(|a| a.sqrt() as f32).collect();
    let sqrt_1ma: Vec<f32> = alphas.iter().map(|a| (1.0 - a).sqrt() as f32).collect();
    let mut rng = Rng::new(req.seed.wrapping_add(start as u64 * 7919));
    let meta = |step: usize| CheckpointMeta {
        policy: "diffusion".into(),
        config: cfg.clone(),
        shapes: shapes.clone(),
        obs_keys: req.obs_keys.clone(),
        action_key: req.action_key.clone(),
        obs_norm: obs_norm.clone(),
        action_norm: act_norm.clone(),
        step,
    };
    let mut saves: Vec<usize> = req
        .checkpoints
        .iter()
        .copied()
        .filter(|&s| s > 0 && s <= req.steps)
        .collect();
    if !saves.contains(&req.steps) {
        saves.push(req.steps);
    }
    let timer = Instant::now();
    let mut loss_avg = 0f64;
    for step in start..req.steps {
        opt.set_lr(lr_at(cfg, step, req.steps));
        let picks: Vec<usize> = (0..cfg.batch).map(|_| rng.below(w.index.len())).collect();
        let (obs, x0, wts) = batch(&w, &picks, cfg, &shapes);
        let ts: Vec<i64> = (0..picks.len())
            .map(|_| rng.below(cfg.train_timesteps) as i64)
            .collect();
        let noise = Tensor::from_slice(&rng.normals(picks.len() * cfg.pred_horizon * action_dims))
            .view([picks.len() as i64, -1]);
        let sa = Tensor::from_slice(&ts.iter().map(|&t| sqrt_a[t as usize]).collect::<Vec<_>>())
            .unsqueeze(-1);
        let s1 = Tensor::from_slice(&ts.iter().map(|&t| sqrt_1ma[t as usize]).collect::<Vec<_>>())
            .unsqueeze(-1);
        let xt = &x0 * sa + &noise * s1;
        let pred = net.forward(&xt, &Tensor::from_slice(&ts), &obs);
        let per_sample = (pred - noise)
            .square()
            .mean_dim([1i64].as_slice(), false, Kind::Float);
        let loss = (per_sample * &wts).sum(Kind::Float) / wts.sum(Kind::Float);
        opt.backward_step(&loss);
        // EMA of weights (Diffusion Policy's schedule: decay = 1 − (1 + step)^−power).
        let decay = (1.0 - (1.0 + step as f64).powf(-cfg.ema_power)).clamp(0.0, cfg.ema_max);
        tch::no_grad(|| {
            let src = vs.variables();
            for (name, mut e) in ema.variables() {
                if let Some(p) = src.get(&name) {
                    e.copy_(&(&e * decay + p * (1.0 - decay)));
                }
            }
        });
        let l = loss.double_value(&[]);
        loss_avg = if step == start {
            l
        } else {
            0.98 * loss_avg + 0.02 * l
        };
        let done = step + 1;
        if done % 50 == 0 || done == req.steps {
            progress(TrainProgress {
                step: done,
                steps: req.steps,
                loss: loss_avg,
                steps_per_s: (done - start) as f64 / timer.elapsed().as_secs_f64(),
            });
        }
        if saves.contains(&done) {
            let dir = checkpoint_dir(run, done);
            let m = meta(done);
            atomic::write_dir(&dir, |tmp| {
                ema.save(tmp.join("model.safetensors"))
                    .map_err(|e| DataError::runtime("saving EMA weights", e))?;
                vs.save(tmp.join("raw.safetensors"))
                    .map_err(|e| DataError::runtime("saving weights", e))?;
                std::fs::write(
                    tmp.join("config.json"),
                    serde_json::to_string_pretty(&m).unwrap_or_default(),
                )
                .map_err(|e| DataError::io("writing config.json", e))
            })?;
        }
    }
    Ok(saved_checkpoints(run))
}
