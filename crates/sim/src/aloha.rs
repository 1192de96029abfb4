//! ALOHA bimanual peg insertion (gym-aloha's `AlohaInsertion`, joint-space
//! scene) on MuJoCo, through `mujoco-rs` and the PyPI `mujoco` wheel's
//! `libmujoco` (3.3.7, installed project-locally by `make setup`).
//!
//! Faithful to gym-aloha: the scene files come from the gym-aloha wheel (not
//! committed); 50 Hz control, 10 physics steps of 2 ms; 14-d absolute joint
//! actions whose two gripper entries (0 closed … 1 open) map to finger targets
//! ±(0.01844 + g · 0.03956); reset to `START_ARM_POSE` with the peg and socket
//! placed by NumPy's `RandomState(seed)` exactly as `sample_insertion_pose`
//! does; reward 0–4 from the contact pairs; success = the peg touches the pin;
//! 400-step episodes.
//!
//! Observation: `observation.state` = 14-d qpos with normalised grippers,
//! `observation.velocity` = the matching qvel, `observation.environment_state`
//! = peg and socket poses (xyz + wxyz each).

use crate::SimError;
use std::path::PathBuf;
use std::sync::{Arc, OnceLock};

use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_model::MjtObj;

use crate::{Env, EnvSpec, Observation, Step};

/// The task's name.
pub const NAME: &str = "aloha-insertion";
/// Episode length in control steps.
pub const MAX_STEPS: usize = 400;
/// Physics steps (2 ms) per control step.
pub const SUBSTEPS: usize = 10;
/// Control rate.
pub const FPS: f64 = 50.0;

/// PUPPET_GRIPPER_POSITION_CLOSE / OPEN (gym-aloha constants).
pub const GRIPPER_CLOSE: f64 = 0.01844;
/// Open gripper finger position (m).
pub const GRIPPER_OPEN: f64 = 0.05800;
/// Both arms' start pose (gym-aloha's START_ARM_POSE): 6 joints and 2 fingers per arm.
pub const START_ARM_POSE: [f64; 16] = [
    0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 0.02239, -0.02239, 0.0, -0.96, 1.16, 0.0, -0.3, 0.0, 0.02239,
    -0.02239,
];

/// Where gym-aloha's scene files are: `$DEMO_SCORE_ALOHA_ASSETS`, else the
/// project-local wheel install.
pub fn assets_dir() -> PathBuf {
    if let Some(p) = std::env::var_os("DEMO_SCORE_ALOHA_ASSETS") {
        return PathBuf::from(p);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.deps/mujoco-py/gym_aloha/assets")
}

/// The compiled joint-space scene, loaded once per process (mesh processing
/// takes ~0.1–0.3 s) and shared by every environment.
pub fn model() -> Result<Arc<MjModel>, SimError> {
    static MODEL: OnceLock<Result<Arc<MjModel>, SimError>> = OnceLock::new();
    MODEL.get_or_init(|| load_model().map(Arc::new)).clone()
}

/// A fresh compile of the scene, for a caller that changes it (the camera
/// renderer without shadows).
pub fn load_model() -> Result<MjModel, SimError> {
    let path = assets_dir().join("bimanual_viperx_insertion.xml");
    if !path.exists() {
        return Err(SimError::runtime(format!(
            "{}: gym-aloha's scene files are missing; run `make setup` (it installs tools/requirements-mujoco.txt into .deps/mujoco-py) or set DEMO_SCORE_ALOHA_ASSETS",
            path.display()
        )));
    }
    MjModel::from_xml(&path).map_err(|e| SimError::runtime(format!("{}: {e}", path.display())))
}

/// NumPy's legacy `RandomState(seed)`: MT19937 seeded with `init_genrand`,
/// `random_sample()` from two 32-bit outputs (53 bits).
pub struct NumpyRandomState {
    mt: [u32; 624],
    index: usize,
}

impl NumpyRandomState {
    /// Seeded as NumPy's `RandomState(seed)`.
    pub fn new(seed: u32) -> Self {
        let mut mt = [0u32; 624];
        mt[0] = seed;
        for i in 1..624 {
            mt[i] = 1_812_433_253u32
                .wrapping_mul(mt[i - 1] ^ (mt[i - 1] >> 30))
                .wrapping_add(i as u32);
        }
        NumpyRandomState { mt, index: 624 }
    }

    fn next_u32(&mut self) -> u32 {
        if self.index >= 624 {
            for i in 0..624 {
                let y = (self.mt[i] & 0x8000_0000) | (self.mt[(i + 1) % 624] & 0x7fff_ffff);
                let mut v = self.mt[(i + 397) % 624] ^ (y >> 1);
                if y & 1 != 0 {
                    v ^= 0x9908_b0df;
                }
                self.mt[i] = v;
            }
            self.index = 0;
        }
        let mut y = self.mt[self.index];
        self.index += 1;
        y ^= y >> 11;
        y ^= (y << 7) & 0x9d2c_5680;
        y ^= (y << 15) & 0xefc6_0000;
        y ^ (y >> 18)
    }

    /// Uniform in [0, 1) with 53 bits, as `random_sample()`.
    pub fn random_sample(&mut self) -> f64 {
        let a = (self.next_u32() >> 5) as f64;
        let b = (self.next_u32() >> 6) as f64;
        (a * 67_108_864.0 + b) / 9_007_199_254_740_992.0
    }

    /// Uniform in [low, high), as `uniform(low, high)`.
    pub fn uniform(&mut self, low: f64, high: f64) -> f64 {
        low + (high - low) * self.random_sample()
    }
}

/// gym-aloha's `sample_insertion_pose(seed)`: peg then socket, each
/// (x, y, z, 1, 0, 0, 0).
pub fn sample_insertion_pose(seed: u64) -> ([f64; 7], [f64; 7]) {
    let mut r = NumpyRandomState::new(seed as u32);
    let mut pose = |x: (f64, f64)| {
        let px = r.uniform(x.0, x.1);
        let py = r.uniform(0.4, 0.6);
        let pz = r.uniform(0.05, 0.05);
        [px, py, pz, 1.0, 0.0, 0.0, 0.0]
    };
    let peg = pose((0.1, 0.2));
    let socket = pose((-0.2, -0.1));
    (peg, socket)
}

/// Geom ids of the contact pairs the reward reads.
#[derive(Debug, Clone)]
pub(crate) struct Geoms {
    peg: i32,
    pin: i32,
    table: i32,
    sockets: Vec<i32>,
    right_finger: i32,
    left_finger: i32,
}

impl Geoms {
    pub(crate) fn find(model: &MjModel) -> Result<Geoms, SimError> {
        let id = |n: &str| {
            let i = model.name_to_id(MjtObj::mjOBJ_GEOM, n);
            if i < 0 {
                Err(SimError::runtime(format!(
                    "the insertion scene has no geom {n:?}"
                )))
            } else {
                Ok(i)
            }
        };
        Ok(Geoms {
            peg: id("red_peg")?,
            pin: id("pin")?,
            table: id("table")?,
            sockets: (1..=4)
                .map(|k| id(&format!("socket-{k}")))
                .collect::<Result<_, _>>()?,
            right_finger: id("vx300s_right/10_right_gripper_finger")?,
            left_finger: id("vx300s_left/10_left_gripper_finger")?,
        })
    }
}

/// Reward 0–4 from `data`'s contacts (gym-aloha's stages, unordered pairs).
pub(crate) fn reward_of(data: &MjData<Arc<MjModel>>, g: &Geoms) -> f32 {
    let (mut touch_left, mut touch_right, mut peg_table, mut socket_table) =
        (false, false, false, false);
    let (mut peg_socket, mut pin) = (false, false);
    for c in data.contact() {
        let (a, b) = (c.geom[0], c.geom[1]);
        let is = |x: i32, y: i32| (a == x && b == y) || (a == y && b == x);
        let with_socket = |x: i32| g.sockets.iter().any(|&s| is(x, s));
        touch_right |= is(g.peg, g.right_finger);
        touch_left |= with_socket(g.left_finger);
        peg_table |= is(g.peg, g.table);
        socket_table |= with_socket(g.table);
        peg_socket |= with_socket(g.peg);
        pin |= is(g.peg, g.pin);
    }
    let mut reward = 0.0;
    if touch_left && touch_right {
        reward = 1.0;
    }
    if touch_left && touch_right && !peg_table && !socket_table {
        reward = 2.0;
    }
    if peg_socket && !peg_table && !socket_table {
        reward = 3.0;
    }
    if pin {
        reward = 4.0;
    }
    reward
}

/// gym-aloha's bimanual peg insertion on MuJoCo: the [`Env`] of `aloha-insertion`.
pub struct AlohaInsertion {
    data: MjData<Arc<MjModel>>,
    geoms: Geoms,
    steps: usize,
}

impl AlohaInsertion {
    /// Load the scene (from the gym-aloha files `make setup` installs).
    pub fn new() -> Result<AlohaInsertion, SimError> {
        let model = model()?;
        let geoms = Geoms::find(&model)?;
        Ok(AlohaInsertion {
            data: MjData::new(model),
            geoms,
            steps: 0,
        })
    }

    /// Reward 0–4 from the current contacts (gym-aloha's stages, unordered pairs).
    pub fn reward(&self) -> f32 {
        reward_of(&self.data, &self.geoms)
    }

    /// Place the peg and socket and the arms as gym-aloha's reset does.
    pub fn reset_to(&mut self, peg: &[f64; 7], socket: &[f64; 7]) -> Observation {
        self.data.reset();
        {
            let qpos = self.data.qpos_mut();
            qpos[..16].copy_from_slice(&START_ARM_POSE);
            qpos[16..23].copy_from_slice(peg);
            qpos[23..30].copy_from_slice(socket);
        }
        self.data.ctrl_mut()[..16].copy_from_slice(&START_ARM_POSE);
        self.data.forward();
        self.steps = 0;
        self.observation()
    }

    /// The simulation state, for rendering it as it is (the camera tests).
    #[cfg(test)]
    pub(crate) fn data_mut(&mut self) -> &mut MjData<Arc<MjModel>> {
        &mut self.data
    }

    /// The joint positions (MuJoCo's qpos).
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// The observation: joint state, velocities, peg and socket poses.
    pub fn observation(&self) -> Observation {
        let q = self.data.qpos();
        let v = self.data.qvel();
        let span = GRIPPER_OPEN - GRIPPER_CLOSE;
        let arm = |x: &[f64], grip: fn(f64) -> f64| -> Vec<f32> {
            let mut out = Vec::with_capacity(14);
            for side in [0usize, 8] {
                out.extend(x[side..side + 6].iter().map(|&a| a as f32));
                out.push(grip(x[side + 6]) as f32);
            }
            out
        };
        let state = arm(q, |g| (g - GRIPPER_CLOSE) / (GRIPPER_OPEN - GRIPPER_CLOSE));
        let velocity = arm(v, |g| g / (GRIPPER_OPEN - GRIPPER_CLOSE));
        let _ = span;
        let env_state: Vec<f32> = q[16..30].iter().map(|&x| x as f32).collect();
        Observation(vec![state, velocity, env_state])
    }
}

/// gym-aloha's action → ctrl mapping: 6 joint targets and a finger pair per arm.
pub fn action_to_ctrl(action: &[f32], ctrl: &mut [f64]) {
    for (arm, c) in [(0usize, 0usize), (7, 8)] {
        for j in 0..6 {
            ctrl[c + j] = action.get(arm + j).copied().unwrap_or(0.0) as f64;
        }
        let g = action.get(arm + 6).copied().unwrap_or(0.0) as f64;
        let p = GRIPPER_CLOSE + g * (GRIPPER_OPEN - GRIPPER_CLOSE);
        ctrl[c + 6] = p;
        ctrl[c + 7] = -p;
    }
}

impl Env for AlohaInsertion {
    fn spec(&self) -> EnvSpec {
        spec()
    }

    fn reset(&mut self, seed: u64) -> Observation {
        let (peg, socket) = sample_insertion_pose(seed);
        self.reset_to(&peg, &socket)
    }

    fn step(&mut self, action: &[f32]) -> Step {
        action_to_ctrl(action, self.data.ctrl_mut());
        for _ in 0..SUBSTEPS {
            self.data.step();
        }
        // dm_control's legacy step ends with mj_step1, so the contacts the
        // reward reads belong to the final state.
        self.data.step1();
        self.steps += 1;
        let reward = self.reward();
        let success = reward >= 4.0;
        Step {
            observation: self.observation(),
            reward,
            done: success || self.steps >= MAX_STEPS,
            success,
        }
    }
}

/// The task's spec (observation features, action width, horizon).
pub fn spec() -> EnvSpec {
    EnvSpec {
        name: NAME,
        observation: vec![
            (demo_score_data::keys::STATE, 14),
            (demo_score_data::keys::VELOCITY, 14),
            (demo_score_data::keys::ENVIRONMENT_STATE, 14),
        ],
        action_dims: 14,
        max_steps: MAX_STEPS,
        fps: FPS,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numpy_random_state_matches_numpy() {
        // np.random.RandomState(0).random_sample(3)
        let mut r = NumpyRandomState::new(0);
        let v: Vec<f64> = (0..3).map(|_| r.random_sample()).collect();
        assert_eq!(
            v,
            vec![0.5488135039273248, 0.7151893663724195, 0.6027633760716439]
        );
        let (peg, socket) = sample_insertion_pose(0);
        assert!((0.1..=0.2).contains(&peg[0]) && (-0.2..=-0.1).contains(&socket[0]));
        assert_eq!(peg[2], 0.05);
    }

    #[test]
    fn the_scene_loads_steps_and_is_deterministic() {
        let mut env = AlohaInsertion::new().unwrap();
        let run = |env: &mut AlohaInsertion, seed| {
            let obs = env.reset(seed);
            assert_eq!(obs.0[0].len(), 14);
            let mut last = Vec::new();
            for t in 0..20 {
                let mut a: Vec<f32> = obs.0[0].clone();
                a[0] = 0.2 * (t as f32 / 10.0).sin();
                let s = env.step(&a);
                assert!(s.reward <= 1.0, "no grasp from the start pose");
                last = env.qpos().to_vec();
            }
            last
        };
        let a = run(&mut env, 3);
        let b = run(&mut env, 3);
        assert_eq!(a, b, "same seed and actions, same state");
        assert_ne!(a, run(&mut env, 4));
    }
}
