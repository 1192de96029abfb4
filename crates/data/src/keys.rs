//! Feature keys every crate shares, spelled once. They are LeRobot's names,
//! which `demo-score`'s own datasets (collected demos, rollouts) use too.

/// The robot's proprioceptive state (joint positions), LeRobot's name.
pub const STATE: &str = "observation.state";
/// Object poses the simulator observes (ALOHA: the peg's and socket's).
pub const ENVIRONMENT_STATE: &str = "observation.environment_state";
/// Joint velocities.
pub const VELOCITY: &str = "observation.velocity";
/// The commanded action (robomimic's is `actions`).
pub const ACTION: &str = "action";
/// `lerobot-eval`'s per-frame success flag.
pub const NEXT_SUCCESS: &str = "next.success";
/// The per-frame reward.
pub const NEXT_REWARD: &str = "next.reward";
