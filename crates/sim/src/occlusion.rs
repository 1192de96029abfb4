//! How much of the peg and the socket a fixed camera sees in a recorded ALOHA
//! insertion episode, frame by frame.
//!
//! Why: in the paper's ALOHA setting the unreliable strategies (PegB, PegC)
//! are unreliable for an image policy because the arms hide the peg and
//! socket from the overhead camera during insertion. Whether a scripted
//! strategy does that is a property of geometry, measured here before any
//! vision policy is trained on it.
//!
//! How: the scene is posed from each frame's observation (as the cameras
//! render it, [`crate::camera`]), and rays are cast from the camera to points
//! spread through each object (its geoms' centres and their corners drawn in
//! to 80%). A point counts as seen when the first geom the ray meets, among
//! the groups MuJoCo's renderer draws by default (0–2), belongs to that
//! object. No renderer and no EGL are needed.

use std::sync::Arc;

use demo_score_data::Episode;
use mujoco_rs::mujoco_c;
use mujoco_rs::prelude::*;
use mujoco_rs::wrappers::mj_model::MjtObj;

use crate::{aloha, camera, SimError};

/// One object's geoms and the points (in each geom's frame) aimed at.
struct Target {
    geoms: Vec<i32>,
    points: Vec<(usize, [f64; 3])>,
}

/// Each frame's share of the peg's and the socket's points the camera sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Visible {
    /// Of the peg, in [0, 1].
    pub peg: f32,
    /// Of the socket, in [0, 1].
    pub socket: f32,
}

/// Rays from one camera of ALOHA insertion's scene.
pub struct Occlusion {
    model: Arc<MjModel>,
    data: MjData<Arc<MjModel>>,
    camera: usize,
    peg: Target,
    socket: Target,
}

/// Geom groups the renderer draws by default (`mjVisual`'s geomgroup 0–2).
const DRAWN_GROUPS: [u8; 6] = [1, 1, 1, 0, 0, 0];

impl Occlusion {
    /// For the scene's camera `name` (`top`, `angle`, ...).
    pub fn new(name: &str) -> Result<Occlusion, SimError> {
        let model = aloha::model()?;
        let cam = model.name_to_id(MjtObj::mjOBJ_CAMERA, name);
        if cam < 0 {
            return Err(SimError::bad(format!(
                "--camera: the scene has no camera {name:?}"
            )));
        }
        let target = |body: &str| -> Result<Target, SimError> {
            let b = model.name_to_id(MjtObj::mjOBJ_BODY, body);
            if b < 0 {
                return Err(SimError::runtime(format!("the scene has no body {body:?}")));
            }
            let mut t = Target {
                geoms: Vec::new(),
                points: Vec::new(),
            };
            for (g, &owner) in model.geom_bodyid().iter().enumerate() {
                if owner != b {
                    continue;
                }
                t.geoms.push(g as i32);
                let s = model.geom_size()[g];
                t.points.push((g, [0.0; 3]));
                for corner in 0..8 {
                    let sign = |bit: usize| if corner >> bit & 1 == 1 { 0.8 } else { -0.8 };
                    t.points
                        .push((g, [sign(0) * s[0], sign(1) * s[1], sign(2) * s[2]]));
                }
            }
            Ok(t)
        };
        let (peg, socket) = (target("peg")?, target("socket")?);
        Ok(Occlusion {
            data: MjData::new(model.clone()),
            model,
            camera: cam as usize,
            peg,
            socket,
        })
    }

    /// The share of each object's points seen in every frame of `ep`.
    pub fn episode(&mut self, ep: &Episode) -> Result<Vec<Visible>, String> {
        let (state, env_state) = camera::observation_arrays(ep)?;
        let mut out = Vec::with_capacity(ep.len);
        for t in 0..ep.len {
            camera::pose(
                &mut self.data,
                &state[t * 14..(t + 1) * 14],
                &env_state[t * 14..(t + 1) * 14],
            );
            out.push(Visible {
                peg: self.seen(&self.peg),
                socket: self.seen(&self.socket),
            });
        }
        Ok(out)
    }

    fn seen(&self, target: &Target) -> f32 {
        let eye = self.data.cam_xpos()[self.camera];
        let (xpos, xmat) = (self.data.geom_xpos(), self.data.geom_xmat());
        let mut seen = 0usize;
        for &(g, local) in &target.points {
            let (p, m) = (xpos[g], xmat[g]);
            let mut world = [0.0; 3];
            for (r, w) in world.iter_mut().enumerate() {
                *w = p[r] + (0..3).map(|c| m[3 * r + c] * local[c]).sum::<f64>();
            }
            let ray = [world[0] - eye[0], world[1] - eye[1], world[2] - eye[2]];
            let mut hit: i32 = -1;
            // SAFETY: model and data are this struct's, alive for the call;
            // the point, ray and group arrays outlive it.
            let _ = unsafe {
                mujoco_c::mj_ray(
                    self.model.ffi(),
                    self.data.ffi(),
                    eye.as_ptr(),
                    ray.as_ptr(),
                    DRAWN_GROUPS.as_ptr(),
                    1,
                    -1,
                    &mut hit,
                )
            };
            if target.geoms.contains(&hit) {
                seen += 1;
            }
        }
        seen as f32 / target.points.len().max(1) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use demo_score_data::keys;

    fn episode(frames: &[(Vec<f32>, Vec<f32>)]) -> Episode {
        let mut ep = Episode {
            len: frames.len(),
            ..Default::default()
        };
        ep.features.insert(
            keys::STATE.into(),
            frames.iter().flat_map(|f| f.0.clone()).collect(),
        );
        ep.features.insert(
            keys::ENVIRONMENT_STATE.into(),
            frames.iter().flat_map(|f| f.1.clone()).collect(),
        );
        ep
    }

    #[test]
    fn the_overhead_camera_sees_objects_on_the_table_and_not_one_under_it() {
        let mut env = aloha::AlohaInsertion::new().unwrap();
        let (peg, socket) = aloha::sample_insertion_pose(0);
        let obs = env.reset_to(&peg, &socket);
        let (state, env_state) = (obs.0[0].clone(), obs.0[2].clone());
        let mut hidden = env_state.clone();
        hidden[2] = -0.3; // the peg's z: below the table top
        let mut rays = Occlusion::new("top").unwrap();
        let seen = rays
            .episode(&episode(&[(state.clone(), env_state), (state, hidden)]))
            .unwrap();
        assert!(seen[0].peg > 0.9 && seen[0].socket > 0.9, "{seen:?}");
        assert_eq!(seen[1].peg, 0.0, "the table hides it: {seen:?}");
        assert!(seen[1].socket > 0.9, "{seen:?}");
        assert!(Occlusion::new("no-such-camera").is_err());
    }
}
