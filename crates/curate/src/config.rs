//! Every option of `curate`, with the defaults of the authors' released code
//! (DESIGN.md §5). The whole struct is recorded in `scores.json`.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClassifierKind {
    /// Per-state MLP; demo score = mean state probability.
    Step,
    /// Small transformer over the first `traj_steps` states; fixed threshold 0.5.
    Trajectory,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    /// Keep or drop whole demos.
    Episode,
    /// Keep or drop policy training windows of `chunk_len` frames.
    Chunk,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind", content = "value")]
pub enum Threshold {
    /// γ = mean over the classifier's training rollouts of each rollout's mean probability.
    Gamma,
    /// γ = mean probability over all states of the training rollouts (the paper's wording).
    GammaStates,
    /// A fixed γ.
    Fixed(f32),
}

/// How the held-out rollouts pick a candidate's epoch and the candidate itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Selection {
    /// Lowest held-out BCE (the paper's rule).
    #[default]
    Loss,
    /// Highest held-out AUROC of state probabilities (the trajectory
    /// classifier: of rollout probabilities). Ranking only, so a classifier is
    /// not penalised for the held-out checkpoint's different success rate.
    Auc,
}

impl Threshold {
    pub fn parse(s: &str) -> Option<Threshold> {
        match s {
            "gamma" => Some(Threshold::Gamma),
            "gamma-states" => Some(Threshold::GammaStates),
            v => v
                .parse::<f32>()
                .ok()
                .filter(|x| x.is_finite())
                .map(Threshold::Fixed),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CurateConfig {
    /// Feature keys concatenated into the classifier input (default: the
    /// format's state key, e.g. `observation.state`).
    pub features: Vec<String>,
    /// Standardise each input dim with mean/std fitted on the training rollouts.
    pub normalize: bool,
    pub classifier: ClassifierKind,
    pub hidden: Vec<usize>,
    pub dropout: f32,
    pub lr: f32,
    pub weight_decay: f32,
    pub batch: usize,
    /// Training epochs; `None` = 3000 (step) or 300 (trajectory).
    pub epochs: Option<usize>,
    /// Successful states count this many times as much as failed ones
    /// (state weight = label + 1/(ratio − 1); 4 gives the authors' label + 1/3).
    pub success_weight: f32,
    /// false = the paper's ablation: one checkpoint, random 50/50 rollout split.
    pub cross_val: bool,
    /// What the held-out rollouts minimise or maximise when choosing
    /// (checkpoint, epoch); absent in configs written before it existed.
    #[serde(default)]
    pub select: Selection,
    pub level: Level,
    pub chunk_len: usize,
    pub threshold: Threshold,
    /// Keep the top fraction of demos by score instead of thresholding.
    pub keep_fraction: Option<f32>,
    /// Trajectory classifier: number of leading steps it sees.
    pub traj_steps: usize,
    pub traj_batch: usize,
    pub seed: u64,
    /// Worker threads for training candidates concurrently (0 = all cores).
    pub threads: usize,
}

impl Default for CurateConfig {
    fn default() -> Self {
        CurateConfig {
            features: Vec::new(),
            normalize: false,
            classifier: ClassifierKind::Step,
            hidden: vec![8, 8],
            dropout: 0.3,
            lr: 1e-4,
            weight_decay: 0.1,
            batch: 1024,
            epochs: None,
            success_weight: 4.0,
            cross_val: true,
            select: Selection::Loss,
            level: Level::Episode,
            chunk_len: 16,
            threshold: Threshold::Gamma,
            keep_fraction: None,
            traj_steps: 100,
            traj_batch: 32,
            seed: 0,
            threads: 0,
        }
    }
}

impl CurateConfig {
    pub fn epochs(&self) -> usize {
        self.epochs.unwrap_or(match self.classifier {
            ClassifierKind::Step => 3000,
            ClassifierKind::Trajectory => 300,
        })
    }

    /// Per-state loss weight for a (soft) success label.
    pub fn state_weight(&self, label: f32) -> f32 {
        if self.success_weight > 1.0 {
            label + 1.0 / (self.success_weight - 1.0)
        } else {
            1.0
        }
    }
}
