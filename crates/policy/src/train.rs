//! Training either policy on a `Dataset`, with checkpoints at chosen steps
//! that resume after a crash, and per-demo training losses.
//!
//! Run folder: `run.json` (the training request) and
//! `checkpoints/step_XXXXXXX/{model.safetensors (the weights to act with: EMA
//! for diffusion), raw.safetensors (the trained weights), config.json,
//! optimizer.safetensors (AdamW's moments), train_state.json (step, batch
//! sampler state)}`, each written atomically. A rerun with the same folder
//! resumes from the latest checkpoint and takes the same steps the
//! uninterrupted run would have: weights, EMA, moments and the sampler are
//! restored, and ACT's dropout (LibTorch's global generator) is reseeded from
//! (seed, step) before every step.

use std::path::{Path, PathBuf};
use std::time::Instant;

use demo_score_data::{atomic, DataError, Dataset, FrameSource, Location};
use serde::{Deserialize, Serialize};
use tch::nn;
use tch::{Device, Kind, Tensor};

use crate::adamw::{AdamW, AdamWConfig};
use crate::config::{PolicyConfig, VisionConfig};
use crate::model::{Batch, CheckpointMeta, Model, Shapes};
use crate::normalize::MinMax;
use crate::rng::Rng;
use crate::vision::ImageNorm;

/// What to train: config, budget, checkpoints, features, seed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainRequest {
    /// The policy config.
    pub config: PolicyConfig,
    /// Training steps.
    pub steps: usize,
    /// Steps after which a checkpoint is saved (the last step always is).
    pub checkpoints: Vec<usize>,
    /// Observation feature keys, in input order.
    pub obs_keys: Vec<String>,
    /// The action feature key.
    pub action_key: String,
    /// Seeds initialisation, batches and noise.
    pub seed: u64,
    /// Feed each episode's success label as an extra input (return-conditioned
    /// policy); actors set it to 1.
    #[serde(default)]
    pub success_flag: bool,
    /// Fine-tune: start from this checkpoint's weights and keep its
    /// normalisation (its shapes and policy config must match).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub init_from: Option<PathBuf>,
}

/// `c` evenly spaced checkpoints ending at `steps`.
pub fn even_checkpoints(steps: usize, c: usize) -> Vec<usize> {
    let c = c.max(1);
    (1..=c).map(|i| (steps * i).div_ceil(c)).collect()
}

/// A progress report (every 50 steps and at the end).
#[derive(Debug, Clone, Copy)]
pub struct TrainProgress {
    /// Steps done.
    pub step: usize,
    /// Steps in all.
    pub steps: usize,
    /// Smoothed batch loss.
    pub loss: f64,
    /// Steps per second this invocation.
    pub steps_per_s: f64,
}

/// Normalised episodes and the (episode, frame) training samples. A sample at
/// frame t sees observations t−To+1..t and predicts actions from t−To+1 on,
/// clamped at the episode's ends (Diffusion Policy's padding; ACT masks the
/// actions past the end).
pub(crate) struct Windows {
    obs: Vec<Vec<f32>>,
    /// Per episode, the camera's frames at the config's `image_size` (HWC
    /// bytes, one per frame; empty for a low-dim policy).
    images: Vec<Vec<u8>>,
    act: Vec<Vec<f32>>,
    flag: Vec<f32>,
    pub(crate) index: Vec<(usize, usize)>,
    weights: Vec<f32>,
}

fn bad(ds: &Dataset, field: &str, msg: impl Into<String>) -> DataError {
    DataError::bad(
        Location::file(ds.source.clone().unwrap_or_default()).field(field),
        msg,
    )
}

/// The camera's frames of every episode, at the config's `image_size`.
fn camera_frames(
    ds: &Dataset,
    vision: &VisionConfig,
    frames: Option<&mut dyn FrameSource>,
) -> Result<Vec<Vec<u8>>, DataError> {
    let at = || Location::file(ds.source.clone().unwrap_or_default());
    let Some(frames) = frames else {
        return Err(DataError::bad(
            at().field(format!("observation.images.{}", vision.camera)),
            format!(
                "the policy sees camera {:?}: it needs that camera's frames (a dataset that stores them, or a task that renders them, e.g. --task aloha-insertion)",
                vision.camera
            ),
        ));
    };
    let cameras = frames.cameras();
    let Some(c) = cameras.iter().position(|n| n == &vision.camera) else {
        return Err(DataError::bad(
            at().field(format!("observation.images.{}", vision.camera)),
            format!(
                "the policy sees camera {:?}; the frames have {cameras:?}",
                vision.camera
            ),
        ));
    };
    let (sh, sw) = frames.frame_shape();
    let [h, w] = vision.image_size;
    let mut out = vec![Vec::new(); cameras.len()];
    let mut all = Vec::with_capacity(ds.episodes.len());
    for ep in &ds.episodes {
        frames.render(ep, &mut out).map_err(|e| {
            DataError::bad(
                at().episode(ep.source_index)
                    .field(format!("observation.images.{}", vision.camera)),
                e,
            )
        })?;
        let size = sh * sw * 3;
        if out[c].len() != ep.len * size {
            return Err(DataError::bad(
                at().episode(ep.source_index)
                    .field(format!("observation.images.{}", vision.camera)),
                format!(
                    "{} bytes of frames for {} frames of {sh}×{sw}",
                    out[c].len(),
                    ep.len
                ),
            ));
        }
        let mut resized = Vec::with_capacity(ep.len * h * w * 3);
        for f in out[c].chunks_exact(size) {
            resized.extend(crate::vision::resize(f, (sh, sw), (h, w)));
        }
        all.push(resized);
    }
    Ok(all)
}

pub(crate) fn windows(
    ds: &Dataset,
    meta: &CheckpointMeta,
    frame_weights: Option<&[Vec<f32>]>,
    frames: Option<&mut dyn FrameSource>,
) -> Result<Windows, DataError> {
    let images = match meta.config.vision() {
        Some(v) => camera_frames(ds, v, frames)?,
        None => Vec::new(),
    };
    let mut w = Windows {
        images,
        obs: Vec::new(),
        act: Vec::new(),
        flag: Vec::new(),
        index: Vec::new(),
        weights: Vec::new(),
    };
    for (e, ep) in ds.episodes.iter().enumerate() {
        let (mut o, _) = ds.episode_matrix(e, &meta.obs_keys)?;
        let (mut a, _) = ds.episode_matrix(e, std::slice::from_ref(&meta.action_key))?;
        meta.obs_norm.normalize(&mut o);
        meta.action_norm.normalize(&mut a);
        if meta.success_flag && ep.success.is_none() {
            return Err(DataError::bad(
                Location::file(ds.source.clone().unwrap_or_default())
                    .episode(ep.source_index)
                    .field("success"),
                "conditioning on success needs every episode labelled",
            ));
        }
        for t in 0..ep.len {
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
        w.flag.push(ep.success.unwrap_or(1.0));
    }
    if w.index.is_empty() {
        return Err(bad(
            ds,
            &meta.action_key,
            "no training samples (every episode empty or weighted 0)",
        ));
    }
    Ok(w)
}

/// The batch of windows `picks`; `augment` draws each sample's random crop
/// (training), else frames are centre-cropped.
pub(crate) fn batch(
    w: &Windows,
    picks: &[usize],
    meta: &CheckpointMeta,
    device: Device,
    mut augment: Option<&mut Rng>,
) -> (Batch, Tensor) {
    let vision = meta.config.vision();
    let mut crops = Vec::new();
    let (od, ad) = (meta.shapes.obs_dims, meta.shapes.action_dims);
    let to = meta.config.obs_horizon();
    let h = meta.config.pred_horizon();
    let mut obs = Vec::with_capacity(picks.len() * to * meta.cond_dims());
    let mut act = Vec::with_capacity(picks.len() * h * ad);
    let mut pad = Vec::with_capacity(picks.len() * h);
    let mut wts = Vec::with_capacity(picks.len());
    for &p in picks {
        let (e, t) = w.index[p];
        let len = w.obs[e].len() / od;
        let origin = vision.map(|v| crate::vision::crop_origin(v, augment.as_deref_mut()));
        for k in 0..to {
            let f = (t + k + 1).saturating_sub(to).min(len - 1);
            obs.extend_from_slice(&w.obs[e][f * od..(f + 1) * od]);
            if meta.success_flag {
                obs.push(w.flag[e]);
            }
            if let (Some(v), Some(origin)) = (vision, origin) {
                let [h, wd] = v.image_size;
                let size = h * wd * 3;
                let frame = &w.images[e][f * size..(f + 1) * size];
                crate::vision::crop_into(
                    frame,
                    wd,
                    origin,
                    (v.crop_size[0], v.crop_size[1]),
                    &mut crops,
                );
            }
        }
        for k in 0..h {
            let raw = (t + k).saturating_sub(to - 1);
            let f = raw.min(len - 1);
            act.extend_from_slice(&w.act[e][f * ad..(f + 1) * ad]);
            pad.push(raw > len - 1);
        }
        wts.push(w.weights[p]);
    }
    let b = picks.len() as i64;
    let images = match (vision, &meta.image_norm) {
        (Some(v), Some(norm)) => Some(crate::vision::to_input(
            &crops,
            picks.len() * to,
            v,
            norm,
            device,
        )),
        _ => None,
    };
    (
        Batch {
            obs: Tensor::from_slice(&obs).view([b, -1]).to_device(device),
            actions: Tensor::from_slice(&act).view([b, -1]).to_device(device),
            is_pad: Tensor::from_slice(&pad).view([b, -1]).to_device(device),
            images,
        },
        Tensor::from_slice(&wts).to_device(device),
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
pub fn checkpoint_path(run: &Path, step: Option<usize>) -> Result<PathBuf, DataError> {
    let saved = saved_checkpoints(run);
    let step = match step {
        Some(s) if saved.contains(&s) => s,
        Some(s) => {
            return Err(DataError::bad(
                Location::file(run),
                format!("no checkpoint at step {s} (have {saved:?})"),
            ))
        }
        None => *saved
            .last()
            .ok_or_else(|| DataError::bad(Location::file(run), "no checkpoints"))?,
    };
    Ok(checkpoint_dir(run, step))
}

/// Normalisation and shapes fitted on `ds` for `req`.
fn fit_meta(ds: &Dataset, req: &TrainRequest) -> Result<CheckpointMeta, DataError> {
    let obs_dims = ds.feature_dims(&req.obs_keys)?;
    let action_dims = ds.feature_dims(std::slice::from_ref(&req.action_key))?;
    let all = |keys: &[String]| -> Result<Vec<f32>, DataError> {
        Ok((0..ds.episodes.len())
            .map(|e| ds.episode_matrix(e, keys).map(|m| m.0))
            .collect::<Result<Vec<_>, _>>()?
            .concat())
    };
    Ok(CheckpointMeta {
        config: req.config.clone(),
        shapes: Shapes {
            obs_dims,
            action_dims,
        },
        obs_keys: req.obs_keys.clone(),
        action_key: req.action_key.clone(),
        obs_norm: MinMax::fit(&all(&req.obs_keys)?, obs_dims),
        action_norm: MinMax::fit(&all(std::slice::from_ref(&req.action_key))?, action_dims),
        success_flag: req.success_flag,
        step: 0,
        image_norm: None,
    })
}

/// LibTorch's generator is global: held while seeding and drawing from it
/// (initialisation, ACT's dropout) so concurrent trainings in one process
/// (tests, baselines) stay seeded.
static TORCH_RNG: std::sync::Mutex<()> = std::sync::Mutex::new(());

const OPTIMIZER_FILE: &str = "optimizer.safetensors";
const STATE_FILE: &str = "train_state.json";

/// What a checkpoint needs beyond weights and moments to continue exactly.
#[derive(Debug, Serialize, Deserialize)]
struct TrainState {
    step: usize,
    /// The batch and noise sampler ([`Rng`]) as it stood after `step` steps.
    sampler_state: u64,
}

/// Wall seconds per phase, summed over [`Trainer::step_timed`] steps.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct StepPhases {
    /// Steps timed.
    pub steps: usize,
    /// Drawing the windows and copying them into tensors.
    pub batch: f64,
    /// The forward pass and the loss (noise and timesteps drawn).
    pub forward: f64,
    /// Backpropagation.
    pub backward: f64,
    /// AdamW's update (one fused pass per parameter on CPU) and zeroing the gradients.
    pub optimizer: f64,
    /// The EMA copy's update.
    pub ema: f64,
}

/// One training run in memory: data windows, network, EMA, optimiser.
/// [`train`] drives it with checkpoints; benchmarks time [`Trainer::step`].
pub struct Trainer {
    req: TrainRequest,
    meta: CheckpointMeta,
    windows: Windows,
    model: Model,
    vs: nn::VarStore,
    ema: Option<(nn::VarStore, f64, f64)>,
    /// (EMA tensor, trained tensor) pairs, matched by name once.
    ema_pairs: Vec<(Tensor, Tensor)>,
    opt: AdamW,
    rng: Rng,
    device: Device,
    /// Steps taken so far (including those restored by resuming).
    pub step: usize,
}

fn tch_err(ctx: &str) -> impl Fn(tch::TchError) -> DataError {
    let ctx = ctx.to_string();
    move |e| DataError::runtime(ctx.clone(), e)
}

impl Trainer {
    /// A trainer of `req` on `ds`, weights per frame optional, on `device`.
    pub fn new(
        ds: &Dataset,
        req: &TrainRequest,
        frame_weights: Option<&[Vec<f32>]>,
        device: Device,
    ) -> Result<Trainer, DataError> {
        Trainer::new_seeing(ds, req, frame_weights, None, device)
    }

    /// [`Trainer::new`] for a policy that sees a camera: `frames` gives each
    /// episode's images (read once, resized, held in memory).
    pub fn new_seeing(
        ds: &Dataset,
        req: &TrainRequest,
        frame_weights: Option<&[Vec<f32>]>,
        frames: Option<&mut dyn FrameSource>,
        device: Device,
    ) -> Result<Trainer, DataError> {
        let mut meta = fit_meta(ds, req)?;
        let init_dir = match &req.init_from {
            Some(dir) => {
                let path = dir.join("config.json");
                let text = std::fs::read_to_string(&path)
                    .map_err(|e| DataError::io(format!("reading {}", path.display()), e))?;
                let base: CheckpointMeta = serde_json::from_str(&text)
                    .map_err(|e| DataError::bad(Location::file(&path), e.to_string()))?;
                if base.shapes != meta.shapes
                    || base.config != meta.config
                    || base.success_flag != meta.success_flag
                {
                    return Err(DataError::bad(
                        Location::file(&path),
                        "cannot fine-tune from this checkpoint: its policy config, shapes or success flag differ",
                    ));
                }
                meta.obs_norm = base.obs_norm;
                meta.action_norm = base.action_norm;
                meta.image_norm = base.image_norm;
                Some(dir.clone())
            }
            None => None,
        };
        let windows = windows(ds, &meta, frame_weights, frames)?;
        if meta.config.vision().is_some() && meta.image_norm.is_none() {
            meta.image_norm = Some(ImageNorm::fit(windows.images.iter().map(|v| v.as_slice())));
        }
        let net_err =
            |e: String| DataError::bad(Location::file("the policy config").field("config"), e);
        let init = TORCH_RNG.lock().unwrap_or_else(|p| p.into_inner());
        tch::manual_seed(req.seed as i64);
        let vs = nn::VarStore::new(device);
        let model = Model::new(
            &vs.root(),
            &req.config,
            meta.cond_dims(),
            meta.shapes.action_dims,
        )
        .map_err(net_err)?;
        let ema = match &req.config {
            PolicyConfig::Diffusion(c) => {
                let mut e = nn::VarStore::new(device);
                Model::new(
                    &e.root(),
                    &req.config,
                    meta.cond_dims(),
                    meta.shapes.action_dims,
                )
                .map_err(net_err)?;
                e.copy(&vs).map_err(tch_err("initialising EMA"))?;
                Some((e, c.ema_power, c.ema_max))
            }
            PolicyConfig::Act(_) => None,
        };
        drop(init);
        let ema_pairs = match &ema {
            Some((e, _, _)) => {
                let src = vs.variables();
                e.variables()
                    .into_iter()
                    .filter_map(|(name, v)| Some((v, src.get(&name)?.shallow_clone())))
                    .collect()
            }
            None => Vec::new(),
        };
        let optim = req.config.optim();
        let trainable = vs
            .variables()
            .into_iter()
            .filter(|(_, t)| t.requires_grad())
            .collect();
        let opt = AdamW::new(
            trainable,
            AdamWConfig {
                beta1: optim.beta1,
                beta2: optim.beta2,
                eps: 1e-8,
                weight_decay: optim.weight_decay,
            },
        );
        let mut vs = vs;
        let mut ema = ema;
        if let Some(dir) = init_dir {
            vs.load(dir.join("raw.safetensors"))
                .map_err(tch_err("loading the checkpoint to fine-tune"))?;
            if let Some((e, _, _)) = ema.as_mut() {
                e.load(dir.join("model.safetensors"))
                    .map_err(tch_err("loading the checkpoint to fine-tune"))?;
            }
        }
        Ok(Trainer {
            req: req.clone(),
            meta,
            windows,
            model,
            vs,
            ema,
            ema_pairs,
            opt,
            rng: crate::rng::seeded(req.seed),
            device,
            step: 0,
        })
    }

    /// Continue from a saved checkpoint: weights, EMA, AdamW's moments and
    /// the batch sampler (a checkpoint without the last two, from before they
    /// were saved, restarts them).
    fn resume(&mut self, dir: &Path, step: usize) -> Result<(), DataError> {
        self.vs
            .load(dir.join("raw.safetensors"))
            .map_err(tch_err("resuming raw weights"))?;
        if let Some((e, _, _)) = self.ema.as_mut() {
            e.load(dir.join("model.safetensors"))
                .map_err(tch_err("resuming EMA weights"))?;
        }
        self.step = step;
        self.rng = crate::rng::seeded(self.req.seed.wrapping_add(step as u64 * 7919));
        let opt_path = dir.join(OPTIMIZER_FILE);
        if opt_path.exists() {
            self.opt
                .load(&opt_path)
                .map_err(|e| DataError::bad(Location::file(&opt_path), e))?;
        }
        let state_path = dir.join(STATE_FILE);
        if let Ok(text) = std::fs::read_to_string(&state_path) {
            let state: TrainState = serde_json::from_str(&text)
                .map_err(|e| DataError::bad(Location::file(&state_path), e.to_string()))?;
            if state.step != step {
                return Err(DataError::bad(
                    Location::file(&state_path).field("step"),
                    format!("{} in a checkpoint of step {step}", state.step),
                ));
            }
            self.rng = Rng::from_state(state.sampler_state);
        }
        Ok(())
    }

    /// One optimiser step on a fresh batch; returns the batch loss.
    pub fn step(&mut self) -> f64 {
        self.step_with(None)
    }

    /// [`Trainer::step`], adding each phase's wall seconds to `phases`
    /// (`perf policy`'s breakdown; the same arithmetic).
    pub fn step_timed(&mut self, phases: &mut StepPhases) -> f64 {
        self.step_with(Some(phases))
    }

    fn step_with(&mut self, mut phases: Option<&mut StepPhases>) -> f64 {
        let mut clock = Instant::now();
        let mut lap = |slot: fn(&mut StepPhases) -> &mut f64,
                       phases: &mut Option<&mut StepPhases>| {
            if let Some(p) = phases.as_deref_mut() {
                *slot(p) += clock.elapsed().as_secs_f64();
                clock = Instant::now();
            }
        };
        let optim = self.req.config.optim();
        let n = self.windows.index.len();
        let picks: Vec<usize> = (0..optim.batch).map(|_| self.rng.below(n)).collect();
        let (b, wts) = batch(
            &self.windows,
            &picks,
            &self.meta,
            self.device,
            Some(&mut self.rng),
        );
        lap(|p| &mut p.batch, &mut phases);
        // ACT's dropout draws from LibTorch's global generator: seed it from
        // (seed, step), so a resumed run drops what this one would have, and
        // hold it through the forward pass.
        let dropout_seeded = self.model.is_act().then(|| {
            let global = TORCH_RNG.lock().unwrap_or_else(|p| p.into_inner());
            let mut mix = crate::rng::seeded(self.req.seed ^ (self.step as u64).rotate_left(32));
            tch::manual_seed((mix.next_u64() >> 1) as i64);
            global
        });
        let per_sample = self.model.per_sample_loss(&b, &mut self.rng, true);
        drop(dropout_seeded);
        let loss = (per_sample * &wts).sum(Kind::Float) / wts.sum(Kind::Float);
        lap(|p| &mut p.forward, &mut phases);
        loss.backward();
        lap(|p| &mut p.backward, &mut phases);
        self.opt
            .step_accumulated(optim.lr_at(self.step, self.req.steps));
        lap(|p| &mut p.optimizer, &mut phases);
        if let Some((_, power, max)) = &self.ema {
            // Diffusion Policy's EMA schedule: decay = 1 − (1 + step)^−power;
            // in place, ema ← ema + (1 − decay)·(θ − ema).
            let decay = (1.0 - (1.0 + self.step as f64).powf(-*power)).clamp(0.0, *max);
            tch::no_grad(|| {
                for (e, p) in &mut self.ema_pairs {
                    let _ = e.lerp_(p, 1.0 - decay);
                }
            });
        }
        lap(|p| &mut p.ema, &mut phases);
        if let Some(p) = phases {
            p.steps += 1;
        }
        self.step += 1;
        loss.double_value(&[])
    }

    /// Write a self-contained checkpoint folder (atomically).
    pub fn save(&self, dir: &Path) -> Result<(), DataError> {
        let m = CheckpointMeta {
            step: self.step,
            ..self.meta.clone()
        };
        atomic::write_dir(dir, |tmp| {
            self.ema
                .as_ref()
                .map(|e| &e.0)
                .unwrap_or(&self.vs)
                .save(tmp.join("model.safetensors"))
                .map_err(|e| {
                    DataError::runtime(format!("saving weights in {}", dir.display()), e)
                })?;
            self.vs.save(tmp.join("raw.safetensors")).map_err(|e| {
                DataError::runtime(format!("saving weights in {}", dir.display()), e)
            })?;
            self.opt.save(&tmp.join(OPTIMIZER_FILE)).map_err(|e| {
                DataError::runtime(
                    format!("saving the optimiser state in {}", dir.display()),
                    e,
                )
            })?;
            let state = TrainState {
                step: self.step,
                sampler_state: self.rng.state(),
            };
            std::fs::write(
                tmp.join(STATE_FILE),
                serde_json::to_string_pretty(&state).unwrap_or_default(),
            )
            .map_err(|e| DataError::io(format!("writing {}", dir.join(STATE_FILE).display()), e))?;
            std::fs::write(
                tmp.join("config.json"),
                serde_json::to_string_pretty(&m).unwrap_or_default(),
            )
            .map_err(|e| DataError::io(format!("writing {}", dir.join("config.json").display()), e))
        })
    }

    /// The shapes of the trainable tensors (a linear layer's weight is
    /// `[out, in]`).
    pub fn parameter_shapes(&self) -> Vec<Vec<i64>> {
        self.vs
            .trainable_variables()
            .iter()
            .map(|t| t.size())
            .collect()
    }

    /// The network's trainable parameter count.
    pub fn parameters(&self) -> i64 {
        self.vs
            .trainable_variables()
            .iter()
            .map(|t| t.numel() as i64)
            .sum()
    }
}

/// Train (or resume) into `run` on `device`. `frame_weights[e][t]` weights
/// each training sample (0 drops it): the loss-weighting baseline and
/// chunk-level curation.
pub fn train(
    ds: &Dataset,
    req: &TrainRequest,
    run: &Path,
    frame_weights: Option<&[Vec<f32>]>,
    device: Device,
    progress: &mut dyn FnMut(TrainProgress),
) -> Result<Vec<usize>, DataError> {
    train_seeing(ds, req, run, frame_weights, None, device, progress)
}

/// [`train`] for a policy that may see a camera, whose frames `frames` gives.
pub fn train_seeing(
    ds: &Dataset,
    req: &TrainRequest,
    run: &Path,
    frame_weights: Option<&[Vec<f32>]>,
    frames: Option<&mut dyn FrameSource>,
    device: Device,
    progress: &mut dyn FnMut(TrainProgress),
) -> Result<Vec<usize>, DataError> {
    std::fs::create_dir_all(run)
        .map_err(|e| DataError::io(format!("creating {}", run.display()), e))?;
    // Half-written checkpoints of a killed run: it resumes from the last whole one.
    atomic::clean_stale(&run.join("checkpoints"));
    let run_json = run.join("run.json");
    if let Ok(text) = std::fs::read_to_string(&run_json) {
        let same = serde_json::from_str::<TrainRequest>(&text)
            .map(|prev| &prev == req)
            .unwrap_or(false);
        if !same {
            return Err(DataError::bad(Location::file(&run_json), "this run folder was started with different settings; use a new --out or the same settings to resume"));
        }
    } else {
        atomic::write_file(&run_json, |tmp| {
            std::fs::write(tmp, serde_json::to_string_pretty(req).unwrap_or_default())
                .map_err(|e| DataError::io(format!("writing {}", run_json.display()), e))
        })?;
    }
    let mut trainer = Trainer::new_seeing(ds, req, frame_weights, frames, device)?;
    if let Some(&last) = saved_checkpoints(run).last() {
        trainer.resume(&checkpoint_dir(run, last), last)?;
    }
    let start = trainer.step;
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
    while trainer.step < req.steps {
        let l = trainer.step();
        let done = trainer.step;
        loss_avg = if done == start + 1 {
            l
        } else {
            0.98 * loss_avg + 0.02 * l
        };
        if done % 50 == 0 || done == req.steps {
            progress(TrainProgress {
                step: done,
                steps: req.steps,
                loss: loss_avg,
                steps_per_s: (done - start) as f64 / timer.elapsed().as_secs_f64(),
            });
        }
        if saves.contains(&done) {
            trainer.save(&checkpoint_dir(run, done))?;
        }
    }
    Ok(saved_checkpoints(run))
}

/// Each episode's mean training loss under the checkpoint in `dir` (weights
/// it acts with, dropout off), averaged over every frame and `draws` draws of
/// the training noise (diffusion timesteps and noise; ACT's posterior
/// sample). The loss-weighting baseline turns these into demo weights.
pub fn episode_losses(
    ds: &Dataset,
    dir: &Path,
    draws: usize,
    seed: u64,
    device: Device,
) -> Result<Vec<f64>, DataError> {
    let cfg_path = dir.join("config.json");
    let text = std::fs::read_to_string(&cfg_path)
        .map_err(|e| DataError::io(format!("reading {}", cfg_path.display()), e))?;
    let meta: CheckpointMeta = serde_json::from_str(&text)
        .map_err(|e| DataError::bad(Location::file(&cfg_path), e.to_string()))?;
    let dims = ds.feature_dims(&meta.obs_keys)?;
    if dims != meta.shapes.obs_dims {
        return Err(bad(
            ds,
            &meta.obs_keys.join(","),
            format!(
                "{dims} observation dims, the checkpoint in {} expects {}",
                dir.display(),
                meta.shapes.obs_dims
            ),
        ));
    }
    let mut vs = nn::VarStore::new(device);
    let model = Model::new(
        &vs.root(),
        &meta.config,
        meta.cond_dims(),
        meta.shapes.action_dims,
    )
    .map_err(|e| DataError::bad(Location::file(&cfg_path), e))?;
    vs.load(dir.join("model.safetensors"))
        .map_err(|e| DataError::runtime(format!("loading {}", dir.display()), e))?;
    let w = windows(ds, &meta, None, None)?;
    let mut rng = crate::rng::seeded(seed);
    let mut sums = vec![0f64; ds.episodes.len()];
    let mut counts = vec![0usize; ds.episodes.len()];
    let all: Vec<usize> = (0..w.index.len()).collect();
    tch::no_grad(|| {
        for _ in 0..draws.max(1) {
            for picks in all.chunks(1024) {
                let (b, _) = batch(&w, picks, &meta, device, None);
                let l = Vec::<f32>::try_from(
                    model
                        .per_sample_loss(&b, &mut rng, false)
                        .to_device(Device::Cpu),
                )
                .unwrap_or_default();
                for (&p, v) in picks.iter().zip(l) {
                    let e = w.index[p].0;
                    sums[e] += v as f64;
                    counts[e] += 1;
                }
            }
        }
    });
    Ok(sums
        .iter()
        .zip(&counts)
        .map(|(s, &c)| if c == 0 { f64::NAN } else { s / c as f64 })
        .collect())
}
