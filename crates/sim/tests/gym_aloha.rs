//! gym-aloha 0.1.5's own `AlohaInsertion-v0` (dm_control on MuJoCo 3.3.7,
//! hosted by the bridge as `python:gym_envs.aloha:insertion_state`) against
//! the built-in `aloha-insertion`: a replayed scripted demo must get the same
//! observations, rewards and success step by step. Needs gym-aloha in the
//! project venv (`make setup`).

use demo_score_sim::aloha_script::{joint_trajectory, variant};
use demo_score_sim::{try_make_env, Env, Observation};

const BRIDGED: &str = "python:gym_envs.aloha:insertion_state";

/// Per feature key: its values.
fn by_key(env: &dyn Env, obs: &Observation) -> Vec<(String, Vec<f32>)> {
    let mut v: Vec<(String, Vec<f32>)> = env
        .spec()
        .observation
        .iter()
        .zip(&obs.0)
        .map(|((k, _), x)| (k.to_string(), x.clone()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

fn max_diff(a: &[(String, Vec<f32>)], b: &[(String, Vec<f32>)]) -> f32 {
    assert_eq!(
        a.iter().map(|x| &x.0).collect::<Vec<_>>(),
        b.iter().map(|x| &x.0).collect::<Vec<_>>(),
        "the same feature keys"
    );
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| x.1.iter().zip(&y.1).map(|(p, q)| (p - q).abs()))
        .fold(0.0, f32::max)
}

#[test]
fn a_replayed_scripted_demo_gets_the_same_rewards_and_success_through_the_bridge() {
    let mut outcomes = Vec::new();
    // One demo that inserts and one of the least reliable strategy.
    for (strategy, seed) in [("peg-center", 7u64), ("steep-wrist", 3)] {
        let actions = joint_trajectory(&variant(strategy).unwrap(), seed).unwrap();
        let mut native = try_make_env("aloha-insertion").unwrap();
        let mut bridged = try_make_env(BRIDGED).unwrap();
        assert_eq!(bridged.spec().action_dims, native.spec().action_dims);
        let (a, b) = (native.reset(seed), bridged.reset(seed));
        let mut worst = max_diff(&by_key(&*native, &a), &by_key(&*bridged, &b));
        let (mut rewards, mut success) = ((vec![], vec![]), (false, false));
        let mut steps = 0;
        for act in actions.iter().take(native.spec().max_steps) {
            let (s, t) = (native.step(act), bridged.step(act));
            assert!(bridged.failure().is_none(), "{:?}", bridged.failure());
            worst = worst.max(max_diff(
                &by_key(&*native, &s.observation),
                &by_key(&*bridged, &t.observation),
            ));
            rewards.0.push(s.reward);
            rewards.1.push(t.reward);
            success = (success.0 || s.success, success.1 || t.success);
            steps += 1;
            assert_eq!(
                s.done, t.done,
                "{strategy} seed {seed}: done at step {steps}"
            );
            if s.done {
                break;
            }
        }
        eprintln!(
            "{strategy} seed {seed}: {steps} steps, max reward {}, success {}, max |Δobs| = {worst:e}",
            rewards.0.iter().cloned().fold(0.0, f32::max),
            success.0
        );
        assert_eq!(rewards.0, rewards.1, "{strategy} seed {seed}: rewards");
        assert_eq!(success.0, success.1, "{strategy} seed {seed}: success");
        assert!(
            worst < 1e-4,
            "{strategy} seed {seed}: observations differ by {worst}"
        );
        outcomes.push(success.0);
    }
    assert!(outcomes[0], "the peg-center demo inserts");
}
