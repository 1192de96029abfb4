//! The gymnasium bridge with the project's own test environment
//! (`tools/gym_envs/reach.py`, hosted by `tools/gym_worker.py` in the
//! project venv's Python, `make setup`).

use demo_score_sim::python_env::{set_config, EnvConfig};
use demo_score_sim::runner::{self, EpisodePlan};
use demo_score_sim::{try_make_env, Env, Observation, Policy};

/// Heads for the goal: action = (goal − pos) / 0.1, clipped by the env.
struct Homing;

impl Policy for Homing {
    fn reset(&mut self, _seed: u64) {}
    fn act(&mut self, obs: &Observation, action: &mut [f32]) {
        // gymnasium's Dict space orders its keys: goal, then pos.
        let (goal, pos) = (&obs.0[0], &obs.0[1]);
        for k in 0..2 {
            action[k] = (goal[k] - pos[k]) / 0.1;
        }
    }
}

/// A config that only passes constructor arguments.
fn kwargs(v: serde_json::Value) -> EnvConfig {
    EnvConfig {
        kwargs: v.as_object().cloned().unwrap_or_default(),
        ..Default::default()
    }
}

fn plans(n: u64) -> Vec<EpisodePlan> {
    (0..n)
        .map(|seed| EpisodePlan {
            seed,
            strategy: None,
        })
        .collect()
}

fn run(task: &str, n: u64) -> Result<demo_score_data::Dataset, String> {
    played(task, n).map(|p| p.dataset).map_err(String::from)
}

fn played(task: &str, n: u64) -> Result<runner::Played, demo_score_sim::SimError> {
    let spec = try_make_env(task)?.spec();
    let make = |_: &EpisodePlan| -> (Box<dyn Env>, Box<dyn Policy>) {
        (try_make_env(task).unwrap(), Box::new(Homing))
    };
    runner::run(
        runner::features(&spec),
        spec.fps,
        &plans(n),
        &make,
        &|_, _| {},
    )
}

#[test]
fn a_python_env_reports_its_spec_and_steps_like_a_built_in_task() {
    let task = "python:gym_envs.reach:make";
    let mut env = try_make_env(task).unwrap();
    let spec = env.spec();
    assert_eq!(
        spec.observation,
        [("observation.goal", 2), ("observation.pos", 2)]
    );
    assert_eq!(spec.action_dims, 2);
    assert_eq!(spec.fps, 10.0);
    // The seed decides the episode, as for the built-in tasks.
    let a = env.reset(5);
    let b = try_make_env(task).unwrap().reset(5);
    assert_eq!(a, b);
    assert_ne!(a, env.reset(6));
    let ds = run(task, 6).unwrap();
    assert_eq!(ds.episodes.len(), 6);
    for ep in &ds.episodes {
        assert_eq!(
            ep.success,
            Some(1.0),
            "the homing policy reaches every goal"
        );
        assert!(ep.len < 40);
        assert_eq!(ep.features["observation.pos"].len(), 2 * ep.len);
    }
}

#[test]
fn an_env_exception_names_the_env_episode_and_seed_and_the_others_finish() {
    let task = "python:gym_envs.reach:make?fail";
    set_config(task, kwargs(serde_json::json!({"fail_at_step": 3})));
    let err = run(task, 3).unwrap_err();
    assert!(err.contains("3 of 3 episodes failed"), "{err}");
    assert!(err.contains("episode 1 (seed 1)"), "{err}");
    assert!(
        err.contains("RuntimeError: Reach failed on purpose at step 3"),
        "{err}"
    );
}

#[test]
fn a_killed_worker_fails_its_episodes_clearly() {
    let task = "python:gym_envs.reach:make?exit";
    set_config(task, kwargs(serde_json::json!({"exit_at_step": 2})));
    let mut env = try_make_env(task).unwrap();
    env.reset(0);
    env.step(&[0.0, 0.0]);
    let step = env.step(&[0.0, 0.0]);
    assert!(step.done);
    let why = env.failure().unwrap();
    assert!(why.contains("stopped answering"), "{why}");
    // The next environment made on this thread gets a fresh worker.
    assert!(try_make_env("python:gym_envs.reach:make")
        .unwrap()
        .failure()
        .is_none());
}

#[test]
fn a_closed_env_is_freed_even_inside_a_reference_cycle() {
    // Each Reach here holds itself in a cycle, as robosuite's envs do; a
    // worker that only dropped them grew by 120 MB a Square env.
    let task = "python:gym_envs.reach:make?live";
    set_config(task, kwargs(serde_json::json!({"count_live": true})));
    for i in 0..5 {
        let mut env = try_make_env(task).unwrap();
        // gymnasium's Dict space orders its keys: goal, live, pos.
        let obs = env.reset(i);
        assert_eq!(
            obs.0[1],
            vec![1.0],
            "env {i}: the closed ones are still alive"
        );
    }
}

/// A config of the fault-injecting Reach: `fault` on the seeds given, only
/// on the first try of each when `once` (a marker folder).
fn faulty(fault: &str, seeds: &[u64], once: Option<&std::path::Path>) -> EnvConfig {
    let mut c = kwargs(serde_json::json!({
        "fault": fault,
        "fault_at_step": 2,
        "fault_seeds": seeds,
        "fault_once_dir": once.map(|p| p.display().to_string()),
        "leak_mb": 400,
    }));
    c.step_timeout_s = Some(3.0);
    c.memory_cap_mb = Some(300.0);
    c
}

#[test]
fn a_worker_that_crashes_hangs_or_leaks_is_replaced_and_its_episode_played_again() {
    for fault in ["segfault", "hang", "leak"] {
        let once = tempfile::tempdir().unwrap();
        let task = format!("python:gym_envs.reach:make?{fault}-once");
        set_config(&task, faulty(fault, &[1, 3], Some(once.path())));
        let p = played(&task, 4).unwrap_or_else(|e| panic!("{fault}: {e}"));
        // Every episode played through, the two faulty seeds on their second try.
        assert_eq!(p.dataset.episodes.len(), 4, "{fault}");
        assert!(p.lost().is_empty(), "{fault}: {:?}", p.incidents);
        let retried: Vec<(u64, usize)> = p.incidents.iter().map(|i| (i.seed, i.attempt)).collect();
        assert_eq!(retried, [(1, 1), (3, 1)], "{fault}: {:?}", p.incidents);
        let why = &p.incidents[0].cause;
        let expected = match fault {
            "segfault" => "stopped answering",
            "hang" => "did not answer within 3 s",
            _ => "past the memory cap of 300 MB",
        };
        assert!(why.contains(expected), "{fault}: {why}");
        // The same seed gives the same episode as an undisturbed run.
        let clean = run("python:gym_envs.reach:make", 4).unwrap();
        assert_eq!(p.dataset.episodes, clean.episodes, "{fault}");
    }
}

#[test]
fn an_episode_that_keeps_crashing_is_lost_after_its_retries_and_the_run_goes_on() {
    let task = "python:gym_envs.reach:make?segfault-always";
    let mut c = faulty("segfault", &[2], None);
    c.episode_retries = Some(1);
    set_config(task, c);
    let p = played(task, 4).unwrap();
    assert_eq!(p.lost(), [2]);
    let tries: Vec<(usize, bool)> = p.incidents.iter().map(|i| (i.attempt, i.retried)).collect();
    assert_eq!(tries, [(1, true), (2, false)], "{:#?}", p.incidents);
    let played_seeds: Vec<i64> = p.dataset.episodes.iter().map(|e| e.source_index).collect();
    assert_eq!(played_seeds, [0, 1, 3]);
    // Collecting demos wants every episode: a lost one is an error naming it.
    // A simulator failure, not the user's input.
    let err = p.complete().unwrap_err();
    assert!(!err.is_bad_input(), "{err:?}");
    assert!(err.to_string().contains("episode 2 (seed 2)"), "{err}");
}
