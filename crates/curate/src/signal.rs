//! Whether the chosen classifier knows anything: its held-out BCE against a
//! constant at the held-out success rate (skill), its held-out AUROC with a
//! 90% interval from a bootstrap over held-out rollouts (states within one
//! rollout are not independent, so rollouts are the unit), and a verdict.
//!
//! A classifier no better than a constant keeps demos by noise around γ;
//! held-out BCE alone cannot tell, since a nearly untrained classifier can win
//! the selection when the checkpoints' success rates differ.

use serde::{Deserialize, Serialize};

use crate::rng::Rng;
use crate::selection::auroc;

/// What the held-out rollouts say about the chosen classifier.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Verdict {
    /// It ranks held-out successes above failures clearly (AUROC interval
    /// above 0.6) and beats a constant in BCE.
    Informative,
    /// Some signal, not clearly enough: read the keep set with care.
    Weak,
    /// Indistinguishable from chance (AUROC interval reaching 0.5, or under
    /// 1% skill with AUROC under 0.6): the keep set is noise.
    NoSignal,
}

impl Verdict {
    /// Its name as printed and recorded.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Informative => "informative",
            Verdict::Weak => "weak",
            Verdict::NoSignal => "no signal",
        }
    }
}

/// The chosen classifier on the held-out rollouts.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Signal {
    /// Held-out rollouts it was measured on.
    pub held_out_rollouts: usize,
    /// Held-out success rate (per state; per rollout for the trajectory classifier).
    pub held_out_success_rate: f64,
    /// Its mean BCE on the held-out states.
    pub held_out_bce: f64,
    /// The BCE of predicting `held_out_success_rate` everywhere.
    pub constant_bce: f64,
    /// 1 − held_out_bce / constant_bce: 0 for a constant, 1 for a perfect classifier.
    pub skill: f64,
    /// Held-out AUROC.
    pub auroc: f64,
    /// 90% bootstrap interval of `auroc`, resampling held-out rollouts.
    pub auroc_ci90: (f64, f64),
    /// The verdict.
    pub verdict: Verdict,
}

/// Bootstrap resamples of the held-out rollouts.
const RESAMPLES: usize = 300;

/// The 90% bootstrap interval of the AUROC of `probs` against `labels`,
/// resampling whole rollouts (`offsets[r]..offsets[r + 1]`): the states of
/// one rollout are not independent.
pub(crate) fn auroc_ci90(
    probs: &[f32],
    labels: &[f32],
    offsets: &[usize],
    rng: &mut Rng,
) -> (f64, f64) {
    let rollouts = offsets.len().saturating_sub(1);
    let mut boot: Vec<f64> = (0..RESAMPLES)
        .map(|_| {
            let (mut p, mut y) = (
                Vec::with_capacity(probs.len()),
                Vec::with_capacity(probs.len()),
            );
            for _ in 0..rollouts {
                let r = rng.below(rollouts);
                p.extend_from_slice(&probs[offsets[r]..offsets[r + 1]]);
                y.extend_from_slice(&labels[offsets[r]..offsets[r + 1]]);
            }
            auroc(&p, &y)
        })
        .collect();
    boot.sort_by(f64::total_cmp);
    let at = |q: f64| {
        boot.get(((boot.len().max(1) - 1) as f64 * q).round() as usize)
            .copied()
            .unwrap_or(0.5)
    };
    (at(0.05), at(0.95))
}

fn bce(p: f64, y: f64) -> f64 {
    let p = p.clamp(1e-7, 1.0 - 1e-7);
    -(y * p.ln() + (1.0 - y) * (1.0 - p).ln())
}

/// Measure `probs` against `labels` (per state), whose rollouts are
/// `offsets[r]..offsets[r + 1]`; `seed` fixes the bootstrap.
pub fn measure(probs: &[f32], labels: &[f32], offsets: &[usize], seed: u64) -> Signal {
    let n = labels.len().max(1) as f64;
    let rate = labels.iter().map(|&y| y as f64).sum::<f64>() / n;
    let held_out_bce = probs
        .iter()
        .zip(labels)
        .map(|(&p, &y)| bce(p as f64, y as f64))
        .sum::<f64>()
        / n;
    let constant_bce = labels.iter().map(|&y| bce(rate, y as f64)).sum::<f64>() / n;
    let skill = if constant_bce > 0.0 {
        1.0 - held_out_bce / constant_bce
    } else {
        0.0
    };
    let auc = auroc(probs, labels);
    let rollouts = offsets.len().saturating_sub(1);
    let ci = auroc_ci90(probs, labels, offsets, &mut Rng::derive(seed, 0x0051_67A1));
    let verdict = if ci.0 <= 0.5 || (skill < 0.01 && auc < 0.6) {
        Verdict::NoSignal
    } else if ci.0 >= 0.6 && skill > 0.0 {
        Verdict::Informative
    } else {
        Verdict::Weak
    };
    Signal {
        held_out_rollouts: rollouts,
        held_out_success_rate: rate,
        held_out_bce,
        constant_bce,
        skill,
        auroc: auc,
        auroc_ci90: ci,
        verdict,
    }
}

impl Signal {
    /// One line for a terminal: the verdict and the figures behind it.
    pub fn line(&self) -> String {
        format!(
            "signal: {} — skill {:.3} against a constant at the held-out success rate {:.2} (BCE {:.4} vs {:.4}); held-out AUROC {:.3} [90% {:.3}, {:.3}] over {} rollouts",
            self.verdict.name(),
            self.skill,
            self.held_out_success_rate,
            self.held_out_bce,
            self.constant_bce,
            self.auroc,
            self.auroc_ci90.0,
            self.auroc_ci90.1,
            self.held_out_rollouts
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_perfect_ranker_is_informative_and_a_constant_has_no_signal() {
        // 20 rollouts of 5 states; the even ones succeed.
        let offsets: Vec<usize> = (0..=20).map(|r| r * 5).collect();
        let labels: Vec<f32> = (0..100).map(|i| ((i / 5) % 2 == 0) as u8 as f32).collect();
        let good: Vec<f32> = labels
            .iter()
            .map(|&y| if y > 0.5 { 0.8 } else { 0.2 })
            .collect();
        let s = measure(&good, &labels, &offsets, 0);
        assert_eq!(s.verdict, Verdict::Informative, "{s:?}");
        assert!(s.skill > 0.5 && (s.auroc - 1.0).abs() < 1e-12);
        let flat = vec![0.5f32; 100];
        let s = measure(&flat, &labels, &offsets, 0);
        assert_eq!(s.verdict, Verdict::NoSignal, "{s:?}");
        assert!(s.skill.abs() < 1e-9);
    }
}
