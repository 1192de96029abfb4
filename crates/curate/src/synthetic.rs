//! Synthetic ground truth for testing and demonstrating the method without a
//! simulator: demos from a few strategies (Gaussian trajectory families) and
//! rollouts at several checkpoints whose failure rate depends on the strategy
//! the policy happened to follow, and whose state distribution drifts from
//! checkpoint to checkpoint.
//!
//! A strategy is a mean path through state space; a rollout that follows it
//! fails with the strategy's failure rate, and a failing rollout visibly leaves
//! the path (as a dropped peg would). Early checkpoints are noisier.

use demo_score_data::{Dataset, Episode, FeatureSpec, Format};

use crate::rng::Rng;

/// One synthetic strategy.
#[derive(Debug, Clone)]
pub struct Strategy {
    /// Its label.
    pub name: String,
    /// Number of demos of this strategy.
    pub demos: usize,
    /// Probability that a rollout following this strategy succeeds.
    pub success_rate: f32,
}

/// Synthetic demos and rollouts whose ground truth is known: which strategy succeeds how often.
#[derive(Debug, Clone)]
pub struct SyntheticConfig {
    /// The strategies.
    pub strategies: Vec<Strategy>,
    /// State width.
    pub state_dims: usize,
    /// Frames per episode.
    pub episode_len: usize,
    /// Rollout sets (checkpoints).
    pub checkpoints: usize,
    /// Rollouts per checkpoint.
    pub rollouts_per_checkpoint: usize,
    /// The seed.
    pub seed: u64,
}

impl SyntheticConfig {
    /// One reliable and one unreliable strategy, 4 checkpoints.
    pub fn two_strategies(seed: u64) -> Self {
        SyntheticConfig {
            strategies: vec![
                Strategy {
                    name: "reliable".into(),
                    demos: 30,
                    success_rate: 0.9,
                },
                Strategy {
                    name: "unreliable".into(),
                    demos: 30,
                    success_rate: 0.15,
                },
            ],
            state_dims: 4,
            episode_len: 40,
            checkpoints: 4,
            rollouts_per_checkpoint: 40,
            seed,
        }
    }
}

fn mean_path(strategy: usize, t: usize, len: usize, dims: usize, out: &mut [f32]) {
    let phase = t as f32 / len as f32;
    for (d, o) in out.iter_mut().enumerate().take(dims) {
        let centre = if d == 0 {
            1.2 * (strategy as f32 - 0.5) * 2.0
        } else {
            0.0
        };
        let swing =
            0.6 * (std::f32::consts::TAU * phase + d as f32 * 0.7 + strategy as f32 * 1.3).sin();
        *o = centre + swing;
    }
}

fn episode(
    strategy: usize,
    cfg: &SyntheticConfig,
    noise: f32,
    drift: f32,
    fail_at: Option<usize>,
    rng: &mut Rng,
) -> Vec<f32> {
    let (len, dims) = (cfg.episode_len, cfg.state_dims);
    let mut v = vec![0f32; len * dims];
    for t in 0..len {
        let row = &mut v[t * dims..(t + 1) * dims];
        mean_path(strategy, t, len, dims, row);
        for (d, x) in row.iter_mut().enumerate() {
            *x += noise * rng.normal();
            if d == 1 {
                *x += drift;
            }
        }
        if let Some(tf) = fail_at {
            if t >= tf && dims > 2 {
                row[2] += 3.0 * (t - tf) as f32 / len as f32 + 0.5;
            }
        }
    }
    v
}

/// (demos, rollout sets in checkpoint order). Strategy labels are stored on every episode.
pub fn generate(cfg: &SyntheticConfig) -> (Dataset, Vec<Dataset>) {
    let key = demo_score_data::keys::STATE.to_string();
    let mut rng = Rng::new(cfg.seed);
    let mut demos = Dataset::new(
        Format::LeRobot,
        vec![FeatureSpec::new(key.clone(), cfg.state_dims)],
    );
    demos.fps = Some(50.0);
    let mut id = 0;
    for (s, strat) in cfg.strategies.iter().enumerate() {
        for _ in 0..strat.demos {
            let mut ep = Episode {
                source_index: id,
                len: cfg.episode_len,
                strategy: Some(strat.name.clone()),
                task: Some("synthetic".into()),
                ..Default::default()
            };
            ep.features
                .insert(key.clone(), episode(s, cfg, 0.15, 0.0, None, &mut rng));
            demos.episodes.push(ep);
            id += 1;
        }
    }
    let total: usize = cfg.strategies.iter().map(|s| s.demos).sum();
    let mut sets = Vec::new();
    for c in 0..cfg.checkpoints {
        let mut set = Dataset::new(
            Format::LeRobot,
            vec![FeatureSpec::new(key.clone(), cfg.state_dims)],
        );
        set.fps = Some(50.0);
        let late = c as f32 / (cfg.checkpoints.max(2) - 1) as f32;
        let noise = 0.35 - 0.2 * late;
        let drift = 0.3 * (1.0 - late);
        for r in 0..cfg.rollouts_per_checkpoint {
            // The policy follows each strategy in proportion to its share of the demos.
            let mut pick = rng.below(total.max(1));
            let mut s = 0;
            while s + 1 < cfg.strategies.len() && pick >= cfg.strategies[s].demos {
                pick -= cfg.strategies[s].demos;
                s += 1;
            }
            let success = rng.uniform() < cfg.strategies[s].success_rate;
            let fail_at =
                (!success).then(|| cfg.episode_len / 3 + rng.below(cfg.episode_len / 3 + 1));
            let mut ep = Episode {
                source_index: r as i64,
                len: cfg.episode_len,
                strategy: Some(cfg.strategies[s].name.clone()),
                checkpoint: Some(format!("checkpoint-{c}")),
                success: Some(if success { 1.0 } else { 0.0 }),
                task: Some("synthetic".into()),
                ..Default::default()
            };
            ep.features.insert(
                key.clone(),
                episode(s, cfg, noise, drift, fail_at, &mut rng),
            );
            set.episodes.push(ep);
        }
        sets.push(set);
    }
    (demos, sets)
}
