//! Are the rollouts enough? Checked before anything trains, from the labels
//! alone: outcomes per checkpoint, both outcomes present, success rates, and
//! what to collect more of.
//!
//! A classifier of "state from a successful rollout" learns from the minority
//! outcome: with a handful of successes (or failures) in a checkpoint its
//! candidate is noise, and a checkpoint with one outcome cannot train or
//! validate one at all. The paper rolls out 10–100 episodes per checkpoint.

use serde::{Deserialize, Serialize};

use crate::engine::RolloutSet;

/// Fewer episodes of the minority outcome than this in a set is "few".
/// Measured on ALOHA insertion (`docs/experiments.md`, rollouts needed):
/// subsamples of 10, 25, 50 and 75 of a run's 100 rollouts per checkpoint
/// (minority outcome 2–44 per set) moved the keep set between draws, some
/// inverting it; the full set, with at least 25 of each outcome everywhere,
/// separated the strategies. It was 10, the paper's smallest setting.
pub const FEW_OUTCOMES: usize = 25;

/// One rollout set's outcomes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SetOutcomes {
    /// The set's name.
    pub name: String,
    /// Rollouts.
    pub episodes: usize,
    /// Rollouts labelled successful (label ≥ 0.5).
    pub successes: usize,
    /// Rollouts without a label.
    pub unlabelled: usize,
}

impl SetOutcomes {
    /// Labelled failures.
    pub fn failures(&self) -> usize {
        self.episodes - self.successes - self.unlabelled
    }
}

/// The outcome counts of every set, and advice where they fall short.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Readiness {
    /// Per set, in the order given (held-out set last).
    pub sets: Vec<SetOutcomes>,
    /// What to collect more of; empty when the rollouts look enough.
    pub advice: Vec<String>,
}

/// Count the outcomes of `sets` and say what is missing.
pub fn check(sets: &[RolloutSet]) -> Readiness {
    let mut out = Vec::new();
    let mut advice = Vec::new();
    for s in sets {
        let unlabelled = s
            .data
            .episodes
            .iter()
            .filter(|e| e.success.is_none())
            .count();
        let successes = s
            .data
            .episodes
            .iter()
            .filter(|e| e.success.is_some_and(|l| l >= 0.5))
            .count();
        let o = SetOutcomes {
            name: s.name.clone(),
            episodes: s.data.episodes.len(),
            successes,
            unlabelled,
        };
        let (ok, fail) = (o.successes, o.failures());
        if unlabelled > 0 {
            advice.push(format!(
                "{}: {unlabelled} of {} rollouts have no success label (use next.success, --success-reward or --labels)",
                o.name, o.episodes
            ));
        } else if ok == 0 || fail == 0 {
            advice.push(format!(
                "{}: all {} rollouts {}; a checkpoint needs both outcomes to train or validate a classifier: roll out {} checkpoint",
                o.name,
                o.episodes,
                if ok == 0 { "failed" } else { "succeeded" },
                if ok == 0 { "a later (better)" } else { "an earlier (worse)" }
            ));
        } else if ok.min(fail) < FEW_OUTCOMES {
            let (n, what) = if ok < fail {
                (ok, "successes")
            } else {
                (fail, "failures")
            };
            advice.push(format!(
                "{}: only {n} {what} in {} rollouts; the classifier learns from the minority outcome, so collect more rollouts of this checkpoint (at least {FEW_OUTCOMES} {what}: with fewer, keep sets moved between draws of rollouts on ALOHA insertion)",
                o.name, o.episodes
            ));
        }
        out.push(o);
    }
    Readiness { sets: out, advice }
}

impl Readiness {
    /// One line per set, then the advice.
    pub fn lines(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .sets
            .iter()
            .map(|s| {
                format!(
                    "  {}: {} rollouts, {} succeeded, {} failed ({:.0}% success)",
                    s.name,
                    s.episodes,
                    s.successes,
                    s.failures(),
                    100.0 * s.successes as f64 / s.episodes.max(1) as f64
                )
            })
            .collect();
        v.extend(self.advice.iter().map(|a| format!("advice: {a}")));
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use demo_score_data::{Dataset, Episode, Format};

    fn set(labels: &[Option<f32>]) -> Dataset {
        let mut d = Dataset::new(Format::LeRobot, vec![]);
        d.episodes = labels
            .iter()
            .enumerate()
            .map(|(i, &l)| Episode {
                source_index: i as i64,
                len: 1,
                success: l,
                ..Default::default()
            })
            .collect();
        d
    }

    #[test]
    fn advice_names_what_to_collect() {
        let enough = set(&[[Some(1.0); 30], [Some(0.0); 30]].concat());
        let few = set(&[vec![Some(1.0); 3], vec![Some(0.0); 30]].concat());
        let none = set(&[Some(0.0); 20]);
        let unlabelled = set(&[Some(1.0), None]);
        let named = |n: &str, d: &'_ Dataset| -> (String, Dataset) { (n.to_string(), d.clone()) };
        let all = [
            named("c0", &enough),
            named("c1", &few),
            named("c2", &none),
            named("c3", &unlabelled),
        ];
        let sets: Vec<RolloutSet> = all
            .iter()
            .map(|(n, d)| RolloutSet {
                name: n.clone(),
                data: d,
            })
            .collect();
        let r = check(&sets);
        assert_eq!(r.sets[1].successes, 3);
        assert_eq!(r.sets[1].failures(), 30);
        assert_eq!(r.advice.len(), 3, "{:?}", r.advice);
        assert!(
            r.advice[0].starts_with("c1: only 3 successes"),
            "{:?}",
            r.advice
        );
        assert!(
            r.advice[1].contains("c2: all 20 rollouts failed") && r.advice[1].contains("later")
        );
        assert!(r.advice[2].contains("c3: 1 of 2 rollouts have no success label"));
        assert_eq!(r.lines().len(), 7);
    }
}
