//! `demo-score perf sim`: environment throughput (1 and 2 threads) and each
//! strategy's success rate, scripted and under action noise.

use std::time::Instant;

use demo_score_sim::runner::rollout;
use rayon::prelude::*;
use serde::Serialize;

/// What the simulator benchmark measured.
#[derive(Debug, Clone, Serialize)]
pub struct SimBenchReport {
    /// The task.
    pub task: String,
    /// Environment steps per second on one thread.
    pub steps_per_s_1_thread: f64,
    /// Environment steps per second on two threads.
    pub steps_per_s_2_threads: f64,
    /// ALOHA only: gym-aloha's task code on Python mujoco, one core, same actions.
    pub python_steps_per_s: Option<f64>,
    /// ALOHA only: gym-aloha's env itself (rendering off), one core, same
    /// actions; `None` without `make bench-setup`.
    pub gym_aloha_steps_per_s: Option<f64>,
    /// (strategy, action noise σ, success rate, episodes)
    pub success: Vec<(String, f32, f32, usize)>,
}

/// Replays one fixed action sequence: measures the simulator alone.
struct FixedActions(std::sync::Arc<Vec<[f32; 14]>>, usize);

impl demo_score_sim::Policy for FixedActions {
    fn reset(&mut self, _seed: u64) {
        self.1 = 0;
    }
    fn act(&mut self, _obs: &demo_score_sim::Observation, action: &mut [f32]) {
        let a = self.0[self.1.min(self.0.len() - 1)];
        action.copy_from_slice(&a[..action.len()]);
        self.1 += 1;
    }
}

/// Env steps per second of `episodes` episodes run by `episode` (which
/// returns its step count) on a pool of `threads`.
fn timed_steps(
    episodes: usize,
    threads: usize,
    episode: impl Fn(usize) -> usize + Sync + Send,
) -> Result<f64, String> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| e.to_string())?;
    let t = Instant::now();
    let steps: usize = pool.install(|| (0..episodes).into_par_iter().map(&episode).sum());
    Ok(steps as f64 / t.elapsed().as_secs_f64())
}

/// The peg-center demo's joint actions (seed 0), the actions every ALOHA
/// throughput measurement replays.
fn aloha_actions() -> Result<Vec<[f32; 14]>, String> {
    use demo_score_sim::aloha_script::{joint_trajectory, variant};
    let v = variant("peg-center").ok_or("no peg-center strategy")?;
    joint_trajectory(&v, 0)
}

/// ALOHA insertion steps/s: `traj` replayed (400-step episodes, observations
/// and rewards computed, no scripting cost).
fn aloha_steps_per_s(
    traj: &std::sync::Arc<Vec<[f32; 14]>>,
    episodes: usize,
    threads: usize,
) -> Result<f64, String> {
    // Run every episode to the full 400 steps: the env stops at success.
    timed_steps(episodes, threads, |i| {
        let mut env = demo_score_sim::aloha::AlohaInsertion::new().expect("checked");
        let mut p = FixedActions(traj.clone(), 0);
        let mut obs = demo_score_sim::Env::reset(&mut env, i as u64);
        let mut a = [0f32; 14];
        for _ in 0..demo_score_sim::aloha::MAX_STEPS {
            demo_score_sim::Policy::act(&mut p, &obs, &mut a);
            obs = demo_score_sim::Env::step(&mut env, &a).observation;
        }
        demo_score_sim::aloha::MAX_STEPS
    })
}

/// A Python reference on the same actions: gym-aloha's task code on bare
/// mujoco (`tools/bench_aloha_python.py`, the project venv), or gym-aloha's
/// env (`tools/bench_gym_aloha.py`, .venv-ref; skipped when it is missing).
fn aloha_python_steps_per_s(
    traj: &[[f32; 14]],
    episodes: usize,
    gym_env: bool,
) -> Result<Option<f64>, String> {
    let traj: Vec<Vec<f64>> = traj
        .iter()
        .map(|a| a.iter().map(|&x| x as f64).collect())
        .collect();
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let path = dir.path().join("actions.json");
    std::fs::write(
        &path,
        serde_json::to_string(&traj).map_err(|e| e.to_string())?,
    )
    .map_err(|e| e.to_string())?;
    let tools = crate::python::tools_dir();
    let mut cmd = if gym_env {
        let py = crate::python::torch_interpreter();
        if !py.exists() {
            return Ok(None);
        }
        let mut c = std::process::Command::new(py);
        c.arg(tools.join("bench_gym_aloha.py"));
        c
    } else {
        let mut c = std::process::Command::new(crate::python::interpreter());
        c.arg(tools.join("bench_aloha_python.py"))
            .env("PYTHONPATH", tools.join("../.deps/mujoco-py"))
            .env("MUJOCO_GL", "disable");
        c
    };
    let out = cmd
        .arg(&path)
        .arg(episodes.to_string())
        .output()
        .map_err(|e| format!("running the Python reference: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "Python reference failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let v: serde_json::Value = serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim())
        .map_err(|e| format!("Python reference output: {e}"))?;
    Ok(v["steps_per_s"].as_f64())
}

fn steps_per_s(task: &str, strategy: &str, episodes: usize, threads: usize) -> Result<f64, String> {
    timed_steps(episodes, threads, |i| {
        let mut env = demo_score_sim::make_env(task).expect("known task");
        let mut pol = demo_score_sim::make_script(task, strategy, 0.1).expect("known strategy");
        rollout(env.as_mut(), pol.as_mut(), i as u64).len
    })
}

/// Step `task` with each strategy's script, `episodes` per (strategy, noise σ) cell.
pub fn run(task: &str, episodes: usize, noises: &[f32]) -> Result<SimBenchReport, String> {
    let info = demo_score_sim::tasks()
        .into_iter()
        .find(|t| t.name == task)
        .ok_or_else(|| format!("unknown task {task:?}"))?;
    let first = info.strategies[0].name;
    let (mut python_steps_per_s, mut gym_aloha_steps_per_s) = (None, None);
    let (s1, s2) = if task == demo_score_sim::aloha::NAME {
        demo_score_sim::aloha::AlohaInsertion::new()?;
        let traj = std::sync::Arc::new(aloha_actions()?);
        let n = episodes.max(4);
        python_steps_per_s = aloha_python_steps_per_s(&traj, n / 2, false)?;
        gym_aloha_steps_per_s = aloha_python_steps_per_s(&traj, n / 2, true).unwrap_or(None);
        (
            aloha_steps_per_s(&traj, n, 1)?,
            aloha_steps_per_s(&traj, n, 2)?,
        )
    } else {
        // Square steps at about 100/s through the bridge, not millions: a
        // few episodes measure it.
        let n = if task == demo_score_sim::square::NAME {
            episodes.clamp(2, 8)
        } else {
            episodes * 10
        };
        (
            steps_per_s(task, first, n, 1)?,
            steps_per_s(task, first, n, 2)?,
        )
    };
    let mut success = Vec::new();
    for s in &info.strategies {
        for &noise in noises {
            let ok: usize = (0..episodes)
                .into_par_iter()
                .map(|i| {
                    let mut env = demo_score_sim::make_env(task).expect("known task");
                    let mut pol =
                        demo_score_sim::make_script(task, s.name, noise).expect("known strategy");
                    (rollout(env.as_mut(), pol.as_mut(), 1_000_000 + i as u64).success == Some(1.0))
                        as usize
                })
                .sum();
            success.push((
                s.name.to_string(),
                noise,
                ok as f32 / episodes as f32,
                episodes,
            ));
        }
    }
    Ok(SimBenchReport {
        task: task.into(),
        steps_per_s_1_thread: s1,
        steps_per_s_2_threads: s2,
        python_steps_per_s,
        gym_aloha_steps_per_s,
        success,
    })
}

/// The report as a table.
pub fn format_report(r: &SimBenchReport) -> String {
    let mut s = if r.task == demo_score_sim::aloha::NAME {
        let mut py = r
            .python_steps_per_s
            .map(|p| format!("\n  gym-aloha's task code on bare Python mujoco: {p:.0} on 1 core (ours {:.2}× per core)", r.steps_per_s_1_thread / p))
            .unwrap_or_default();
        py += &r
            .gym_aloha_steps_per_s
            .map(|p| format!("\n  gym-aloha's env (dm_control, rendering off): {p:.0} on 1 core (ours {:.2}× per core)", r.steps_per_s_1_thread / p))
            .unwrap_or_else(|| "\n  gym-aloha's env: not measured (`make bench-setup` installs it)".into());
        format!("{}: {:.0} env steps/s on 1 thread, {:.0} on 2 (the peg-center demo's joint actions replayed; observations and rewards included){py}\n", r.task, r.steps_per_s_1_thread, r.steps_per_s_2_threads)
    } else if r.steps_per_s_1_thread >= 1e5 {
        format!("{}: {:.2} M env steps/s on 1 thread, {:.2} M on 2 (scripted policy, including recording)\n", r.task, r.steps_per_s_1_thread / 1e6, r.steps_per_s_2_threads / 1e6)
    } else {
        format!("{}: {:.0} env steps/s on 1 thread, {:.0} on 2 (scripted policy, including recording)\n", r.task, r.steps_per_s_1_thread, r.steps_per_s_2_threads)
    };
    s += &format!(
        "{:<16} {:>8} {:>9} {:>9}\n",
        "strategy", "noise σ", "success", "episodes"
    );
    for (name, noise, rate, n) in &r.success {
        s += &format!("{name:<16} {noise:>8.2} {:>8.1}% {n:>9}\n", rate * 100.0);
    }
    s
}

/// `perf sim --env`: one environment's steps through the bridge beside the
/// same environment's own loop in Python.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BridgeReport {
    /// The environment.
    pub env: String,
    /// Steps timed on each side.
    pub steps: usize,
    /// Steps/s driven from demo-score through the worker.
    pub bridge_steps_per_s: f64,
    /// Steps/s of the env's own loop in the worker's Python.
    pub python_steps_per_s: f64,
    /// Extra time per step, as a fraction of the env's own step time.
    pub overhead: f64,
}

/// Time `steps` zero-action steps of `env` both ways (resetting when done).
/// The bridge side runs on a worker thread, as rollouts do (so the worker
/// and its thread share a core).
pub fn bridge(env: &str, steps: usize) -> Result<BridgeReport, String> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .map_err(|e| e.to_string())?;
    pool.install(|| bridge_on_this_thread(env, steps))
}

fn bridge_on_this_thread(env: &str, steps: usize) -> Result<BridgeReport, String> {
    use demo_score_sim::python_env;
    let mut e = demo_score_sim::try_make_env(env)?;
    let spec = e.spec();
    let zero = vec![0f32; spec.action_dims];
    let mut run = |n: usize| -> Result<f64, String> {
        e.reset(0);
        let t = std::time::Instant::now();
        for i in 0..n {
            if e.step(&zero).done {
                e.reset(i as u64 + 1);
            }
        }
        if let Some(f) = e.failure() {
            return Err(format!("{env}: {f}"));
        }
        Ok(t.elapsed().as_secs_f64())
    };
    run(steps.min(200))?; // warm-up
    let bridged = run(steps)?;
    let out = std::process::Command::new(python_env::interpreter())
        .arg(python_env::worker_script())
        .args([
            "--bench",
            env,
            &steps.to_string(),
            &serde_json::to_string(&python_env::config(env)).map_err(|e| e.to_string())?,
        ])
        .output()
        .map_err(|e| format!("running the Python reference loop: {e}"))?;
    if !out.status.success() {
        return Err(format!(
            "the Python reference loop failed: {}",
            String::from_utf8_lossy(&out.stderr).trim()
        ));
    }
    let v: serde_json::Value = serde_json::from_slice(&out.stdout)
        .map_err(|e| format!("the Python reference loop printed no JSON ({e})"))?;
    let python = v["seconds"]
        .as_f64()
        .ok_or("the Python reference loop printed no seconds")?;
    Ok(BridgeReport {
        env: env.to_string(),
        steps,
        bridge_steps_per_s: steps as f64 / bridged,
        python_steps_per_s: steps as f64 / python,
        overhead: bridged / python - 1.0,
    })
}

/// The bridge report as a few lines.
pub fn format_bridge(r: &BridgeReport) -> String {
    format!(
        "{}: {} steps\n  through the bridge: {:.0} steps/s\n  the env's own loop in Python: {:.0} steps/s\n  bridge overhead: {:+.1}% of the env's own step time\n",
        r.env,
        r.steps,
        r.bridge_steps_per_s,
        r.python_steps_per_s,
        100.0 * r.overhead
    )
}
