//! robomimic's Square: robosuite 1.5.2's `NutAssemblySquare` (a Panda with
//! its OSC_POSE arm controller puts a square nut on a square peg), hosted by
//! the gymnasium bridge (`tools/gym_envs/square.py` in `.venv-square`, which
//! `make square-setup` creates), with scripted demonstrators of several
//! grasps.
//!
//! Observation (the env's dict, in gymnasium's sorted key order):
//! `observation.eef_pos` (3), `observation.eef_quat` (4, xyzw),
//! `observation.gripper_qpos` (2), `observation.object` (14: the nut's pose
//! relative to the gripper, then its world position and xyzw quaternion).
//! Action: 7 values in [−1, 1], position delta (±1 = 5 cm), axis-angle delta
//! (±1 = 0.5 rad) and the gripper (−1 open, +1 closed). 20 Hz, 400 steps.
//!
//! The demonstrators are closed-loop: they read the nut's and the gripper's
//! poses each step, so one script serves every initial placement.

use std::path::PathBuf;

use crate::python_env::{self, EnvConfig, PyEnv};
use crate::rng::Rng;
use crate::{EnvSpec, Observation, Policy, StrategyInfo};

/// The task's name.
pub const NAME: &str = "square";
/// The Python env behind it (the `?square` label gives it its own config).
const TARGET: &str = "python:gym_envs.square:make?square";
/// Episode length in control steps (robomimic's horizon for Square PH).
pub const MAX_STEPS: usize = 400;

/// The interpreter with robosuite: `$DEMO_SCORE_SQUARE_PYTHON`, else the
/// project's `.venv-square`.
pub fn interpreter() -> PathBuf {
    if let Some(p) = std::env::var_os("DEMO_SCORE_SQUARE_PYTHON") {
        return PathBuf::from(p);
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../.venv-square/bin/python")
}

/// A fresh Square environment in this thread's robosuite worker.
pub fn make() -> Result<PyEnv, crate::SimError> {
    let python = interpreter();
    if !python.exists() {
        return Err(crate::SimError::bad(format!(
            "task {NAME} needs robosuite: run `make square-setup` (or set DEMO_SCORE_SQUARE_PYTHON); {} does not exist",
            python.display()
        )));
    }
    python_env::set_config(
        TARGET,
        EnvConfig {
            python: Some(python),
            max_steps: Some(MAX_STEPS),
            ..Default::default()
        },
    );
    Ok(PyEnv::make(TARGET)?.named(NAME))
}

/// The task's layout, without starting robosuite (for `demo-score tasks`).
pub fn spec() -> EnvSpec {
    EnvSpec {
        name: NAME,
        observation: vec![
            ("observation.eef_pos", 3),
            ("observation.eef_quat", 4),
            ("observation.gripper_qpos", 2),
            ("observation.object", 14),
        ],
        action_dims: 7,
        max_steps: MAX_STEPS,
        fps: 20.0,
    }
}

/// The square peg's axis (x, y) in the world (robosuite's `pegs_arena`).
const PEG: [f32; 2] = [0.23, 0.10];

/// How a demonstrator grasps and places the nut.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Variant {
    /// Where along the handle it grasps, from the nut's centre (m); the
    /// handle spans 0.029–0.079.
    pub grasp: f32,
    /// Turn the nut square to the peg while carrying it.
    pub align: bool,
    /// Let go once the nut's centre is below this height (m; the peg's top is
    /// at 0.95, the table at 0.82).
    pub release_z: f32,
}

/// The scripted strategies: (name, variant, description, reliable for a
/// learned policy). Every one succeeds scripted; what makes one reliable is
/// measured: the `cpu` scale's Diffusion Policy (`resmlp`, 20k steps) on 100
/// demos of one strategy succeeds 79% on `handle-far`, 52% on
/// `handle-center` and 53% on `unaligned` (100 episodes each;
/// formerly `tools/square_strategies.sh`, now `experiments/square-strategies.toml`;
/// docs/experiments.md).
const STRATEGIES: [(&str, Variant, &str, bool); 3] = [
    (
        "handle-center",
        Variant {
            grasp: 0.054,
            align: true,
            release_z: 0.92,
        },
        "grasps the handle's middle, turns the nut square to the peg, lowers it over the peg and lets it drop",
        false,
    ),
    (
        "handle-far",
        Variant {
            grasp: 0.072,
            align: true,
            release_z: 0.92,
        },
        "grasps the handle's far end (a long lever on the nut), turns it square to the peg, lowers and drops it",
        true,
    ),
    (
        "unaligned",
        Variant {
            grasp: 0.054,
            align: false,
            release_z: 0.92,
        },
        "grasps the handle's middle and lowers the nut over the peg as it lies, without turning it square",
        false,
    ),
];

/// The strategies as `demo-score tasks` lists them.
pub fn strategies() -> Vec<StrategyInfo> {
    crate::strategy_infos(&STRATEGIES)
}

/// A strategy's variant, `None` for an unknown name.
pub fn variant(strategy: &str) -> Option<Variant> {
    crate::strategy_variant(&STRATEGIES, strategy)
}

/// Rotate `v` by the unit quaternion `q` (x, y, z, w).
fn rotate(q: &[f32], v: [f32; 3]) -> [f32; 3] {
    let (x, y, z, w) = (q[0], q[1], q[2], q[3]);
    // v + 2w (u × v) + 2 u × (u × v), u = (x, y, z)
    let u = [x, y, z];
    let cross = |a: [f32; 3], b: [f32; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let t = cross(u, v).map(|c| 2.0 * c);
    let ut = cross(u, t);
    [
        v[0] + w * t[0] + ut[0],
        v[1] + w * t[1] + ut[1],
        v[2] + w * t[2] + ut[2],
    ]
}

/// The angle in (−period/2, period/2] equivalent to `a` modulo `period`.
fn wrap(a: f32, period: f32) -> f32 {
    let half = period / 2.0;
    (a + half).rem_euclid(period) - half
}

/// The stages of one placement.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd)]
enum Stage {
    Above,
    Down,
    Close,
    Lift,
    Carry,
    Lower,
    Open,
    Leave,
}

/// A strategy as a simulator policy: a proportional controller through the
/// stages, with optional Gaussian noise on its actions.
pub struct SquareScript {
    variant: Variant,
    noise: f32,
    stage: Stage,
    in_stage: usize,
    rng: Rng,
}

impl SquareScript {
    /// The demonstrator of `strategy` with action noise σ = `noise`; `None`
    /// for an unknown strategy.
    pub fn new(strategy: &str, noise: f32) -> Option<SquareScript> {
        Some(SquareScript {
            variant: variant(strategy)?,
            noise,
            stage: Stage::Above,
            in_stage: 0,
            rng: Rng::salted(0, crate::rng::SIM_STREAM),
        })
    }

    fn next(&mut self) {
        self.stage = match self.stage {
            Stage::Above => Stage::Down,
            Stage::Down => Stage::Close,
            Stage::Close => Stage::Lift,
            Stage::Lift => Stage::Carry,
            Stage::Carry => Stage::Lower,
            Stage::Lower => Stage::Open,
            Stage::Open | Stage::Leave => Stage::Leave,
        };
        self.in_stage = 0;
    }
}

impl Policy for SquareScript {
    fn reset(&mut self, seed: u64) {
        self.stage = Stage::Above;
        self.in_stage = 0;
        self.rng = Rng::salted(seed ^ 0x5A0A, crate::rng::SIM_STREAM);
    }

    fn act(&mut self, obs: &Observation, action: &mut [f32]) {
        let (eef, eef_q, object) = (&obs.0[0], &obs.0[1], &obs.0[3]);
        let (nut, nut_q) = (&object[7..10], &object[10..14]);
        let axis = rotate(nut_q, [1.0, 0.0, 0.0]);
        let nut_yaw = axis[1].atan2(axis[0]);
        let v = self.variant;
        let handle = [
            nut[0] + v.grasp * axis[0],
            nut[1] + v.grasp * axis[1],
            nut[2] + v.grasp * axis[2],
        ];
        // The fingers close along the hand's y axis: across the handle.
        let fingers = rotate(eef_q, [0.0, 1.0, 0.0]);
        let finger_yaw = fingers[1].atan2(fingers[0]);
        let grasp_yaw = wrap(
            nut_yaw + std::f32::consts::FRAC_PI_2 - finger_yaw,
            std::f32::consts::PI,
        );
        // Square to the peg: the nut's yaw to a multiple of 90°.
        let square_yaw = wrap(-nut_yaw, std::f32::consts::FRAC_PI_2);
        let to_peg = [PEG[0] - nut[0], PEG[1] - nut[1]];
        let (target, grip, turn) = match self.stage {
            Stage::Above => ([handle[0], handle[1], handle[2] + 0.10], -1.0, grasp_yaw),
            Stage::Down | Stage::Close => ([handle[0], handle[1], handle[2]], -1.0, grasp_yaw),
            Stage::Lift => ([eef[0], eef[1], 1.05], 1.0, 0.0),
            Stage::Carry => (
                [eef[0] + to_peg[0], eef[1] + to_peg[1], 1.05],
                1.0,
                if v.align { square_yaw } else { 0.0 },
            ),
            Stage::Lower => (
                [eef[0] + to_peg[0], eef[1] + to_peg[1], eef[2] - 0.03],
                1.0,
                if v.align { square_yaw } else { 0.0 },
            ),
            Stage::Open => ([eef[0], eef[1], eef[2]], -1.0, 0.0),
            Stage::Leave => ([eef[0], eef[1], eef[2] + 0.05], -1.0, 0.0),
        };
        let grip = if self.stage == Stage::Close {
            1.0
        } else {
            grip
        };
        let d = [target[0] - eef[0], target[1] - eef[1], target[2] - eef[2]];
        action.fill(0.0);
        for k in 0..3 {
            action[k] = (d[k] / 0.05).clamp(-1.0, 1.0);
        }
        action[5] = (turn / 0.5).clamp(-1.0, 1.0);
        action[6] = grip;
        if self.noise > 0.0 {
            for a in action.iter_mut().take(6) {
                *a = (*a + self.noise * self.rng.normal()).clamp(-1.0, 1.0);
            }
        }
        self.in_stage += 1;
        let dist = d.iter().map(|x| x * x).sum::<f32>().sqrt();
        let planar = (d[0] * d[0] + d[1] * d[1]).sqrt();
        let done = match self.stage {
            Stage::Above | Stage::Down => dist < 0.01 && grasp_yaw.abs() < 0.05,
            Stage::Close => self.in_stage > 10,
            Stage::Lift => d[2].abs() < 0.01,
            Stage::Carry => planar < 0.005 && (!v.align || square_yaw.abs() < 0.03),
            Stage::Lower => nut[2] < v.release_z,
            Stage::Open => self.in_stage > 8,
            Stage::Leave => false,
        };
        // A stage that cannot finish (a slipped grasp) gives up after 120 steps.
        if done || (self.stage < Stage::Open && self.in_stage > 120) {
            self.next();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quaternions_rotate_and_angles_wrap() {
        // 90° about z: x → y.
        let s = std::f32::consts::FRAC_1_SQRT_2;
        let r = rotate(&[0.0, 0.0, s, s], [1.0, 0.0, 0.0]);
        assert!((r[0]).abs() < 1e-6 && (r[1] - 1.0).abs() < 1e-6, "{r:?}");
        assert!((wrap(3.0, std::f32::consts::PI) - (3.0 - std::f32::consts::PI)).abs() < 1e-6);
        assert!((wrap(0.1, std::f32::consts::FRAC_PI_2) - 0.1).abs() < 1e-6);
    }

    #[test]
    fn every_strategy_is_known_and_its_layout_is_the_envs() {
        for s in strategies() {
            assert!(SquareScript::new(s.name, 0.0).is_some());
        }
        assert!(SquareScript::new("nope", 0.0).is_none());
        let keys: Vec<&str> = spec().observation.iter().map(|o| o.0).collect();
        let mut sorted = keys.clone();
        sorted.sort();
        assert_eq!(
            keys, sorted,
            "the script reads the env's dict in gymnasium's sorted order"
        );
    }
}
