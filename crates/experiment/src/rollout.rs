//! Rolling out checkpoints in simulation: labelled rollout datasets and
//! success rates with confidence intervals.

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use demo_score_data::Dataset;
use demo_score_sim::runner::{self, EpisodePlan, Played};
use serde::{Deserialize, Serialize};

use demo_score_policy::{Actor, BatchActor, Frame, Loaded};
use demo_score_sim::camera::{CameraSpec, ObservationCamera};

/// A policy checkpoint as a simulator policy: feeds it the env's observation
/// features named by the checkpoint's `obs_keys`, in that order.
pub struct SimActor {
    /// The loaded checkpoint, acting.
    pub actor: Actor,
    /// Index into the env's observation features, per policy input key.
    pub features: Vec<usize>,
    /// What the policy sees, rendered from each observation (a policy that sees a camera).
    pub camera: Option<ThreadCamera>,
}

/// An [`ObservationCamera`] made on the thread that first renders with it:
/// its EGL context belongs to that thread, and a `Policy` must be `Send`.
/// Used from another thread it makes a new one there (leaking the old one
/// rather than destroying a context from a thread that does not own it).
pub struct ThreadCamera {
    spec: CameraSpec,
    task: String,
    made: Option<(std::thread::ThreadId, ObservationCamera)>,
}

// SAFETY: the renderer inside is only touched on the thread that made it
// (`ThreadCamera::camera` checks the thread first); elsewhere the value is
// only moved, never used.
unsafe impl Send for ThreadCamera {}

impl ThreadCamera {
    /// What `meta`'s policy sees on `task`, made when first used; `None`
    /// for a low-dim policy.
    pub fn new(meta: &demo_score_policy::CheckpointMeta, task: &str) -> Option<ThreadCamera> {
        Some(ThreadCamera {
            spec: camera_spec(meta.config.vision()?),
            task: task.to_string(),
            made: None,
        })
    }

    fn camera(&mut self) -> Option<&mut ObservationCamera> {
        let here = std::thread::current().id();
        if self.made.as_ref().is_some_and(|(t, _)| *t != here) {
            std::mem::forget(self.made.take());
        }
        if self.made.is_none() {
            let camera = ObservationCamera::new(&self.task, &self.spec).ok()?;
            self.made = Some((here, camera));
        }
        self.made.as_mut().map(|(_, c)| c)
    }
}

impl Drop for ThreadCamera {
    fn drop(&mut self) {
        if self
            .made
            .as_ref()
            .is_some_and(|(t, _)| *t != std::thread::current().id())
        {
            std::mem::forget(self.made.take());
        }
    }
}

impl SimActor {
    /// Match the checkpoint's observation keys to the task's features (and,
    /// for a policy that sees a camera, render it from the task's scene).
    pub fn new(actor: Actor, spec: &demo_score_sim::EnvSpec) -> Result<SimActor, String> {
        let features = feature_indices(&actor.meta().obs_keys, spec)?;
        drop(policy_camera(actor.meta(), spec.name)?);
        let camera = ThreadCamera::new(actor.meta(), spec.name);
        Ok(SimActor {
            actor,
            features,
            camera,
        })
    }
}

static FRAMES_RENDERED: AtomicU64 = AtomicU64::new(0);
static RENDER_NANOS: AtomicU64 = AtomicU64::new(0);

/// Frames rendered in this process for policies that see a camera, and the
/// seconds their rendering took, summed over workers.
pub fn camera_frames_rendered() -> (u64, f64) {
    (
        FRAMES_RENDERED.load(Ordering::Relaxed),
        RENDER_NANOS.load(Ordering::Relaxed) as f64 * 1e-9,
    )
}

/// The rate of the frames rendered since `before` (a
/// [`camera_frames_rendered`] reading), per worker, as a log line; `None`
/// when none were.
pub fn rendering_note(before: (u64, f64)) -> Option<String> {
    let (frames, secs) = camera_frames_rendered();
    let (n, s) = (frames - before.0, secs - before.1);
    (n > 0).then(|| {
        format!(
            "  rendered {n} camera frames for the policy: {:.1} images/s per worker ({:.1} ms each)",
            n as f64 / s.max(1e-9),
            1000.0 * s / n as f64
        )
    })
}

fn render_timed<'a>(
    camera: &'a mut ObservationCamera,
    obs: &demo_score_sim::Observation,
) -> &'a [u8] {
    let t = std::time::Instant::now();
    let frame = camera.render(obs);
    FRAMES_RENDERED.fetch_add(1, Ordering::Relaxed);
    RENDER_NANOS.fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
    frame
}

/// What a vision config sees: its camera at its image size, shadows off
/// (three times faster on a CPU), for training frames and rollouts alike.
fn camera_spec(v: &demo_score_policy::VisionConfig) -> CameraSpec {
    CameraSpec {
        names: vec![v.camera.clone()],
        height: v.image_size[0],
        width: v.image_size[1],
        shadows: false,
    }
}

/// The renderer of what a checkpoint sees on `task`, at its config's image
/// size, shadows off (three times faster on a CPU; training frames are
/// rendered the same way: `training_frames`), or `None` for a low-dim policy.
pub fn policy_camera(
    meta: &demo_score_policy::CheckpointMeta,
    task: &str,
) -> Result<Option<ObservationCamera>, String> {
    let Some(v) = meta.config.vision() else {
        return Ok(None);
    };
    ObservationCamera::new(task, &camera_spec(v))
        .map(Some)
        .map_err(|e| e.to_string())
}

/// A task's own rendering of a training set's camera frames, as
/// [`policy_camera`] renders rollouts (the same size, shadows off), on every
/// core up front: what a policy that sees a camera trains on when the demos
/// store no images, kept in `cache` for the next training of the same
/// episodes. `None` for a low-dim policy.
pub fn training_frames(
    config: &demo_score_policy::PolicyConfig,
    task: &str,
    ds: &Dataset,
    cache: Option<&Path>,
) -> Result<Option<demo_score_sim::camera::PrerenderedFrames>, String> {
    let Some(v) = config.vision() else {
        return Ok(None);
    };
    if task != demo_score_sim::aloha::NAME {
        return Err(format!(
            "the policy sees camera {:?}, and task {task} renders no camera images (ALOHA insertion does)",
            v.camera
        ));
    }
    demo_score_sim::camera::PrerenderedFrames::render_cached(&camera_spec(v), &ds.episodes, cache)
        .map(Some)
        .map_err(|e| e.to_string())
}

fn feature_indices(keys: &[String], spec: &demo_score_sim::EnvSpec) -> Result<Vec<usize>, String> {
    keys.iter()
        .map(|k| {
            spec.observation
                .iter()
                .position(|(name, _)| name == k)
                .ok_or_else(|| {
                    format!(
                        "the policy reads {k:?}, which task {} does not observe (it has {:?})",
                        spec.name,
                        spec.observation.iter().map(|o| o.0).collect::<Vec<_>>()
                    )
                })
        })
        .collect()
}

impl demo_score_sim::Policy for SimActor {
    fn reset(&mut self, seed: u64) {
        self.actor.reset(seed);
    }
    fn act(&mut self, obs: &demo_score_sim::Observation, action: &mut [f32]) {
        let flat: Vec<f32> = self
            .features
            .iter()
            .flat_map(|&i| obs.0[i].iter().copied())
            .collect();
        match self.camera.as_mut().and_then(|c| c.camera()) {
            Some(camera) => {
                let (height, width) = camera.frame_shape();
                let pixels = render_timed(camera, obs);
                let frame = Frame {
                    pixels,
                    height,
                    width,
                };
                self.actor.act_seeing(&flat, Some(frame), action);
            }
            None => self.actor.act(&flat, action),
        }
    }
}

/// A checkpoint acting in a batch of episodes at once (one network call per
/// step for every episode that needs a chunk).
pub struct BatchSimActor {
    /// The loaded checkpoint, acting for every slot.
    pub actor: BatchActor,
    /// Index into the env's observation features, per policy input key.
    pub features: Vec<usize>,
    /// What the policy sees, rendered from each slot's observation in turn.
    pub camera: Option<ObservationCamera>,
}

impl runner::BatchPolicy for BatchSimActor {
    fn reset(&mut self, slot: usize, seed: u64) {
        self.actor.reset(slot, seed);
    }
    fn act(
        &mut self,
        active: &[usize],
        observations: &[&demo_score_sim::Observation],
        actions: &mut [Vec<f32>],
    ) {
        let flat: Vec<Vec<f32>> = observations
            .iter()
            .map(|obs| {
                self.features
                    .iter()
                    .flat_map(|&i| obs.0[i].iter().copied())
                    .collect()
            })
            .collect();
        let Some(camera) = self.camera.as_mut() else {
            self.actor.act(active, &flat, actions);
            return;
        };
        let (height, width) = camera.frame_shape();
        let rendered: Vec<Vec<u8>> = observations
            .iter()
            .map(|obs| render_timed(camera, obs).to_vec())
            .collect();
        let frames: Vec<Frame> = rendered
            .iter()
            .map(|pixels| Frame {
                pixels,
                height,
                width,
            })
            .collect();
        self.actor.act_seeing(active, &flat, &frames, actions);
    }
}

/// Episodes per batch: the episodes shared evenly over the cores, at most this many.
pub const MAX_BATCH: usize = 64;

/// Roll out the checkpoint in `dir` on `task` for `episodes` episodes with
/// seeds `seed..seed+episodes`, in parallel (one LibTorch thread per worker),
/// each worker stepping a batch of episodes with one network call per step.
/// An episode whose env worker crashed, hung or leaked is played again (up
/// to the env's retries) and else lost: [`Played::incidents`] says which.
pub fn rollouts(
    dir: &Path,
    task: &str,
    episodes: usize,
    seed: u64,
    checkpoint_label: &str,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Played, String> {
    rollouts_with(
        dir,
        task,
        episodes,
        seed,
        checkpoint_label,
        Inference::Batched,
        progress,
    )
}

/// How [`rollouts_with`] calls the policy.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inference {
    /// Each worker steps a batch of episodes: one network call per step.
    Batched,
    /// One episode at a time per worker, one call per episode and step (the
    /// reference `perf eval` measures batching against).
    OneAtATime,
}

/// [`rollouts`], with the policy called as `inference` says.
pub fn rollouts_with(
    dir: &Path,
    task: &str,
    episodes: usize,
    seed: u64,
    checkpoint_label: &str,
    inference: Inference,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Played, String> {
    let env = demo_score_sim::try_make_env(task)?;
    let spec = env.spec();
    let probe = Loaded::load(dir).map_err(|e| e.to_string())?;
    let idx = feature_indices(&probe.meta.obs_keys, &spec)
        .map_err(|e| format!("{}: {e}", dir.display()))?;
    let dims: usize = idx.iter().map(|&i| spec.observation[i].1).sum();
    if probe.meta.shapes.obs_dims != dims || probe.meta.shapes.action_dims != spec.action_dims {
        return Err(format!(
            "{}: the policy's observation/action sizes {:?} do not match task {task}",
            dir.display(),
            probe.meta.shapes
        ));
    }
    // A policy that sees a camera: fail here, once, if the task cannot render it.
    drop(policy_camera(&probe.meta, task).map_err(|e| format!("{}: {e}", dir.display()))?);
    tch::set_num_threads(1);
    let plans: Vec<EpisodePlan> = (0..episodes)
        .map(|i| EpisodePlan {
            seed: seed + i as u64,
            strategy: None,
        })
        .collect();
    if inference == Inference::OneAtATime {
        let make = |p: &EpisodePlan| -> (
            Box<dyn demo_score_sim::Env>,
            Box<dyn demo_score_sim::Policy>,
        ) {
            let policy = Loaded::load(dir).expect("loaded once above");
            let camera = ThreadCamera::new(&policy.meta, task);
            (
                demo_score_sim::try_make_env(task).unwrap_or_else(|e| {
                    Box::new(demo_score_sim::python_env::FailedEnv::new(spec.clone(), e))
                }),
                Box::new(SimActor {
                    actor: Actor::new(policy, p.seed),
                    features: idx.clone(),
                    camera,
                }),
            )
        };
        let mut played = runner::run(runner::features(&spec), spec.fps, &plans, &make, progress)?;
        label(&mut played.dataset, task, checkpoint_label);
        return Ok(played);
    }
    let workers = runner::workers().max(1);
    let batch = episodes.div_ceil(workers).clamp(1, MAX_BATCH);
    let make_env = |_: &EpisodePlan| -> Box<dyn demo_score_sim::Env> {
        demo_score_sim::try_make_env(task).unwrap_or_else(|e| {
            Box::new(demo_score_sim::python_env::FailedEnv::new(spec.clone(), e))
        })
    };
    let make_policy = |group: &[EpisodePlan]| -> Result<Box<dyn runner::BatchPolicy>, String> {
        // Each worker its own copy (loaded above once already, so a failure
        // here is the checkpoint changing underfoot: every episode says so).
        let policy = Loaded::load(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        // Each worker its own renderer (an EGL context per thread).
        let camera = policy_camera(&policy.meta, task)?;
        let salts: Vec<u64> = group.iter().map(|p| p.seed).collect();
        Ok(Box::new(BatchSimActor {
            actor: BatchActor::new(policy, &salts),
            features: idx.clone(),
            camera,
        }))
    };
    let mut played = runner::run_batched(
        runner::features(&spec),
        spec.fps,
        &plans,
        batch,
        &make_env,
        &make_policy,
        progress,
    )?;
    label(&mut played.dataset, task, checkpoint_label);
    Ok(played)
}

fn label(ds: &mut Dataset, task: &str, checkpoint_label: &str) {
    for ep in &mut ds.episodes {
        ep.checkpoint = Some(checkpoint_label.to_string());
        ep.task = Some(task.to_string());
    }
}

/// A success rate with its 90% Wilson score interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SuccessRate {
    /// Successful episodes.
    pub successes: usize,
    /// Episodes run.
    pub episodes: usize,
    /// successes / episodes.
    pub rate: f64,
    /// Lower end of the 90% Wilson score interval.
    pub ci90_low: f64,
    /// Upper end of the 90% Wilson score interval.
    pub ci90_high: f64,
}

/// Wilson score interval at 90% (z = 1.6449): well behaved at 0 and 1 and for
/// small counts, unlike the normal approximation.
pub fn wilson90(successes: usize, episodes: usize) -> SuccessRate {
    let n = episodes.max(1) as f64;
    let p = successes as f64 / n;
    let z = 1.644_853_6_f64;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt() / denom;
    SuccessRate {
        successes,
        episodes,
        rate: p,
        ci90_low: (centre - half).max(0.0),
        ci90_high: (centre + half).min(1.0),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wilson_interval_matches_known_values() {
        // 8/10 at 90%: [0.541, 0.931] (standard tables).
        let r = wilson90(8, 10);
        assert!(
            (r.ci90_low - 0.541).abs() < 2e-3 && (r.ci90_high - 0.931).abs() < 2e-3,
            "{r:?}"
        );
        let r = wilson90(0, 20);
        assert_eq!(r.ci90_low, 0.0);
        assert!(r.ci90_high > 0.0 && r.ci90_high < 0.15);
    }
}
