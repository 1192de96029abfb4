//! The scripted insertion demonstrator (ACT's `InsertionPolicy`) and its
//! strategies.
//!
//! Each demo is made as ACT's `record_sim_episodes.py` makes it: the waypoint
//! script drives the mocap bodies welded to the grippers in the end-effector
//! scene (weld torquescale raised to 10: MuJoCo 3 fixed the weld's rotational
//! regularisation and the original value lets the grippers sag); the arms'
//! joint positions along the way, with the commanded gripper openings, become
//! the joint-space actions that are replayed in the task's scene. Only the
//! replay counts (the collector keeps the successful ones).
//!
//! Strategies change where the right gripper holds the peg, the wrist pitch,
//! or the meeting height; labels are stored, never used by the method.

use std::sync::{Arc, OnceLock};

use mujoco_rs::prelude::*;

use crate::aloha::{
    assets_dir, sample_insertion_pose, GRIPPER_CLOSE, GRIPPER_OPEN, START_ARM_POSE,
};
use crate::rng::Rng;
use crate::{Observation, Policy, StrategyInfo};

/// One scripted variant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Variant {
    /// Grasp point shift along the peg (m, +x: towards its outer end); the
    /// meeting targets shift with it so the peg centre meets where it would.
    pub peg_offset: f64,
    /// Wrist pitch of both grippers (degrees).
    pub pitch_deg: f64,
    /// Height of the meeting point (m).
    pub meet_z: f64,
}

/// The strategies: (name, variant, description, reliable for a learned policy?).
pub const STRATEGIES: [(&str, Variant, &str, bool); 5] = [
    (
        "peg-center",
        Variant {
            peg_offset: 0.0,
            pitch_deg: 60.0,
            meet_z: 0.15,
        },
        "ACT's insertion script: centre grasp, 60° wrist pitch, meet at z 0.15",
        true,
    ),
    (
        "peg-offset-2cm",
        Variant {
            peg_offset: 0.02,
            pitch_deg: 60.0,
            meet_z: 0.15,
        },
        "peg grasped 2 cm towards its outer end (meet point compensated)",
        false,
    ),
    (
        "peg-offset-3cm",
        Variant {
            peg_offset: 0.03,
            pitch_deg: 60.0,
            meet_z: 0.15,
        },
        "peg grasped 3 cm towards its outer end (meet point compensated)",
        false,
    ),
    (
        "steep-wrist",
        Variant {
            peg_offset: 0.0,
            pitch_deg: 75.0,
            meet_z: 0.15,
        },
        "wrists pitched 75° instead of 60°",
        false,
    ),
    (
        "high-meet",
        Variant {
            peg_offset: 0.0,
            pitch_deg: 60.0,
            meet_z: 0.25,
        },
        "meet at z 0.25: looks different, as reliable as peg-center",
        true,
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

/// The end-effector (mocap) scene with the welds' torquescale set to 10.
fn ee_model() -> Result<Arc<MjModel>, String> {
    static MODEL: OnceLock<Result<Arc<MjModel>, String>> = OnceLock::new();
    MODEL
        .get_or_init(|| {
            let path = assets_dir().join("bimanual_viperx_end_effector_insertion.xml");
            let mut m = MjModel::from_xml(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            // A weld's torquescale is entry 10 of its eq_data row (anchor 3,
            // relpose 7, torquescale 1).
            for row in m.eq_data_mut() {
                row[10] = 10.0;
            }
            Ok(Arc::new(m))
        })
        .clone()
}

#[derive(Debug, Clone, Copy)]
struct Waypoint {
    t: usize,
    xyz: [f64; 3],
    quat: [f64; 4],
    grip: f64,
}

/// Rotation about y by `deg` degrees as a wxyz quaternion.
fn rot_y(deg: f64) -> [f64; 4] {
    let h = deg.to_radians() / 2.0;
    [h.cos(), 0.0, h.sin(), 0.0]
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

const INIT_LEFT: [f64; 3] = [-0.31718881, 0.5, 0.29525084];
const INIT_RIGHT: [f64; 3] = [0.31718881, 0.49999888, 0.29525084];

/// ACT's InsertionPolicy waypoints for (left: socket, right: peg).
fn trajectories(v: &Variant, peg: [f64; 3], socket: [f64; 3]) -> [Vec<Waypoint>; 2] {
    let meet = [0.0, 0.5, v.meet_z];
    let lift_right = 0.00715;
    let q_left = rot_y(v.pitch_deg);
    let q_right = rot_y(-v.pitch_deg);
    let id = [1.0, 0.0, 0.0, 0.0];
    let w = |t, xyz, quat, grip| Waypoint { t, xyz, quat, grip };
    let left = vec![
        w(0, INIT_LEFT, id, 0.0),
        w(120, add(socket, [0.0, 0.0, 0.08]), q_left, 1.0),
        w(170, add(socket, [0.0, 0.0, -0.03]), q_left, 1.0),
        w(220, add(socket, [0.0, 0.0, -0.03]), q_left, 0.0),
        w(285, add(meet, [-0.1, 0.0, 0.0]), q_left, 0.0),
        w(340, add(meet, [-0.05, 0.0, 0.0]), q_left, 0.0),
        w(400, add(meet, [-0.05, 0.0, 0.0]), q_left, 0.0),
    ];
    let o = v.peg_offset;
    let right = vec![
        w(0, INIT_RIGHT, id, 0.0),
        w(120, add(peg, [o, 0.0, 0.08]), q_right, 1.0),
        w(170, add(peg, [o, 0.0, -0.03]), q_right, 1.0),
        w(220, add(peg, [o, 0.0, -0.03]), q_right, 0.0),
        w(285, add(meet, [0.1 + o, 0.0, lift_right]), q_right, 0.0),
        w(340, add(meet, [0.05 + o, 0.0, lift_right]), q_right, 0.0),
        w(400, add(meet, [0.05 + o, 0.0, lift_right]), q_right, 0.0),
    ];
    [left, right]
}

/// Linear interpolation of position, quaternion components and gripper
/// between the waypoints around step `t` (as the script does; MuJoCo
/// normalises mocap quaternions itself).
fn at(path: &[Waypoint], t: usize) -> ([f64; 3], [f64; 4], f64) {
    let k = path.iter().rposition(|w| w.t <= t).unwrap_or(0);
    let (a, b) = (path[k], path[(k + 1).min(path.len() - 1)]);
    let f = if b.t > a.t {
        (t - a.t) as f64 / (b.t - a.t) as f64
    } else {
        0.0
    };
    let lerp = |x: f64, y: f64| x + (y - x) * f;
    (
        [
            lerp(a.xyz[0], b.xyz[0]),
            lerp(a.xyz[1], b.xyz[1]),
            lerp(a.xyz[2], b.xyz[2]),
        ],
        [
            lerp(a.quat[0], b.quat[0]),
            lerp(a.quat[1], b.quat[1]),
            lerp(a.quat[2], b.quat[2]),
            lerp(a.quat[3], b.quat[3]),
        ],
        lerp(a.grip, b.grip),
    )
}

fn unnormalize(g: f64) -> f64 {
    GRIPPER_CLOSE + g * (GRIPPER_OPEN - GRIPPER_CLOSE)
}

fn normalize(p: f64) -> f64 {
    (p - GRIPPER_CLOSE) / (GRIPPER_OPEN - GRIPPER_CLOSE)
}

/// Run the script in the end-effector scene for the episode of `seed`;
/// returns the 401 joint-space actions to replay (ACT's `joint_traj`).
pub fn joint_trajectory(v: &Variant, seed: u64) -> Result<Vec<[f32; 14]>, String> {
    let model = ee_model()?;
    let mut d = MjData::new(model);
    let (peg, socket) = sample_insertion_pose(seed);
    d.reset();
    {
        let q = d.qpos_mut();
        q[..16].copy_from_slice(&START_ARM_POSE);
        q[16..23].copy_from_slice(&peg);
        q[23..30].copy_from_slice(&socket);
    }
    d.mocap_pos_mut()[0] = INIT_LEFT;
    d.mocap_pos_mut()[1] = INIT_RIGHT;
    d.mocap_quat_mut()[0] = [1.0, 0.0, 0.0, 0.0];
    d.mocap_quat_mut()[1] = [1.0, 0.0, 0.0, 0.0];
    d.ctrl_mut()
        .copy_from_slice(&[GRIPPER_CLOSE, -GRIPPER_CLOSE, GRIPPER_CLOSE, -GRIPPER_CLOSE]);
    d.forward();
    let [left, right] = trajectories(
        v,
        [peg[0], peg[1], peg[2]],
        [socket[0], socket[1], socket[2]],
    );
    let record = |d: &MjData<Arc<MjModel>>| {
        let q = d.qpos();
        let c = d.ctrl();
        let mut a = [0f32; 14];
        for (side, (qa, ca)) in [(0usize, 0usize), (8, 2)].into_iter().enumerate() {
            for j in 0..6 {
                a[side * 7 + j] = q[qa + j] as f32;
            }
            // The commanded gripper opening, not the measured one.
            a[side * 7 + 6] = normalize(c[ca]) as f32;
        }
        a
    };
    let mut traj = Vec::with_capacity(401);
    traj.push(record(&d));
    for t in 0..400 {
        let (lx, lq, lg) = at(&left, t);
        let (rx, rq, rg) = at(&right, t);
        d.mocap_pos_mut()[0] = lx;
        d.mocap_quat_mut()[0] = lq;
        d.mocap_pos_mut()[1] = rx;
        d.mocap_quat_mut()[1] = rq;
        let (gl, gr) = (unnormalize(lg), unnormalize(rg));
        d.ctrl_mut().copy_from_slice(&[gl, -gl, gr, -gr]);
        for _ in 0..crate::aloha::SUBSTEPS {
            d.step();
        }
        d.step1();
        traj.push(record(&d));
    }
    Ok(traj)
}

/// A strategy as a simulator policy: on reset it scripts the episode (the
/// task resets to the same peg and socket for the same seed) and then
/// replays the joint trajectory, optionally with Gaussian joint noise.
pub struct AlohaScript {
    variant: Variant,
    joint_noise: f32,
    traj: Vec<[f32; 14]>,
    t: usize,
    rng: Rng,
    /// Why the scripted trajectory could not be planned, if it could not.
    pub error: Option<String>,
}

impl AlohaScript {
    /// The demonstrator of `strategy` with Gaussian noise `joint_noise` (rad) on its joint targets; `None` for an unknown strategy.
    pub fn new(strategy: &str, joint_noise: f32) -> Option<AlohaScript> {
        Some(AlohaScript {
            variant: variant(strategy)?,
            joint_noise,
            traj: Vec::new(),
            t: 0,
            rng: Rng::salted(0, crate::rng::SIM_STREAM),
            error: None,
        })
    }
}

impl Policy for AlohaScript {
    fn reset(&mut self, seed: u64) {
        self.t = 0;
        self.rng = Rng::salted(seed ^ 0xA10A, crate::rng::SIM_STREAM);
        match joint_trajectory(&self.variant, seed) {
            Ok(t) => self.traj = t,
            Err(e) => {
                self.error = Some(e);
                self.traj.clear();
            }
        }
    }

    fn act(&mut self, _obs: &Observation, action: &mut [f32]) {
        let Some(a) = self.traj.get(self.t.min(self.traj.len().saturating_sub(1))) else {
            action.fill(0.0);
            return;
        };
        action.copy_from_slice(&a[..action.len().min(14)]);
        if self.joint_noise > 0.0 {
            for (i, v) in action.iter_mut().enumerate() {
                if i % 7 != 6 {
                    *v += self.joint_noise * self.rng.normal();
                }
            }
        }
        self.t += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aloha::AlohaInsertion;
    use crate::runner::rollout;

    #[test]
    fn peg_center_inserts_and_passes_the_reward_stages() {
        let mut env = AlohaInsertion::new().unwrap();
        let mut script = AlohaScript::new("peg-center", 0.0).unwrap();
        let mut ok = 0;
        for seed in 0..4 {
            let ep = rollout(&mut env, &mut script, seed);
            assert!(script.error.is_none());
            let r = ep.feature(demo_score_data::keys::NEXT_REWARD).unwrap();
            let max = r.iter().cloned().fold(0.0f32, f32::max);
            eprintln!(
                "seed {seed}: len {}, max reward {max}, success {:?}",
                ep.len, ep.success
            );
            if ep.success == Some(1.0) {
                ok += 1;
                // The stages come in order: touch, lift, peg in socket, pin.
                let first = |v: f32| r.iter().position(|&x| x >= v).unwrap();
                assert!(
                    first(1.0) <= first(2.0)
                        && first(2.0) <= first(3.0)
                        && first(3.0) <= first(4.0)
                );
            }
        }
        assert!(ok >= 3, "{ok}/4 scripted peg-center episodes succeeded");
    }
}
