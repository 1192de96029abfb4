//! Choosing among candidate classifiers: what each candidate reports, and
//! the held-out criteria (BCE, AUROC) both the step and the trajectory
//! classifier select by. Its own module so `engine` and `traj` share it
//! without depending on each other.

use serde::Serialize;

/// A progress report from a training candidate (called from worker threads).
#[derive(Debug, Clone, Copy)]
pub struct Progress {
    /// Which candidate (training checkpoint, in order).
    pub candidate: usize,
    /// Epochs done.
    pub epoch: usize,
    /// Epochs in all.
    pub epochs: usize,
    /// Held-out BCE after this epoch.
    pub val_loss: f64,
}

/// One candidate classifier: what it trained on and how the held-out
/// rollouts judged it.
#[derive(Debug, Clone, Serialize)]
pub struct CandidateReport {
    /// Index of the training rollout set (checkpoint order).
    pub checkpoint: usize,
    /// The rollout set's name.
    pub name: String,
    /// Rollouts it trained on.
    pub train_rollouts: usize,
    /// States it trained on.
    pub train_states: usize,
    /// Successful rollouts among them.
    pub train_successes: usize,
    /// 1-based epoch chosen by the held-out rollouts (lowest loss, or
    /// highest AUROC with `select = auc`).
    pub best_epoch: usize,
    /// Held-out BCE at `best_epoch`.
    pub best_loss: f64,
    /// Held-out AUROC at `best_epoch` (of state probabilities; of rollout
    /// probabilities for the trajectory classifier), computed only with
    /// `select = auc`.
    pub best_auc: Option<f64>,
    /// Held-out loss after every epoch.
    pub curve: Vec<f64>,
}

/// What selection minimises for one epoch: 1 − AUROC when it was computed
/// (`select = auc`), else the held-out BCE.
pub(crate) fn held_out_criterion(loss: f64, auc: Option<f64>) -> f64 {
    auc.map_or(loss, |a| 1.0 - a)
}

/// Area under the ROC curve of `scores` for `labels` ≥ 0.5 against the rest
/// (Mann–Whitney, ties counted half); 0.5 when either class is missing.
pub fn auroc(scores: &[f32], labels: &[f32]) -> f64 {
    let mut order: Vec<usize> = (0..scores.len()).collect();
    order.sort_unstable_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    let positives = labels.iter().filter(|&&y| y >= 0.5).count() as f64;
    let negatives = labels.len() as f64 - positives;
    if positives == 0.0 || negatives == 0.0 {
        return 0.5;
    }
    // Sum of the positives' ranks, tied scores sharing their mean rank.
    let mut rank_sum = 0f64;
    let mut i = 0;
    while i < order.len() {
        let mut j = i + 1;
        while j < order.len() && scores[order[j]] == scores[order[i]] {
            j += 1;
        }
        let mean_rank = (i + j + 1) as f64 / 2.0;
        let tied_positives = order[i..j].iter().filter(|&&k| labels[k] >= 0.5).count();
        rank_sum += mean_rank * tied_positives as f64;
        i = j;
    }
    (rank_sum - positives * (positives + 1.0) / 2.0) / (positives * negatives)
}

/// Held-out BCE after refitting only the output bias on the held-out states:
/// min over b of mean BCE(σ(z + b), y). A classifier is then not charged for
/// the held-out checkpoint's different success rate (a shift of the base
/// rate moves the best bias, not the ranking), only for how well its logits
/// separate and spread. Newton's method on the one-dimensional convex loss.
pub fn bias_refit_bce(logits: &[f32], labels: &[f32]) -> f64 {
    let n = logits.len().max(1) as f64;
    let loss = |b: f64| -> f64 {
        logits
            .iter()
            .zip(labels)
            .map(|(&z, &y)| {
                let t = z as f64 + b;
                // BCE with logits, stably: max(t, 0) − t·y + ln(1 + e^−|t|).
                t.max(0.0) - t * y as f64 + (-t.abs()).exp().ln_1p()
            })
            .sum::<f64>()
            / n
    };
    let mut b = 0.0f64;
    for _ in 0..20 {
        let (mut g, mut h) = (0.0f64, 0.0f64);
        for (&z, &y) in logits.iter().zip(labels) {
            let p = 1.0 / (1.0 + (-(z as f64 + b)).exp());
            g += p - y as f64;
            h += p * (1.0 - p);
        }
        if h <= 1e-12 {
            break;
        }
        let step = g / h;
        b -= step.clamp(-5.0, 5.0);
        if step.abs() < 1e-9 {
            break;
        }
    }
    loss(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refitting_the_bias_forgives_a_base_rate_shift_only() {
        // Perfectly ranked logits, shifted far off: plain BCE is poor, the
        // refit one is as good as the unshifted.
        let labels: Vec<f32> = (0..100).map(|i| (i % 2) as f32).collect();
        let good: Vec<f32> = labels
            .iter()
            .map(|&y| if y > 0.5 { 2.0 } else { -2.0 })
            .collect();
        let shifted: Vec<f32> = good.iter().map(|z| z - 3.0).collect();
        let refit_good = bias_refit_bce(&good, &labels);
        assert!((bias_refit_bce(&shifted, &labels) - refit_good).abs() < 1e-6);
        // A constant logit refits to the base rate's BCE (ln 2 here).
        let flat = vec![-4.0f32; 100];
        assert!((bias_refit_bce(&flat, &labels) - std::f64::consts::LN_2).abs() < 1e-6);
        assert!(refit_good < 0.2);
    }
}
