//! The Square task through the bridge: robosuite's own `NutAssemblySquare`
//! (`.venv-square`, `make square-setup`) with the scripted grasps. Skipped,
//! saying so, where robosuite is not installed, unless
//! DEMO_SCORE_REQUIRE_SQUARE=1 makes that a failure.

use demo_score_sim::runner::rollout;
use demo_score_sim::{make_script, square, try_make_env};

fn available() -> bool {
    let ok = square::interpreter().exists();
    if !ok {
        assert!(
            std::env::var("DEMO_SCORE_REQUIRE_SQUARE").as_deref() != Ok("1"),
            "DEMO_SCORE_REQUIRE_SQUARE=1 but {} is missing (make square-setup)",
            square::interpreter().display()
        );
        eprintln!("skipped: robosuite is not installed (make square-setup)");
    }
    ok
}

#[test]
fn the_scripted_grasp_puts_the_nut_on_the_peg_and_the_seed_decides_the_episode() {
    if !available() {
        return;
    }
    let mut env = try_make_env(square::NAME).unwrap();
    let spec = env.spec();
    assert_eq!(spec.name, square::NAME);
    let expected = square::spec();
    assert_eq!(spec.observation, expected.observation);
    assert_eq!((spec.action_dims, spec.max_steps), (7, 400));
    let mut script = make_script(square::NAME, "handle-center", 0.0).unwrap();
    let a = rollout(env.as_mut(), script.as_mut(), 3);
    assert_eq!(a.success, Some(1.0), "handle-center on seed 3");
    assert!(a.len < 400, "it ends at success ({} steps)", a.len);
    // The same seed gives the same episode, step for step.
    let b = rollout(env.as_mut(), script.as_mut(), 3);
    assert_eq!(a.features, b.features);
}
