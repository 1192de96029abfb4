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
/// Camera images: `observation.images.<camera>` (LeRobot's convention).
pub const IMAGES: &str = "observation.images";

use crate::model::Format;

/// `key` as `format` names it, from LeRobot's naming (the inverse of
/// [`to_lerobot`]): robomimic `actions`, `rewards`, `success`, `obs/*`;
/// ALOHA `observations/qpos`, `observations/qvel`, `observations/*`.
pub fn from_lerobot(key: &str, format: Format) -> String {
    match (format, key) {
        (Format::LeRobot, k) => k.to_string(),
        (Format::Robomimic, ACTION) => "actions".into(),
        (Format::Robomimic, NEXT_REWARD) => "rewards".into(),
        (Format::Robomimic, NEXT_SUCCESS) => "success".into(),
        (Format::Robomimic, k) => match k.strip_prefix("observation.") {
            Some(rest) => format!("obs/{rest}"),
            None => k.to_string(),
        },
        (Format::Aloha, STATE) => "observations/qpos".into(),
        (Format::Aloha, VELOCITY) => "observations/qvel".into(),
        (Format::Aloha, ACTION) => ACTION.into(),
        (Format::Aloha, k) => match k.strip_prefix("observation.") {
            Some(rest) => format!("observations/{}", rest.replace('.', "_")),
            None => format!("observations/{}", k.replace('.', "_")),
        },
    }
}

/// `key`, named as `format` names it, in LeRobot's naming (where the
/// formats' conventions pair them; others unchanged).
pub fn to_lerobot(key: &str, format: Format) -> String {
    match (format, key) {
        (Format::LeRobot, k) => k.to_string(),
        (Format::Robomimic, "actions") => ACTION.into(),
        (Format::Robomimic, "rewards") => NEXT_REWARD.into(),
        (Format::Robomimic, "success") => NEXT_SUCCESS.into(),
        (Format::Robomimic, k) => match k.strip_prefix("obs/") {
            Some(rest) => format!("observation.{rest}"),
            None => k.to_string(),
        },
        (Format::Aloha, "observations/qpos") => STATE.into(),
        (Format::Aloha, "observations/qvel") => VELOCITY.into(),
        (Format::Aloha, k) => match k.strip_prefix("observations/") {
            Some(rest) => format!("observation.{rest}"),
            None => k.to_string(),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_name_the_same_features() {
        for f in [Format::LeRobot, Format::Robomimic, Format::Aloha] {
            for k in [STATE, VELOCITY, ACTION, ENVIRONMENT_STATE] {
                assert_eq!(to_lerobot(&from_lerobot(k, f), f), k, "{f} {k}");
            }
        }
        assert_eq!(from_lerobot(STATE, Format::Robomimic), "obs/state");
        assert_eq!(from_lerobot(ACTION, Format::Robomimic), "actions");
        assert_eq!(from_lerobot(VELOCITY, Format::Aloha), "observations/qvel");
        assert_eq!(
            from_lerobot(ENVIRONMENT_STATE, Format::Aloha),
            "observations/environment_state"
        );
    }
}
