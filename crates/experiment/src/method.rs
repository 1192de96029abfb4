//! The methods a pipeline compares: Demo-SCORE's variants and the paper's
//! baselines. Each knows what its policy trains on and which curation it
//! needs, so no stage matches on method names.

use demo_score_curate::{ClassifierKind, CurateConfig, Level, Scorer};
use serde::{Deserialize, Serialize};

/// A method of the comparison (report order).
#[derive(
    Debug,
    Clone,
    Copy,
    PartialEq,
    Eq,
    Hash,
    PartialOrd,
    Ord,
    Serialize,
    Deserialize,
    clap::ValueEnum,
)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The base policy on all demos.
    Base,
    /// Auto-IL: all demos plus every successful rollout.
    AutoIl,
    /// Return-conditioned policy: demos and every rollout, the success
    /// flag as an input, set to 1 when acting.
    Rcp,
    /// Each demo weighted by 1 / its mean training loss under the base policy.
    LossWeight,
    /// Algorithm 1: kept demos plus kept successful rollouts.
    DemoScore,
    /// Ablation: the kept demos alone.
    DemoScoreDemos,
    /// Chunk-level curation: training windows weighted by their keep flag.
    DemoScoreChunk,
    /// The trajectory classifier instead of the step classifier.
    DemoScoreTraj,
    /// The paper's ablation: one checkpoint (the last), a random 50/50 split.
    DemoScoreNoCv,
    /// Control: as many demos as Demo-SCORE keeps, drawn uniformly (seeded).
    Random,
    /// Control: as many demos as Demo-SCORE keeps, shortest first.
    Length,
    /// Upper bound on scripted data: exactly the demos of the strategies the
    /// task marks reliable for a learned policy (from their single-strategy
    /// success rates), from the strategy labels.
    Oracle,
    /// The paper's "rollouts needed" ablation: curated from a seeded
    /// subsample of 10 rollouts per checkpoint, then as `demo-score`.
    #[serde(rename = "demo-score-10")]
    #[value(name = "demo-score-10")]
    DemoScore10,
    /// When do rollouts help: kept demos + the last checkpoint's kept
    /// successful rollouts only.
    DemoScoreLastRollouts,
    /// When do rollouts help: kept demos + kept successful rollouts, the
    /// rollouts' frames at loss weight 0.25.
    DemoScoreLightRollouts,
    /// When do rollouts help: kept demos + the kept successful rollouts that
    /// score above the kept demos' median score.
    DemoScoreStrictRollouts,
    /// Curation signals: the demos bagged Demo-SCORE keeps.
    BaggedDemos,
    /// Curation signals: the demos rollout similarity ranks highest (as many
    /// as Demo-SCORE keeps).
    RolloutSimilarityDemos,
    /// Curation signals: the demos mutual information ranks highest (as many).
    MutualInfoDemos,
    /// Curation signals: the demos the base policy fits best (as many).
    PolicyLossDemos,
    /// Curation signals: the demos whose loss gradient best matches the
    /// successful-minus-failed rollouts' (as many).
    GradientSimilarityDemos,
    /// Chunk level: the training windows rollout similarity's frames rank
    /// highest (as many as Demo-SCORE's chunk level keeps).
    RolloutSimilarityChunk,
    /// Chunk level: the windows mutual information's frames rank highest.
    MutualInfoChunk,
    /// Chunk level: the windows the base policy fits best.
    PolicyLossChunk,
    /// Curation signals: the demos the scorers' rank average ranks highest (as many).
    EnsembleDemos,
    /// Curation signals: the keep set of the scorer `auto` chooses by the
    /// held-out rollouts (every demo when none is informative).
    AutoDemos,
    /// Control for the retraining itself: every demo, trained as the
    /// retrained methods are. With `retrain = "finetune"` it is the base
    /// fine-tuned on all its demos for the same steps (what fine-tuning gains
    /// whatever the set); from scratch, a second draw of base.
    AllDemos,
}

/// What a method's policy is trained on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TrainingData {
    /// Every demo (the base run is reused).
    AllDemos,
    /// Every demo plus every successful rollout.
    DemosAndSuccessfulRollouts,
    /// Every demo (flag 1) and every rollout (its label), success-conditioned.
    DemosAndRolloutsConditioned,
    /// Every demo, each weighted by its inverse training loss.
    LossWeightedDemos,
    /// The curation's `demos_plus_rollouts/`.
    KeptDemosAndRollouts,
    /// The curation's `demos/`.
    KeptDemos,
    /// Every demo, each training window weighted by the curation's keep flag.
    KeptWindows,
    /// A uniform draw of as many demos as the curation keeps.
    RandomDemos,
    /// The shortest demos, as many as the curation keeps.
    ShortestDemos,
    /// The demos of the task's reliable strategies.
    ReliableStrategyDemos,
    /// Kept demos + the last checkpoint's kept successful rollouts.
    KeptDemosAndLastRollouts,
    /// Kept demos + kept successful rollouts at a lower frame weight.
    KeptDemosAndLightRollouts,
    /// Kept demos + kept successful rollouts above the kept demos' median score.
    KeptDemosAndStrictRollouts,
}

/// A curation a method needs: one `curate/<name>/` folder each, shared by
/// the methods that need the same one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Curation {
    /// The configured curation, as given.
    Standard,
    /// At chunk level.
    Chunk,
    /// With the trajectory classifier.
    Trajectory,
    /// On the last checkpoint alone, without cross-validation.
    NoCrossVal,
    /// On a seeded subsample of 10 rollouts per checkpoint.
    TenRollouts,
    /// Decided by another scorer (`curate --scorer`).
    Scored(Scorer),
    /// Decided by another scorer's frame scores at chunk level.
    ScoredChunk(Scorer),
}

impl Curation {
    /// The folder under `curate/` (the name of the method that introduced it).
    pub fn dir_name(self) -> &'static str {
        match self {
            Curation::Standard => "demo-score",
            Curation::Chunk => "demo-score-chunk",
            Curation::Trajectory => "demo-score-traj",
            Curation::NoCrossVal => "demo-score-no-cv",
            Curation::TenRollouts => "demo-score-10",
            Curation::Scored(s) => match s {
                Scorer::DemoScore => "demo-score",
                Scorer::Bagged => "scorer-bagged",
                Scorer::RolloutSimilarity => "scorer-rollout-similarity",
                Scorer::MutualInfo => "scorer-mutual-info",
                Scorer::PolicyLoss => "scorer-policy-loss",
                Scorer::GradientSimilarity => "scorer-gradient-similarity",
                Scorer::Ensemble => "scorer-ensemble",
                Scorer::Length => "scorer-length",
                Scorer::Random => "scorer-random",
                Scorer::Auto => "scorer-auto",
            },
            Curation::ScoredChunk(s) => match s {
                Scorer::RolloutSimilarity => "scorer-rollout-similarity-chunk",
                Scorer::MutualInfo => "scorer-mutual-info-chunk",
                Scorer::PolicyLoss => "scorer-policy-loss-chunk",
                _ => "scorer-chunk",
            },
        }
    }

    /// The pipeline's curation config with this variant's change applied.
    pub fn config(self, base: &CurateConfig) -> CurateConfig {
        let mut c = base.clone();
        match self {
            Curation::Standard => {}
            Curation::Chunk => c.level = Level::Chunk,
            Curation::Trajectory => c.classifier = ClassifierKind::Trajectory,
            Curation::NoCrossVal => c.cross_val = false,
            Curation::TenRollouts => {}
            Curation::Scored(s) => c.scorer = s,
            Curation::ScoredChunk(s) => {
                c.scorer = s;
                c.level = Level::Chunk;
            }
        }
        c
    }

    /// Whether it trains on the last usable checkpoint's rollouts alone.
    pub fn last_checkpoint_only(self) -> bool {
        self == Curation::NoCrossVal
    }

    /// Rollouts per checkpoint it subsamples to, if it does.
    pub fn rollouts_per_checkpoint(self) -> Option<usize> {
        (self == Curation::TenRollouts).then_some(10)
    }
}

impl Method {
    /// Demo-SCORE's recommended output: the kept demos alone. Wherever
    /// curation had a signal and dropped demos, they trained better policies
    /// than the paper's kept demos + kept successful rollouts (`demo-score`,
    /// kept under the paper's name), and on average over our runs better
    /// than every lighter way of adding the rollouts; rollouts helped only
    /// where curation kept every demo or had no signal (docs/experiments.md,
    /// "when do rollouts help"). `curate`'s `demos/`
    /// (`demo_score_curate::TrainingSet::RECOMMENDED`).
    pub const RECOMMENDED: Method = Method::DemoScoreDemos;

    /// The line results pages carry beside a table with [`Method::RECOMMENDED`].
    pub fn recommended_note() -> String {
        format!(
            "`{}` (the kept demos alone) is Demo-SCORE's recommended output; `{}` is the paper's Algorithm 1 (kept demos + kept successful rollouts).",
            Method::RECOMMENDED,
            Method::DemoScore
        )
    }

    /// Every method, in report order.
    pub const ALL: [Method; 27] = [
        Method::Base,
        Method::AutoIl,
        Method::Rcp,
        Method::LossWeight,
        Method::DemoScore,
        Method::DemoScoreDemos,
        Method::DemoScoreChunk,
        Method::DemoScoreTraj,
        Method::DemoScoreNoCv,
        Method::Random,
        Method::Length,
        Method::Oracle,
        Method::DemoScore10,
        Method::DemoScoreLastRollouts,
        Method::DemoScoreLightRollouts,
        Method::DemoScoreStrictRollouts,
        Method::BaggedDemos,
        Method::RolloutSimilarityDemos,
        Method::MutualInfoDemos,
        Method::PolicyLossDemos,
        Method::GradientSimilarityDemos,
        Method::RolloutSimilarityChunk,
        Method::MutualInfoChunk,
        Method::PolicyLossChunk,
        Method::EnsembleDemos,
        Method::AutoDemos,
        Method::AllDemos,
    ];

    /// What a pipeline compares by default: the paper's methods and
    /// baselines with the random and length controls. Not `oracle` (it needs
    /// strategy labels: scripted demos only) nor the rollout studies
    /// (`demo-score-10` and the `*-rollouts` variants), which are asked for.
    pub fn defaults() -> Vec<Method> {
        Method::ALL
            .into_iter()
            .filter(|m| m.in_defaults())
            .collect()
    }

    fn in_defaults(self) -> bool {
        !matches!(
            self,
            Method::Oracle
                | Method::DemoScore10
                | Method::DemoScoreLastRollouts
                | Method::DemoScoreLightRollouts
                | Method::DemoScoreStrictRollouts
                | Method::BaggedDemos
                | Method::RolloutSimilarityDemos
                | Method::MutualInfoDemos
                | Method::PolicyLossDemos
                | Method::GradientSimilarityDemos
                | Method::RolloutSimilarityChunk
                | Method::MutualInfoChunk
                | Method::PolicyLossChunk
                | Method::EnsembleDemos
                | Method::AutoDemos
                | Method::AllDemos
        )
    }

    /// The name used in flags, files and tables (`auto-il`, `demo-score-no-cv`).
    pub fn name(self) -> &'static str {
        match self {
            Method::Base => "base",
            Method::AutoIl => "auto-il",
            Method::Rcp => "rcp",
            Method::LossWeight => "loss-weight",
            Method::DemoScore => "demo-score",
            Method::DemoScoreDemos => "demo-score-demos",
            Method::DemoScoreChunk => "demo-score-chunk",
            Method::DemoScoreTraj => "demo-score-traj",
            Method::DemoScoreNoCv => "demo-score-no-cv",
            Method::Random => "random",
            Method::Length => "length",
            Method::Oracle => "oracle",
            Method::DemoScore10 => "demo-score-10",
            Method::DemoScoreLastRollouts => "demo-score-last-rollouts",
            Method::DemoScoreLightRollouts => "demo-score-light-rollouts",
            Method::DemoScoreStrictRollouts => "demo-score-strict-rollouts",
            Method::BaggedDemos => "bagged-demos",
            Method::RolloutSimilarityDemos => "rollout-similarity-demos",
            Method::MutualInfoDemos => "mutual-info-demos",
            Method::PolicyLossDemos => "policy-loss-demos",
            Method::GradientSimilarityDemos => "gradient-similarity-demos",
            Method::RolloutSimilarityChunk => "rollout-similarity-chunk",
            Method::MutualInfoChunk => "mutual-info-chunk",
            Method::PolicyLossChunk => "policy-loss-chunk",
            Method::EnsembleDemos => "ensemble-demos",
            Method::AutoDemos => "auto-demos",
            Method::AllDemos => "all-demos",
        }
    }

    /// Parse a method name.
    pub fn parse(s: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == s)
    }

    /// What its policy trains on.
    pub fn training_data(self) -> TrainingData {
        match self {
            Method::Base | Method::AllDemos => TrainingData::AllDemos,
            Method::AutoIl => TrainingData::DemosAndSuccessfulRollouts,
            Method::Rcp => TrainingData::DemosAndRolloutsConditioned,
            Method::LossWeight => TrainingData::LossWeightedDemos,
            Method::DemoScore | Method::DemoScoreTraj | Method::DemoScoreNoCv => {
                TrainingData::KeptDemosAndRollouts
            }
            Method::DemoScoreDemos => TrainingData::KeptDemos,
            Method::DemoScoreChunk
            | Method::RolloutSimilarityChunk
            | Method::MutualInfoChunk
            | Method::PolicyLossChunk => TrainingData::KeptWindows,
            Method::Random => TrainingData::RandomDemos,
            Method::Length => TrainingData::ShortestDemos,
            Method::Oracle => TrainingData::ReliableStrategyDemos,
            Method::DemoScore10 => TrainingData::KeptDemosAndRollouts,
            Method::DemoScoreLastRollouts => TrainingData::KeptDemosAndLastRollouts,
            Method::DemoScoreLightRollouts => TrainingData::KeptDemosAndLightRollouts,
            Method::DemoScoreStrictRollouts => TrainingData::KeptDemosAndStrictRollouts,
            Method::BaggedDemos
            | Method::RolloutSimilarityDemos
            | Method::MutualInfoDemos
            | Method::PolicyLossDemos
            | Method::GradientSimilarityDemos
            | Method::EnsembleDemos
            | Method::AutoDemos => TrainingData::KeptDemos,
        }
    }

    /// The curation it needs, if any.
    pub fn curation(self) -> Option<Curation> {
        match self {
            // The controls take their demo count from Demo-SCORE's curation.
            Method::DemoScore
            | Method::DemoScoreDemos
            | Method::Random
            | Method::Length
            | Method::DemoScoreLastRollouts
            | Method::DemoScoreLightRollouts
            | Method::DemoScoreStrictRollouts => Some(Curation::Standard),
            Method::DemoScore10 => Some(Curation::TenRollouts),
            Method::DemoScoreChunk => Some(Curation::Chunk),
            Method::DemoScoreTraj => Some(Curation::Trajectory),
            Method::DemoScoreNoCv => Some(Curation::NoCrossVal),
            Method::BaggedDemos => Some(Curation::Scored(Scorer::Bagged)),
            Method::RolloutSimilarityDemos => Some(Curation::Scored(Scorer::RolloutSimilarity)),
            Method::MutualInfoDemos => Some(Curation::Scored(Scorer::MutualInfo)),
            Method::PolicyLossDemos => Some(Curation::Scored(Scorer::PolicyLoss)),
            Method::GradientSimilarityDemos => Some(Curation::Scored(Scorer::GradientSimilarity)),
            Method::RolloutSimilarityChunk => {
                Some(Curation::ScoredChunk(Scorer::RolloutSimilarity))
            }
            Method::MutualInfoChunk => Some(Curation::ScoredChunk(Scorer::MutualInfo)),
            Method::PolicyLossChunk => Some(Curation::ScoredChunk(Scorer::PolicyLoss)),
            Method::EnsembleDemos => Some(Curation::Scored(Scorer::Ensemble)),
            Method::AutoDemos => Some(Curation::Scored(Scorer::Auto)),
            Method::Base
            | Method::AutoIl
            | Method::Rcp
            | Method::LossWeight
            | Method::Oracle
            | Method::AllDemos => None,
        }
    }

    /// Whether its policy reads the success flag (it cannot be fine-tuned
    /// from the base network, which has no such input).
    pub fn success_conditioned(self) -> bool {
        self == Method::Rcp
    }

    /// Whether it is a Demo-SCORE variant (its keep counts are a curation's).
    pub fn curates(self) -> bool {
        matches!(
            self.training_data(),
            TrainingData::KeptDemos
                | TrainingData::KeptDemosAndRollouts
                | TrainingData::KeptWindows
                | TrainingData::KeptDemosAndLastRollouts
                | TrainingData::KeptDemosAndLightRollouts
                | TrainingData::KeptDemosAndStrictRollouts
        )
    }

    /// Whether it trains on a subset (or weighting) of the demos, so its
    /// keep counts say something.
    pub fn selects_demos(self) -> bool {
        !matches!(
            self.training_data(),
            TrainingData::AllDemos
                | TrainingData::DemosAndSuccessfulRollouts
                | TrainingData::DemosAndRolloutsConditioned
        )
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// How a retrained method's policy starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Retrain {
    /// From scratch (the paper).
    #[default]
    Scratch,
    /// From the base policy's last checkpoint.
    Finetune,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_serde_clap_and_parse() {
        use clap::ValueEnum;
        for m in Method::ALL {
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(json, format!("\"{}\"", m.name()));
            assert_eq!(Method::parse(m.name()), Some(m));
            assert_eq!(Method::from_str(m.name(), false), Ok(m));
        }
        assert_eq!(Method::parse("demo-score-xyz"), None);
    }

    #[test]
    fn variants_share_curations_where_the_paper_does() {
        assert_eq!(
            Method::DemoScore.curation(),
            Method::DemoScoreDemos.curation()
        );
        let base = CurateConfig::default();
        assert_eq!(Curation::Chunk.config(&base).level, Level::Chunk);
        assert!(!Curation::NoCrossVal.config(&base).cross_val);
        assert_eq!(Curation::Standard.config(&base), base);
        assert!(Method::ALL
            .iter()
            .all(|m| !m.curates() || m.curation().is_some()));
        assert_eq!(
            Method::Random.curation(),
            Some(Curation::Standard),
            "a control counts Demo-SCORE's keeps"
        );
        assert!(!Method::defaults().contains(&Method::Oracle));
    }
}
