//! `gap-reach`: the fast built-in task. A point mass with first-order velocity
//! dynamics must cross a wall to reach a goal. The wall has a wide gap and a
//! narrow one. Scripted through either gap it always succeeds; a policy that
//! imitates the narrow-gap strategy with small action errors clips the wall
//! and fails, one that imitates the wide-gap strategies does not. This is the
//! structure Demo-SCORE exploits (reliable vs unreliable strategies), at
//! millions of steps per second, with no simulator dependency.
//!
//! Observation `observation.state` = [x, y, vx, vy]; action = desired velocity
//! in [−1, 1]² (scaled by `V_MAX`). Reward 1 on the step the goal is reached.

use crate::rng::Rng;
use crate::{Env, EnvSpec, Observation, Policy, Step, StrategyInfo, TaskInfo};

/// The task's name.
pub const NAME: &str = "gap-reach";
const DT: f32 = 0.05;
const FPS: f64 = 20.0;
const V_MAX: f32 = 1.0;
/// Fraction of the velocity error closed per step.
const LAG: f32 = 0.5;
const MAX_STEPS: usize = 80;
const WALL: (f32, f32) = (0.48, 0.52);
/// (low, high) y of each opening.
const WIDE_GAP: (f32, f32) = (0.68, 0.92);
const NARROW_GAP: (f32, f32) = (0.155, 0.185);
const GOAL: (f32, f32) = (0.9, 0.5);
const GOAL_RADIUS: f32 = 0.06;

/// The task as `demo-score tasks` lists it.
pub fn info() -> TaskInfo {
    TaskInfo {
        name: NAME,
        description: "point mass crossing a wall through a wide or a narrow gap (pure Rust, fast)",
        strategies: vec![
            StrategyInfo {
                name: "wide",
                description: "straight through the wide gap",
                reliable: true,
            },
            StrategyInfo {
                name: "wide-loop",
                description:
                    "through the wide gap on a looping path: looks different, equally reliable",
                reliable: true,
            },
            StrategyInfo {
                name: "narrow",
                description: "through the narrow gap: shorter, but small errors hit the wall",
                reliable: false,
            },
        ],
        observation: vec![(demo_score_data::keys::STATE, 4)],
        action_dims: 2,
        max_steps: MAX_STEPS,
        mujoco: false,
    }
}

/// A point mass crossing a wall through a wide or a narrow gap: the [`Env`] of `gap-reach`.
#[derive(Debug, Clone)]
pub struct GapReach {
    p: [f32; 2],
    v: [f32; 2],
    steps: usize,
    done: bool,
}

impl Default for GapReach {
    fn default() -> Self {
        Self::new()
    }
}

impl GapReach {
    /// The task, before its first reset.
    pub fn new() -> Self {
        GapReach {
            p: [0.0; 2],
            v: [0.0; 2],
            steps: 0,
            done: true,
        }
    }

    fn observe(&self) -> Observation {
        Observation(vec![vec![self.p[0], self.p[1], self.v[0], self.v[1]]])
    }

    fn in_wall(x: f32, y: f32) -> bool {
        let in_band = (WALL.0..=WALL.1).contains(&x);
        let in_gap =
            (WIDE_GAP.0..=WIDE_GAP.1).contains(&y) || (NARROW_GAP.0..=NARROW_GAP.1).contains(&y);
        in_band && !in_gap
    }
}

impl Env for GapReach {
    fn spec(&self) -> EnvSpec {
        EnvSpec {
            name: NAME,
            observation: vec![(demo_score_data::keys::STATE, 4)],
            action_dims: 2,
            max_steps: MAX_STEPS,
            fps: FPS,
        }
    }

    fn reset(&mut self, seed: u64) -> Observation {
        let mut rng = Rng::salted(seed, crate::rng::SIM_STREAM);
        self.p = [
            0.1 + rng.uniform(-0.04, 0.04),
            0.5 + rng.uniform(-0.08, 0.08),
        ];
        self.v = [0.0; 2];
        self.steps = 0;
        self.done = false;
        self.observe()
    }

    fn step(&mut self, action: &[f32]) -> Step {
        let mut success = false;
        if !self.done {
            for k in 0..2 {
                let target = action.get(k).copied().unwrap_or(0.0).clamp(-1.0, 1.0) * V_MAX;
                self.v[k] += LAG * (target - self.v[k]);
            }
            let next = [self.p[0] + self.v[0] * DT, self.p[1] + self.v[1] * DT];
            // Check the segment's midpoint too, so a fast step cannot tunnel through the wall.
            let mid = [(self.p[0] + next[0]) / 2.0, (self.p[1] + next[1]) / 2.0];
            if Self::in_wall(next[0], next[1]) || Self::in_wall(mid[0], mid[1]) {
                // Crashed into the wall: stuck there, the episode has failed.
                self.v = [0.0; 2];
                self.done = true;
            } else {
                self.p = [next[0].clamp(0.0, 1.0), next[1].clamp(0.0, 1.0)];
                let d = ((self.p[0] - GOAL.0).powi(2) + (self.p[1] - GOAL.1).powi(2)).sqrt();
                success = d < GOAL_RADIUS;
                self.done = success;
            }
            self.steps += 1;
            if self.steps >= MAX_STEPS {
                self.done = true;
            }
        }
        Step {
            observation: self.observe(),
            reward: success as u8 as f32,
            done: self.done,
            success,
        }
    }
}

/// A scripted demonstrator: waypoints through its gap, a proportional controller.
#[derive(Debug, Clone)]
pub struct Script {
    waypoints: Vec<[f32; 2]>,
    next: usize,
    noise: f32,
    rng: Rng,
}

impl Script {
    /// The demonstrator of `strategy` with Gaussian action noise σ = `action_noise`; `None` for an unknown strategy.
    pub fn new(strategy: &str, action_noise: f32) -> Option<Script> {
        let wide = (WIDE_GAP.0 + WIDE_GAP.1) / 2.0;
        let narrow = (NARROW_GAP.0 + NARROW_GAP.1) / 2.0;
        let waypoints = match strategy {
            "wide" => vec![[0.28, wide], [0.62, wide], [GOAL.0, GOAL.1]],
            "wide-loop" => vec![
                [0.18, 0.95],
                [0.30, wide],
                [0.62, wide],
                [0.80, 0.95],
                [GOAL.0, GOAL.1],
            ],
            "narrow" => vec![[0.28, narrow], [0.62, narrow], [GOAL.0, GOAL.1]],
            _ => return None,
        };
        Some(Script {
            waypoints,
            next: 0,
            noise: action_noise,
            rng: Rng::salted(0, crate::rng::SIM_STREAM),
        })
    }
}

impl Policy for Script {
    fn reset(&mut self, seed: u64) {
        self.next = 0;
        self.rng = Rng::salted(seed ^ 0xA5A5_5A5A, crate::rng::SIM_STREAM);
    }

    fn act(&mut self, obs: &Observation, action: &mut [f32]) {
        let s = &obs.0[0];
        let (p, v) = ([s[0], s[1]], [s[2], s[3]]);
        while self.next + 1 < self.waypoints.len() {
            let w = self.waypoints[self.next];
            if ((w[0] - p[0]).powi(2) + (w[1] - p[1]).powi(2)).sqrt() < 0.04 {
                self.next += 1;
            } else {
                break;
            }
        }
        let w = self.waypoints[self.next];
        for k in 0..2 {
            // PD toward the waypoint; the lag makes velocity feedback worthwhile.
            let u = 4.0 * (w[k] - p[k]) - 0.3 * v[k];
            action[k] = (u + self.noise * self.rng.normal()).clamp(-1.0, 1.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn success_rate(strategy: &str, noise: f32, episodes: u64) -> f32 {
        let mut env = GapReach::new();
        let mut script = Script::new(strategy, noise).unwrap();
        let mut ok = 0;
        for seed in 0..episodes {
            let mut obs = env.reset(seed);
            script.reset(seed);
            let mut a = [0f32; 2];
            loop {
                script.act(&obs, &mut a);
                let s = env.step(&a);
                obs = s.observation;
                if s.done {
                    ok += s.success as u32;
                    break;
                }
            }
        }
        ok as f32 / episodes as f32
    }

    #[test]
    fn scripted_strategies_always_succeed() {
        for s in ["wide", "wide-loop", "narrow"] {
            assert_eq!(success_rate(s, 0.0, 200), 1.0, "{s}");
        }
    }

    #[test]
    fn narrow_gap_is_fragile_under_small_action_errors() {
        let wide = success_rate("wide", 0.3, 300);
        let wide_loop = success_rate("wide-loop", 0.3, 300);
        let narrow = success_rate("narrow", 0.3, 300);
        assert!(
            wide >= 0.9 && wide_loop >= 0.9,
            "wide {wide}, wide-loop {wide_loop}"
        );
        assert!(narrow <= wide - 0.4, "narrow {narrow} vs wide {wide}");
    }

    #[test]
    fn deterministic_per_seed_and_crashes_end_the_episode() {
        let mut a = GapReach::new();
        let mut b = GapReach::new();
        assert_eq!(a.reset(7), b.reset(7));
        assert_ne!(a.reset(7), b.reset(8));
        // Drive straight right at y = 0.5: the wall is closed there.
        a.reset(1);
        let mut last = None;
        for _ in 0..MAX_STEPS {
            let s = a.step(&[1.0, 0.0]);
            if s.done {
                last = Some(s);
                break;
            }
        }
        let s = last.unwrap();
        assert!(!s.success);
        assert!(s.observation.0[0][0] < WALL.1, "stopped at the wall");
    }
}
