//! `demo-score bench sim`: environment throughput (1 and 2 threads) and each
//! strategy's success rate, scripted and under action noise.

use std::time::Instant;

use demo_score_sim::runner::rollout;
use rayon::prelude::*;
use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct SimBenchReport {
    pub task: String,
    pub steps_per_s_1_thread: f64,
    pub steps_per_s_2_threads: f64,
    /// (strategy, action noise σ, success rate, episodes)
    pub success: Vec<(String, f32, f32, usize)>,
}

fn steps_per_s(task: &str, strategy: &str, episodes: usize, threads: usize) -> Result<f64, String> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| e.to_string())?;
    let t = Instant::now();
    let steps: usize = pool.install(|| {
        (0..episodes)
            .into_par_iter()
            .map(|i| {
                let mut env = demo_score_sim::make_env(task).expect("known task");
                let mut pol =
                    demo_score_sim::make_script(task, strategy, 0.1).expect("known strategy");
                rollout(env.as_mut(), pol.as_mut(), i as u64).len
            })
            .sum()
    });
    Ok(steps as f64 / t.elapsed().as_secs_f64())
}

pub fn run(task: &str, episodes: usize, noises: &[f32]) -> Result<SimBenchReport, String> {
    let info = demo_score_sim::tasks()
        .into_iter()
        .find(|t| t.name == task)
        .ok_or_else(|| format!("unknown task {task:?}"))?;
    let first = info.strategies[0].name;
    let s1 = steps_per_s(task, first, episodes * 10, 1)?;
    let s2 = steps_per_s(task, first, episodes * 10, 2)?;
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
        success,
    })
}

pub fn format_report(r: &SimBenchReport) -> String {
    let mut s = format!("{}: {:.2} M env steps/s on 1 thread, {:.2} M on 2 (scripted policy, including recording)\n", r.task, r.steps_per_s_1_thread / 1e6, r.steps_per_s_2_threads / 1e6);
    s += &format!(
        "{:<12} {:>8} {:>9} {:>9}\n",
        "strategy", "noise σ", "success", "episodes"
    );
    for (name, noise, rate, n) in &r.success {
        s += &format!("{name:<12} {noise:>8.2} {:>8.1}% {n:>9}\n", rate * 100.0);
    }
    s
}
