//! Offscreen camera images of the MuJoCo tasks, for image policies (ACT,
//! LeRobot's): MuJoCo's own renderer in a headless EGL context (Mesa's
//! llvmpipe on a machine without a GPU), through `mujoco-rs`.
//!
//! Images are rendered from a recorded episode rather than while it plays:
//! ALOHA insertion's observation (`observation.state`, 14 joints with
//! normalised grippers, and `observation.environment_state`, the peg and
//! socket poses) determines everything the cameras see, so [`AlohaFrames`]
//! sets those positions, runs MuJoCo's kinematics and renders. That keeps one
//! episode's frames in memory at a time (a 400-frame 480×640 episode is 368
//! MB per camera) while the writer streams them to disk, and it needs nothing
//! but an episode's observations, whoever collected it (`demo-score cameras`
//! renders datasets already on disk). The only approximation: the
//! second finger of each gripper is placed as the mirror of the first (the
//! observation records one), as the gripper's own ctrl mapping drives them.

use crate::SimError;
use std::sync::Arc;

use demo_score_data::{keys, Episode, Format, FrameSource};
use mujoco_rs::prelude::*;
use mujoco_rs::renderer::MjRenderer;
use mujoco_rs::wrappers::mj_model::MjtObj;

use crate::aloha;

/// Which cameras to render, and at what size.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraSpec {
    /// The scene's camera names (ALOHA insertion: `top`, `angle`,
    /// `front_close`, `left_pillar`, `right_pillar`, `left_wrist`, `right_wrist`).
    pub names: Vec<String>,
    /// Image height in pixels.
    pub height: usize,
    /// Image width in pixels.
    pub width: usize,
    /// Draw the lights' shadow maps (MuJoCo's default). Without them a
    /// frame renders about 3× faster on a CPU (llvmpipe), and images differ
    /// by about one intensity level on average.
    pub shadows: bool,
}

impl CameraSpec {
    /// Parse `--cameras top,angle` and `--image-size 480x640` (height × width).
    pub fn parse(cameras: &str, size: &str) -> Result<CameraSpec, SimError> {
        let names: Vec<String> = cameras
            .split(',')
            .map(|c| c.trim().to_string())
            .filter(|c| !c.is_empty())
            .collect();
        if names.is_empty() {
            return Err(SimError::bad(
                "--cameras: name at least one camera, e.g. top",
            ));
        }
        let bad = || {
            SimError::bad(format!(
                "--image-size: expected HEIGHTxWIDTH, e.g. 480x640, got {size:?}"
            ))
        };
        let (h, w) = size.split_once('x').ok_or_else(bad)?;
        let height: usize = h.trim().parse().map_err(|_| bad())?;
        let width: usize = w.trim().parse().map_err(|_| bad())?;
        if height == 0 || width == 0 {
            return Err(bad());
        }
        Ok(CameraSpec {
            names,
            height,
            width,
            shadows: true,
        })
    }
}

/// A headless renderer of a model's named fixed cameras.
pub struct Cameras {
    renderer: MjRenderer<Arc<MjModel>>,
    ids: Vec<u32>,
    spec: CameraSpec,
}

impl Cameras {
    /// An EGL context and MuJoCo's offscreen buffer for `spec`'s cameras.
    /// Fails with the reason when the scene lacks a camera, the size exceeds
    /// the model's offscreen buffer, or there is no EGL (install Mesa's
    /// `libegl1` and `libegl-mesa0`).
    pub fn new(model: Arc<MjModel>, spec: &CameraSpec) -> Result<Cameras, SimError> {
        let mut ids = Vec::new();
        for name in &spec.names {
            let id = model.name_to_id(MjtObj::mjOBJ_CAMERA, name);
            if id < 0 {
                let known: Vec<String> = (0..model.ffi().ncam)
                    .filter_map(|i| model.id_to_name(MjtObj::mjOBJ_CAMERA, i).map(String::from))
                    .collect();
                return Err(SimError::bad(format!(
                    "--cameras: the scene has no camera {name:?}; it has: {}",
                    known.join(", ")
                )));
            }
            ids.push(id as u32);
        }
        let global = &model.ffi().vis.global;
        let (max_h, max_w) = (global.offheight as usize, global.offwidth as usize);
        if spec.height > max_h || spec.width > max_w {
            return Err(SimError::bad(format!(
                "--image-size {}x{}: larger than the scene's offscreen buffer, {max_h}x{max_w}",
                spec.height, spec.width
            )));
        }
        let renderer = MjRenderer::builder()
            .height(spec.height as u32)
            .width(spec.width as u32)
            .build(model)
            .map_err(|e| SimError::runtime(format!("offscreen rendering needs EGL (Mesa's libegl1 and libegl-mesa0 on a machine without a GPU): {e}")))?;
        Ok(Cameras {
            renderer,
            ids,
            spec: spec.clone(),
        })
    }

    /// What it renders.
    pub fn spec(&self) -> &CameraSpec {
        &self.spec
    }

    /// Render `data`'s current state from every camera, appending one
    /// height × width × 3 RGB frame (rows top to bottom) to `out[camera]`.
    pub fn render(&mut self, data: &mut MjData<Arc<MjModel>>, out: &mut [Vec<u8>]) {
        let row = self.spec.width * 3;
        for (k, &id) in self.ids.iter().enumerate() {
            self.renderer.set_camera(MjvCamera::new_fixed(id));
            self.renderer.sync(data);
            let Some(rgb) = self.renderer.rgb_flat() else {
                continue;
            };
            // OpenGL reads rows bottom to top; images are stored top to bottom.
            for r in rgb.chunks_exact(row).rev() {
                out[k].extend_from_slice(r);
            }
        }
    }
}

/// Renders recorded ALOHA-insertion episodes (see the module docs).
pub struct AlohaFrames {
    cameras: Cameras,
    data: MjData<Arc<MjModel>>,
}

impl AlohaFrames {
    /// A renderer of ALOHA insertion's scene.
    pub fn new(spec: &CameraSpec) -> Result<AlohaFrames, SimError> {
        let model = if spec.shadows {
            aloha::model()?
        } else {
            // Its own copy with every light's castshadow off: MuJoCo then draws
            // no shadow map (the same images as the renderer's shadow flag off).
            let mut m = aloha::load_model()?;
            // SAFETY: `light_castshadow` holds `nlight` bytes owned by the model,
            // which no other reference sees yet.
            unsafe {
                let raw = m.ffi_mut();
                for i in 0..raw.nlight as usize {
                    *raw.light_castshadow.add(i) = 0;
                }
            }
            Arc::new(m)
        };
        Ok(AlohaFrames {
            cameras: Cameras::new(model.clone(), spec)?,
            data: MjData::new(model),
        })
    }
}

/// Every frame of a dataset's episodes, rendered up front on all cores (one
/// [`AlohaFrames`] per worker: a frame costs about 17 ms on llvmpipe at any
/// size, so 250 demos of 400 frames take 28 min on one core) and served as a
/// [`FrameSource`]. Episodes are matched by their observations (the joints
/// and the peg and socket poses, bit for bit) and length, so a training set
/// that mixes demos and rollouts finds each one's frames.
pub struct PrerenderedFrames {
    spec: CameraSpec,
    frames: std::collections::HashMap<u64, Vec<Vec<u8>>>,
}

/// An episode's key and its frames per camera.
type KeyedFrames = (u64, Vec<Vec<u8>>);

fn episode_key(ep: &Episode) -> Result<u64, String> {
    use std::hash::{Hash, Hasher};
    let (state, env_state) = observation_arrays(ep)?;
    let mut h = std::collections::hash_map::DefaultHasher::new();
    ep.len.hash(&mut h);
    for v in state.iter().chain(env_state) {
        v.to_bits().hash(&mut h);
    }
    Ok(h.finish())
}

impl PrerenderedFrames {
    /// Render `episodes` from `spec`'s cameras, in parallel.
    pub fn render(spec: &CameraSpec, episodes: &[Episode]) -> Result<PrerenderedFrames, SimError> {
        PrerenderedFrames::render_cached(spec, episodes, None)
    }

    /// [`PrerenderedFrames::render`], keeping each episode's frames in
    /// `cache` (one raw file per episode and camera, under a folder named by
    /// the size and shadows) and reading them back there instead of
    /// rendering again: the trainings of one run share their demos' frames.
    pub fn render_cached(
        spec: &CameraSpec,
        episodes: &[Episode],
        cache: Option<&std::path::Path>,
    ) -> Result<PrerenderedFrames, SimError> {
        use rayon::prelude::*;
        let folder = cache.map(|c| {
            c.join(format!(
                "{}x{}{}",
                spec.height,
                spec.width,
                if spec.shadows { "" } else { "-noshadows" }
            ))
        });
        let frame = spec.height * spec.width * 3;
        let file = |key: u64, camera: &str| {
            folder
                .as_ref()
                .map(|f| f.join(format!("{key:016x}-{camera}.rgb")))
        };
        let mut map = std::collections::HashMap::new();
        let mut missing = Vec::new();
        for ep in episodes {
            let key = episode_key(ep).map_err(SimError::bad)?;
            if map.contains_key(&key) {
                continue;
            }
            let cached: Option<Vec<Vec<u8>>> = spec
                .names
                .iter()
                .map(|c| {
                    let bytes = std::fs::read(file(key, c)?).ok()?;
                    (bytes.len() == ep.len * frame).then_some(bytes)
                })
                .collect();
            match cached {
                Some(frames) => {
                    map.insert(key, frames);
                }
                None => missing.push((key, ep)),
            }
        }
        if missing.is_empty() {
            return Ok(PrerenderedFrames {
                spec: spec.clone(),
                frames: map,
            });
        }
        // Fail once, on this thread, if the renderer cannot start.
        drop(AlohaFrames::new(spec)?);
        let workers = rayon::current_num_threads().max(1);
        let per = missing.len().div_ceil(workers).max(1);
        let parts: Vec<Result<Vec<KeyedFrames>, SimError>> = missing
            .par_chunks(per)
            .map(|chunk| {
                let mut frames = AlohaFrames::new(spec)?;
                chunk
                    .iter()
                    .map(|&(key, ep)| {
                        let mut out = vec![Vec::new(); spec.names.len()];
                        frames.render(ep, &mut out).map_err(SimError::bad)?;
                        Ok((key, out))
                    })
                    .collect()
            })
            .collect();
        if let Some(f) = &folder {
            std::fs::create_dir_all(f)
                .map_err(|e| SimError::runtime(format!("creating {}: {e}", f.display())))?;
        }
        for part in parts {
            for (key, frames) in part? {
                for (camera, bytes) in spec.names.iter().zip(&frames) {
                    if let Some(path) = file(key, camera) {
                        // Whole or not at all: a killed run leaves no short file.
                        let tmp = path.with_extension("rgb.tmp");
                        std::fs::write(&tmp, bytes)
                            .and_then(|_| std::fs::rename(&tmp, &path))
                            .map_err(|e| {
                                SimError::runtime(format!("writing {}: {e}", path.display()))
                            })?;
                    }
                }
                map.insert(key, frames);
            }
        }
        Ok(PrerenderedFrames {
            spec: spec.clone(),
            frames: map,
        })
    }
}

impl FrameSource for PrerenderedFrames {
    fn cameras(&self) -> Vec<String> {
        self.spec.names.clone()
    }

    fn frame_shape(&self) -> (usize, usize) {
        (self.spec.height, self.spec.width)
    }

    fn render(&mut self, ep: &Episode, out: &mut [Vec<u8>]) -> Result<(), String> {
        let key = episode_key(ep)?;
        let frames = self
            .frames
            .get(&key)
            .ok_or("an episode that was not rendered up front")?;
        for (o, f) in out.iter_mut().zip(frames) {
            o.clear();
            o.extend_from_slice(f);
        }
        Ok(())
    }
}

/// What one camera sees of a task's live observations, for the rollouts and
/// evaluations of a policy that sees it: each step's frame is rendered from
/// the observation the policy receives (for ALOHA insertion the joint state
/// and the peg and socket poses, posed as [`AlohaFrames`] poses a recorded
/// frame), so training on rendered demos and acting see the same images.
pub struct ObservationCamera {
    frames: AlohaFrames,
    state: usize,
    env_state: usize,
    out: Vec<Vec<u8>>,
}

impl ObservationCamera {
    /// `camera` of `task` at `spec`'s size (its first camera; shadows as it
    /// says). Only ALOHA insertion has a scene to render.
    pub fn new(task: &str, spec: &CameraSpec) -> Result<ObservationCamera, SimError> {
        if task != aloha::NAME {
            return Err(SimError::bad(format!(
                "task {task} renders no camera images (ALOHA insertion does); a policy that sees a camera rolls out on it"
            )));
        }
        let task_spec = aloha::spec();
        let index = |key: &str| {
            task_spec
                .observation
                .iter()
                .position(|(k, _)| *k == key)
                .unwrap_or(0)
        };
        let one = CameraSpec {
            names: spec.names.iter().take(1).cloned().collect(),
            ..spec.clone()
        };
        Ok(ObservationCamera {
            frames: AlohaFrames::new(&one)?,
            state: index(keys::STATE),
            env_state: index(keys::ENVIRONMENT_STATE),
            out: vec![Vec::new()],
        })
    }

    /// The frame of `obs` (height × width × 3 RGB bytes, rows top to bottom).
    pub fn render(&mut self, obs: &crate::Observation) -> &[u8] {
        self.out[0].clear();
        if let (Some(state), Some(env_state)) = (obs.0.get(self.state), obs.0.get(self.env_state)) {
            if state.len() >= 14 && env_state.len() >= 14 {
                pose(&mut self.frames.data, state, env_state);
                self.frames
                    .cameras
                    .render(&mut self.frames.data, &mut self.out);
            }
        }
        &self.out[0]
    }

    /// (height, width) of its frames.
    pub fn frame_shape(&self) -> (usize, usize) {
        self.frames.frame_shape()
    }
}

/// Place ALOHA insertion's scene as one observation frame records it: the
/// 14 joints (grippers normalised, the second finger mirroring the first)
/// and the peg's and socket's poses, then run MuJoCo's kinematics.
pub(crate) fn pose(data: &mut MjData<Arc<MjModel>>, state: &[f32], env_state: &[f32]) {
    let span = aloha::GRIPPER_OPEN - aloha::GRIPPER_CLOSE;
    let qpos = data.qpos_mut();
    for (side, q) in [(0usize, 0usize), (7, 8)] {
        for j in 0..6 {
            qpos[q + j] = state[side + j] as f64;
        }
        let finger = aloha::GRIPPER_CLOSE + state[side + 6] as f64 * span;
        qpos[q + 6] = finger;
        qpos[q + 7] = -finger;
    }
    for (dst, &v) in qpos[16..30].iter_mut().zip(env_state) {
        *dst = v as f64;
    }
    data.forward();
}

/// An episode's joint state and peg and socket poses (14 values a frame
/// each), under the data model's keys or their ALOHA or robomimic names.
pub(crate) fn observation_arrays(ep: &Episode) -> Result<(&[f32], &[f32]), String> {
    let need = |key: &str, dims: usize| -> Result<&[f32], String> {
        let found = ep
            .feature(key)
            .or_else(|| ep.feature(&keys::from_lerobot(key, Format::Aloha)))
            .or_else(|| ep.feature(&keys::from_lerobot(key, Format::Robomimic)));
        match found {
            Some(v) if v.len() == ep.len * dims => Ok(v),
            Some(v) => Err(format!(
                "field '{key}': {} values, expected {} frames × {dims}",
                v.len(),
                ep.len
            )),
            None => Err(format!(
                "field '{key}': missing; posing ALOHA insertion needs the joint state and the peg and socket poses"
            )),
        }
    };
    Ok((need(keys::STATE, 14)?, need(keys::ENVIRONMENT_STATE, 14)?))
}

impl FrameSource for AlohaFrames {
    fn cameras(&self) -> Vec<String> {
        self.cameras.spec.names.clone()
    }

    fn frame_shape(&self) -> (usize, usize) {
        (self.cameras.spec.height, self.cameras.spec.width)
    }

    fn render(&mut self, ep: &Episode, out: &mut [Vec<u8>]) -> Result<(), String> {
        let (state, env_state) = observation_arrays(ep)?;
        for o in out.iter_mut() {
            o.clear();
            o.reserve(ep.len * self.cameras.spec.height * self.cameras.spec.width * 3);
        }
        for t in 0..ep.len {
            pose(
                &mut self.data,
                &state[t * 14..(t + 1) * 14],
                &env_state[t * 14..(t + 1) * 14],
            );
            self.cameras.render(&mut self.data, out);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Env;

    /// The renderer, or `None` (the test skips) where this machine has no
    /// EGL and DEMO_SCORE_REQUIRE_EGL is unset.
    fn frames_or_skip(spec: &CameraSpec) -> Option<AlohaFrames> {
        match AlohaFrames::new(spec) {
            Ok(f) => Some(f),
            Err(e) if e.to_string().contains("needs EGL") => {
                assert!(std::env::var_os("DEMO_SCORE_REQUIRE_EGL").is_none(), "{e}");
                eprintln!("skipped: {e}");
                None
            }
            Err(e) => panic!("{e}"),
        }
    }

    /// A one-frame episode of what the renderer reads from an observation.
    fn one_frame(obs: &crate::Observation) -> Episode {
        Episode {
            len: 1,
            features: [
                (keys::STATE.to_string(), obs.0[0].clone()),
                (keys::ENVIRONMENT_STATE.to_string(), obs.0[2].clone()),
            ]
            .into(),
            ..Default::default()
        }
    }

    /// Posing the scene from the observation (one finger recorded, the other
    /// mirrored) renders what the simulation itself shows: a scripted
    /// episode's true state and its recorded observation give images that
    /// differ by under one intensity level on average. Skipped without EGL
    /// unless DEMO_SCORE_REQUIRE_EGL is set.
    #[test]
    fn images_posed_from_the_observation_match_the_simulated_state() {
        let spec = CameraSpec::parse("top,left_wrist", "48x64").unwrap();
        let Some(mut frames) = frames_or_skip(&spec) else {
            return;
        };
        let mut env = aloha::AlohaInsertion::new().unwrap();
        let mut script = crate::make_script(aloha::NAME, "peg-center", 0.0).unwrap();
        let mut truth = Cameras::new(aloha::model().unwrap(), &spec).unwrap();
        let mut obs = env.reset(5);
        script.reset(5);
        let mut action = vec![0f32; 14];
        let (mut worst, mut rendered) = (0f64, 0);
        for t in 0..300 {
            if t % 60 == 0 {
                let mut want = vec![Vec::new(); 2];
                truth.render(env.data_mut(), &mut want);
                let ep = one_frame(&obs);
                let mut got = vec![Vec::new(); 2];
                frames.render(&ep, &mut got).unwrap();
                for (w, g) in want.iter().zip(&got) {
                    assert_eq!(w.len(), 48 * 64 * 3);
                    let mean = w
                        .iter()
                        .zip(g)
                        .map(|(a, b)| (*a as f64 - *b as f64).abs())
                        .sum::<f64>()
                        / w.len() as f64;
                    worst = worst.max(mean);
                }
                rendered += 1;
            }
            script.act(&obs, &mut action);
            obs = env.step(&action).observation;
        }
        eprintln!("largest mean absolute difference over {rendered} frames: {worst:.4}");
        assert_eq!(rendered, 5);
        assert!(worst < 1.0, "mean absolute difference {worst}");
    }

    /// Rollouts see what training saw: the camera of a live observation is
    /// the recorded frame's rendering of that observation, byte for byte.
    #[test]
    fn the_observation_camera_renders_what_a_recorded_frame_does() {
        let spec = CameraSpec {
            shadows: false,
            ..CameraSpec::parse("top", "48x64").unwrap()
        };
        let Some(mut frames) = frames_or_skip(&spec) else {
            return;
        };
        let mut camera = ObservationCamera::new(aloha::NAME, &spec).unwrap();
        assert_eq!(camera.frame_shape(), (48, 64));
        let mut env = aloha::AlohaInsertion::new().unwrap();
        let obs = env.reset(3);
        let live = camera.render(&obs).to_vec();
        assert_eq!(live.len(), 48 * 64 * 3);
        let mut recorded = vec![Vec::new()];
        frames.render(&one_frame(&obs), &mut recorded).unwrap();
        assert_eq!(recorded[0], live);
        let other = env.reset(4);
        assert_ne!(camera.render(&other), live.as_slice(), "another pose");
        let err = ObservationCamera::new("gap-reach", &spec).err().unwrap();
        assert!(err.to_string().contains("gap-reach"), "{err}");
    }

    /// Rendered up front in parallel, each episode's frames are the ones
    /// the one-thread renderer gives, found by the episode's observations.
    #[test]
    fn prerendered_frames_equal_the_renderers_own() {
        let spec = CameraSpec {
            shadows: false,
            ..CameraSpec::parse("top", "24x32").unwrap()
        };
        let Some(mut frames) = frames_or_skip(&spec) else {
            return;
        };
        let mut env = aloha::AlohaInsertion::new().unwrap();
        let episodes: Vec<Episode> = (0..3).map(|s| one_frame(&env.reset(s))).collect();
        let mut pre = PrerenderedFrames::render(&spec, &episodes).unwrap();
        for ep in episodes.iter().rev() {
            let (mut want, mut got) = (vec![Vec::new()], vec![Vec::new()]);
            frames.render(ep, &mut want).unwrap();
            pre.render(ep, &mut got).unwrap();
            assert_eq!(want, got);
        }
        let stranger = one_frame(&env.reset(9));
        assert!(pre.render(&stranger, &mut [Vec::new()]).is_err());

        // Cached: the second pass reads the files the first wrote.
        let cache = tempfile::tempdir().unwrap();
        let first = PrerenderedFrames::render_cached(&spec, &episodes, Some(cache.path())).unwrap();
        let folder = cache.path().join("24x32-noshadows");
        assert_eq!(std::fs::read_dir(&folder).unwrap().count(), 3);
        let mut second =
            PrerenderedFrames::render_cached(&spec, &episodes, Some(cache.path())).unwrap();
        let (mut a, mut b) = (vec![Vec::new()], vec![Vec::new()]);
        for ep in &episodes {
            first
                .frames
                .get(&episode_key(ep).unwrap())
                .unwrap()
                .clone_into(&mut a);
            second.render(ep, &mut b).unwrap();
            assert_eq!(a, b);
        }
    }

    /// `--no-shadows` renders the same scene without shadow maps: close to
    /// the shadowed image, not equal to it.
    #[test]
    fn images_without_shadows_differ_only_by_the_shadows() {
        let mut spec = CameraSpec::parse("top", "48x64").unwrap();
        let Some(mut shadowed) = frames_or_skip(&spec) else {
            return;
        };
        spec.shadows = false;
        let mut plain = AlohaFrames::new(&spec).unwrap();
        let mut env = aloha::AlohaInsertion::new().unwrap();
        let obs = env.reset(5);
        let ep = one_frame(&obs);
        let (mut a, mut b) = (vec![Vec::new()], vec![Vec::new()]);
        shadowed.render(&ep, &mut a).unwrap();
        plain.render(&ep, &mut b).unwrap();
        let mean = a[0]
            .iter()
            .zip(&b[0])
            .map(|(x, y)| (*x as f64 - *y as f64).abs())
            .sum::<f64>()
            / a[0].len() as f64;
        eprintln!("mean absolute difference without shadows: {mean:.3}");
        assert!(mean > 0.0 && mean < 5.0, "{mean}");
    }

    #[test]
    fn camera_lists_and_sizes_parse_and_bad_ones_are_refused() {
        let s = CameraSpec::parse("top, angle", "48x64").unwrap();
        assert_eq!(s.names, ["top", "angle"]);
        assert_eq!((s.height, s.width), (48, 64));
        assert!(CameraSpec::parse("", "48x64").is_err());
        assert!(CameraSpec::parse("top", "48")
            .unwrap_err()
            .to_string()
            .contains("HEIGHTxWIDTH"));
        assert!(CameraSpec::parse("top", "0x64").is_err());
    }
}
