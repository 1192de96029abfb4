//! Scripted demonstrations: `demo-score collect`. Runs each strategy's script
//! on distinct seeds, keeps only successful episodes (as the ACT/ALOHA
//! recorders do), and labels every episode with its strategy.

use crate::SimError;
use demo_score_data::{Dataset, Format};

use crate::runner::{self, EpisodePlan};

/// `name[=count]` items of `--strategy`.
#[derive(Debug, Clone, PartialEq)]
pub struct StrategyCount {
    /// The strategy.
    pub name: String,
    /// Its demo count, if given.
    pub count: Option<usize>,
}

/// Parse `wide=50,narrow=50` (counts optional).
pub fn parse_strategies(s: &str) -> Result<Vec<StrategyCount>, SimError> {
    s.split(',')
        .filter(|p| !p.trim().is_empty())
        .map(|p| match p.split_once('=') {
            Some((n, c)) => c
                .trim()
                .parse()
                .map(|c| StrategyCount {
                    name: n.trim().into(),
                    count: Some(c),
                })
                .map_err(|_| {
                    SimError::bad(format!(
                        "--strategy: {p:?}: count must be a non-negative integer"
                    ))
                }),
            None => Ok(StrategyCount {
                name: p.trim().into(),
                count: None,
            }),
        })
        .collect()
}

/// Demo counts per strategy: explicit counts, the rest of `episodes` split evenly.
pub fn resolve_counts(
    items: &[StrategyCount],
    episodes: Option<usize>,
) -> Result<Vec<(String, usize)>, SimError> {
    let fixed: usize = items.iter().filter_map(|i| i.count).sum();
    let open = items.iter().filter(|i| i.count.is_none()).count();
    let rest = match (episodes, open) {
        (_, 0) => 0,
        (Some(n), _) if n >= fixed => n - fixed,
        (Some(n), _) => {
            return Err(SimError::bad(format!(
                "--episodes {n} is fewer than the {fixed} demos the counts ask for"
            )))
        }
        (None, _) => {
            return Err(SimError::bad(
                "give a count for every strategy (name=COUNT) or --episodes",
            ))
        }
    };
    let mut out = Vec::new();
    let mut k = 0;
    for i in items {
        let c = i.count.unwrap_or_else(|| {
            let share = rest / open + usize::from(k < rest % open);
            k += 1;
            share
        });
        out.push((i.name.clone(), c));
    }
    if let (Some(n), 0) = (episodes, open) {
        if n != fixed {
            return Err(SimError::bad(format!(
                "--episodes {n} disagrees with the strategy counts, which sum to {fixed}"
            )));
        }
    }
    Ok(out)
}

/// Collect `counts` successful scripted demos of `task`, seeds starting at `seed`.
pub fn collect(
    task: &str,
    counts: &[(String, usize)],
    seed: u64,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<Dataset, SimError> {
    let env = crate::try_make_env(task)?;
    let spec = env.spec();
    for (name, _) in counts {
        if crate::make_script(task, name, 0.0).is_none() {
            let known: Vec<&str> = crate::tasks()
                .into_iter()
                .find(|t| t.name == task)
                .map(|t| t.strategies.iter().map(|s| s.name).collect())
                .unwrap_or_default();
            return Err(SimError::bad(format!(
                "task {task} has no strategy {name:?}; it has: {}",
                known.join(", ")
            )));
        }
    }
    let features = runner::features(&spec);
    let mut out = Dataset::new(Format::LeRobot, features.clone());
    out.fps = Some(spec.fps);
    let mut next_seed = seed;
    let total: usize = counts.iter().map(|c| c.1).sum();
    for (name, count) in counts {
        let mut kept = Vec::new();
        let mut attempts = 0;
        while kept.len() < *count {
            let need = count - kept.len();
            let plans: Vec<EpisodePlan> = (0..need)
                .map(|i| EpisodePlan {
                    seed: next_seed + i as u64,
                    strategy: Some(name.clone()),
                })
                .collect();
            next_seed += need as u64;
            attempts += need;
            let make = |_: &EpisodePlan| {
                (
                    crate::try_make_env(task).unwrap_or_else(|e| {
                        Box::new(crate::python_env::FailedEnv::new(spec.clone(), e))
                    }),
                    crate::make_script(task, name, 0.0).expect("checked above"),
                )
            };
            let done_before = out.episodes.len() + kept.len();
            let ds = runner::run(features.clone(), spec.fps, &plans, &make, &|d, _| {
                progress(done_before + d, total)
            })?
            .complete()?;
            kept.extend(ds.episodes.into_iter().filter(|e| e.success == Some(1.0)));
            if attempts > 20 * count + 100 {
                return Err(SimError::runtime(format!(
                    "strategy {name}: only {} of {attempts} scripted episodes succeeded",
                    kept.len()
                )));
            }
        }
        out.episodes.extend(kept);
    }
    for (i, ep) in out.episodes.iter_mut().enumerate() {
        ep.source_index = i as i64;
        ep.task = Some(task.to_string());
    }
    Ok(out)
}

/// Hold each episode's last frame (observations, action, reward, flags)
/// until it is `len` frames long, as ACT records its sim episodes (the
/// episode runs its full length after the task is done; ACT's loader stacks
/// episodes, so they must all have one length). Refuses an episode already
/// longer than `len`.
pub fn pad_to(mut ds: Dataset, len: usize) -> Result<Dataset, SimError> {
    for ep in &mut ds.episodes {
        if ep.len > len {
            return Err(SimError::bad(format!(
                "--episode-len {len}: episode {} already has {} frames",
                ep.source_index, ep.len
            )));
        }
        if ep.len == 0 {
            continue;
        }
        for spec in &ds.features {
            if let Some(v) = ep.features.get_mut(&spec.key) {
                let last = v[v.len() - spec.dims..].to_vec();
                for _ in ep.len..len {
                    v.extend_from_slice(&last);
                }
            }
        }
        ep.len = len;
    }
    Ok(ds)
}

/// The one length ACT's loader needs (`utils.get_norm_stats` stacks every
/// episode): its recorded length for the tasks it records (ALOHA insertion
/// 400 frames), else the longest episode's, and never shorter than that.
pub fn act_episode_len(ds: &Dataset, task: &str) -> usize {
    let longest = ds.episodes.iter().map(|e| e.len).max().unwrap_or(0);
    let recorded = if task == crate::aloha::NAME { 400 } else { 0 };
    longest.max(recorded)
}

/// Rename features from the dataset's own format's conventions to `format`'s
/// (robomimic: `obs/*`, `actions`, `rewards`; ALOHA: `observations/qpos`,
/// `action`; LeRobot's are the data model's).
pub fn for_format(mut ds: Dataset, format: Format) -> Dataset {
    // From the dataset's own format's names (LeRobot's for what we collect).
    let from = ds.format;
    let rename = |k: &str| {
        demo_score_data::keys::from_lerobot(&demo_score_data::keys::to_lerobot(k, from), format)
    };
    for f in &mut ds.features {
        f.key = rename(&f.key);
    }
    for ep in &mut ds.episodes {
        ep.features = std::mem::take(&mut ep.features)
            .into_iter()
            .map(|(k, v)| (rename(&k), v))
            .collect();
    }
    if format == Format::Robomimic && !ds.attrs.contains_key("env_args") {
        // robomimic reads the env's name from `data@env_args`; type 2 is its
        // gym type. It builds the env only for rollouts during training,
        // which our simulator cannot serve: train with rollouts disabled.
        let task = ds
            .episodes
            .first()
            .and_then(|e| e.task.clone())
            .unwrap_or_default();
        ds.attrs.insert(
            "env_args".into(),
            serde_json::json!({"env_name": task, "type": 2, "env_kwargs": {}}).to_string(),
        );
    }
    ds.format = format;
    ds
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn padding_holds_the_last_frame() {
        use demo_score_data::{Episode, FeatureSpec};
        let mut ds = Dataset::new(Format::LeRobot, vec![FeatureSpec::new("action", 2)]);
        let mut ep = Episode {
            len: 2,
            ..Default::default()
        };
        ep.features
            .insert("action".into(), vec![1.0, 2.0, 3.0, 4.0]);
        ds.episodes.push(ep);
        let p = pad_to(ds.clone(), 4).unwrap();
        assert_eq!(p.episodes[0].len, 4);
        assert_eq!(
            p.episodes[0].features["action"],
            [1.0, 2.0, 3.0, 4.0, 3.0, 4.0, 3.0, 4.0]
        );
        p.validate().unwrap();
        assert!(pad_to(ds, 1)
            .unwrap_err()
            .to_string()
            .contains("already has 2 frames"));
    }

    #[test]
    fn formats_get_their_trainers_names() {
        use demo_score_data::{Episode, FeatureSpec};
        let mut ds = Dataset::new(
            Format::LeRobot,
            vec![
                FeatureSpec::new(demo_score_data::keys::STATE, 2),
                FeatureSpec::new("observation.velocity", 2),
            ],
        );
        let mut ep = Episode {
            len: 1,
            task: Some("gap-reach".into()),
            ..Default::default()
        };
        ep.features
            .insert(demo_score_data::keys::STATE.into(), vec![0.0; 2]);
        ep.features
            .insert("observation.velocity".into(), vec![0.0; 2]);
        ds.episodes.push(ep);
        let aloha = for_format(ds.clone(), Format::Aloha);
        let keys: Vec<&str> = aloha.features.iter().map(|f| f.key.as_str()).collect();
        assert_eq!(keys, ["observations/qpos", "observations/qvel"]);
        let rm = for_format(ds, Format::Robomimic);
        let env: serde_json::Value = serde_json::from_str(&rm.attrs["env_args"]).unwrap();
        assert_eq!(env["env_name"], "gap-reach");
        assert_eq!(env["type"], 2);
    }

    #[test]
    fn strategy_counts() {
        let items = parse_strategies("wide=3,narrow").unwrap();
        assert_eq!(
            resolve_counts(&items, Some(10)).unwrap(),
            vec![("wide".into(), 3), ("narrow".into(), 7)]
        );
        let items = parse_strategies("wide,narrow,wide-loop").unwrap();
        assert_eq!(
            resolve_counts(&items, Some(10))
                .unwrap()
                .iter()
                .map(|c| c.1)
                .collect::<Vec<_>>(),
            vec![4, 3, 3]
        );
        assert!(resolve_counts(&parse_strategies("wide=3").unwrap(), Some(4)).is_err());
        assert!(parse_strategies("wide=x").is_err());
    }

    #[test]
    fn collects_labelled_successful_demos_deterministically() {
        let counts = vec![("wide".to_string(), 3), ("narrow".to_string(), 2)];
        let a = collect("gap-reach", &counts, 5, &|_, _| {}).unwrap();
        let b = collect("gap-reach", &counts, 5, &|_, _| {}).unwrap();
        assert_eq!(a, b);
        assert_eq!(a.episodes.len(), 5);
        assert!(a.episodes.iter().all(|e| e.success == Some(1.0)));
        assert_eq!(
            a.episodes
                .iter()
                .filter(|e| e.strategy.as_deref() == Some("narrow"))
                .count(),
            2
        );
        a.validate().unwrap();
        assert!(
            collect("gap-reach", &[("diagonal".into(), 1)], 0, &|_, _| {})
                .unwrap_err()
                .to_string()
                .contains("wide-loop")
        );
    }
}

/// Rollouts of a *stand-in* for a policy trained on a strategy mixture: each
/// episode follows one strategy, drawn in proportion to `mixture`, executed by
/// its script with Gaussian action noise σ = `noise` (imitation error). Until
/// demo-score trains its own policies, this is how the quick demo gets
/// checkpoint rollouts; labels are the environment's own success flags.
pub fn stand_in_rollouts(
    task: &str,
    mixture: &[(String, usize)],
    noise: f32,
    episodes: usize,
    seed: u64,
    checkpoint: &str,
) -> Result<Dataset, SimError> {
    // The real reason when there is no env (MuJoCo missing, a Python env's
    // import error), not "unknown task".
    let env = crate::try_make_env(task)?;
    let spec = env.spec();
    let total: usize = mixture.iter().map(|m| m.1).sum();
    if total == 0 {
        return Err(SimError::bad("empty strategy mixture"));
    }
    let mut rng = crate::rng::Rng::salted(seed, crate::rng::SIM_STREAM);
    let plans: Vec<EpisodePlan> = (0..episodes)
        .map(|i| {
            let mut pick = (rng.next_u64() % total as u64) as usize;
            let mut k = 0;
            while pick >= mixture[k].1 {
                pick -= mixture[k].1;
                k += 1;
            }
            EpisodePlan {
                seed: seed.wrapping_mul(1_000_003).wrapping_add(i as u64),
                strategy: Some(mixture[k].0.clone()),
            }
        })
        .collect();
    let make = |p: &EpisodePlan| {
        let name = p.strategy.as_deref().unwrap_or("");
        (
            crate::try_make_env(task)
                .unwrap_or_else(|e| Box::new(crate::python_env::FailedEnv::new(spec.clone(), e))),
            crate::make_script(task, name, noise).expect("strategy from the mixture"),
        )
    };
    let mut ds =
        runner::run(runner::features(&spec), spec.fps, &plans, &make, &|_, _| {})?.complete()?;
    for ep in &mut ds.episodes {
        ep.checkpoint = Some(checkpoint.to_string());
        ep.task = Some(task.to_string());
    }
    Ok(ds)
}

#[cfg(test)]
mod stand_in_tests {
    use super::*;

    #[test]
    fn stand_in_rollouts_fail_more_on_the_narrow_strategy() {
        let mix = vec![("wide".to_string(), 1), ("narrow".to_string(), 1)];
        let ds = stand_in_rollouts("gap-reach", &mix, 0.3, 200, 1, "c0").unwrap();
        let rate = |s: &str| {
            let eps: Vec<_> = ds
                .episodes
                .iter()
                .filter(|e| e.strategy.as_deref() == Some(s))
                .collect();
            eps.iter().filter(|e| e.success == Some(1.0)).count() as f32 / eps.len() as f32
        };
        assert!(
            rate("wide") > rate("narrow") + 0.3,
            "wide {} narrow {}",
            rate("wide"),
            rate("narrow")
        );
        assert!(ds
            .episodes
            .iter()
            .all(|e| e.checkpoint.as_deref() == Some("c0")));
        assert_eq!(
            ds,
            stand_in_rollouts("gap-reach", &mix, 0.3, 200, 1, "c0").unwrap(),
            "deterministic"
        );
    }
}
