//! Every option of `curate`, with the defaults of the authors' released code
//! (DESIGN.md §5). The whole struct is recorded in `scores.json`.

use demo_score_data::Dataset;
use serde::{Deserialize, Serialize};

/// Which classifier scores the states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClassifierKind {
    /// Per-state MLP; demo score = mean state probability.
    Step,
    /// Small transformer over the first `traj_steps` states; fixed threshold 0.5.
    Trajectory,
}

/// What is kept or dropped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Level {
    /// Keep or drop whole demos.
    Episode,
    /// Keep or drop policy training windows of `chunk_len` frames.
    Chunk,
}

/// Written as `{"kind": "gamma"}` or `{"kind": "fixed", "value": 0.5}`;
/// read from that, or from `"gamma"`, `"gamma-states"` or a number.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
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
    /// Lowest held-out BCE after refitting only the output bias on the
    /// held-out states: calibration-free, so a shift of success rate between
    /// checkpoints does not decide, but spread and ranking still do (step
    /// classifier; the trajectory classifier falls back to plain BCE).
    #[serde(rename = "loss-refit")]
    LossRefit,
}

/// Which kernels train the [8, 8] step classifier. Both compute the same
/// training up to float rounding; other shapes always run per state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Kernel {
    /// Sixteen states per SIMD lane group ([`crate::lanes`]), the fast path.
    #[default]
    Lanes,
    /// One state at a time ([`crate::mlp`]): the reference the lane kernels
    /// are checked and benchmarked against.
    PerState,
}

/// Which signal ranks the demos and decides the keep set ([`crate::scorers`]).
/// Every scorer writes the same outputs; `demo-score` is the paper's method
/// exactly, and the default.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default, Serialize, Deserialize,
)]
#[serde(rename_all = "kebab-case")]
pub enum Scorer {
    /// The paper's step classifier, thresholded at γ.
    #[default]
    DemoScore,
    /// `bags` Demo-SCORE classifiers, each on a stratified half of the
    /// training rollouts with its own seed: score = mean rank over bags,
    /// kept where the bags keep it at least `bag_keep_frequency` of the time.
    Bagged,
    /// Nearest-neighbour closeness to the successful rollouts' frames minus
    /// closeness to the failed ones' (CUPID's success-similarity baseline).
    RolloutSimilarity,
    /// DemInf's KSG estimate of each frame's contribution to I(state; action),
    /// from the demos alone.
    MutualInfo,
    /// The base policy's training loss on each demo, lower = better (a demo
    /// the policy cannot fit is often one it cannot imitate); needs the base
    /// checkpoint.
    PolicyLoss,
    /// QoQ/CUPID-style: each demo's sketched loss gradient against the mean
    /// gradient of the successful minus the failed training rollouts, through
    /// a ridge-regularised inverse of the demos' gradient covariance
    /// (`gradient_ridge`); needs the base checkpoint.
    GradientSimilarity,
    /// Shortest first: a null (curation scores often reduce to length).
    Length,
    /// A seeded random ranking: a null.
    Random,
    /// The rank average of demo-score, bagged, rollout-similarity and
    /// mutual-info ([`Scorer::is_candidate`]).
    Ensemble,
    /// The rule: the scorer whose ranking best predicts the held-out
    /// checkpoint's rollout outcomes, if its check is informative; else
    /// every demo ([`crate::scorers::choose`]).
    Auto,
}

impl Scorer {
    /// Every scorer that ranks demos itself, in the order they are compared
    /// (and ties broken); [`Scorer::Auto`] chooses among them.
    pub const ALL: [Scorer; 9] = [
        Scorer::DemoScore,
        Scorer::Bagged,
        Scorer::RolloutSimilarity,
        Scorer::MutualInfo,
        Scorer::PolicyLoss,
        Scorer::GradientSimilarity,
        Scorer::Ensemble,
        Scorer::Length,
        Scorer::Random,
    ];

    /// Its name as the command line and `scores.json` spell it.
    pub fn name(self) -> &'static str {
        match self {
            Scorer::DemoScore => "demo-score",
            Scorer::Bagged => "bagged",
            Scorer::RolloutSimilarity => "rollout-similarity",
            Scorer::MutualInfo => "mutual-info",
            Scorer::PolicyLoss => "policy-loss",
            Scorer::GradientSimilarity => "gradient-similarity",
            Scorer::Length => "length",
            Scorer::Random => "random",
            Scorer::Ensemble => "ensemble",
            Scorer::Auto => "auto",
        }
    }

    /// Parse [`Scorer::name`].
    pub fn parse(s: &str) -> Option<Scorer> {
        Scorer::ALL
            .into_iter()
            .chain([Scorer::Auto])
            .find(|k| k.name() == s)
    }

    /// A null: never chosen by [`Scorer::Auto`], there to measure against.
    pub fn is_null(self) -> bool {
        matches!(self, Scorer::Length | Scorer::Random)
    }

    /// One that `auto` may choose and the ensemble averages: not a null, and
    /// not a policy scorer. On the 25 gap-reach units the policy scorers'
    /// held-out checks were informative (mean lower bounds 0.48–0.73) while
    /// they ranked the demos near chance (gradient similarity 0.49–0.57),
    /// so as candidates they changed `auto`'s keep set on 5 units, each for
    /// the worse, and the ensemble's on 4 (docs/experiments.md, 2026-12-25):
    /// a rollout's loss or gradient predicts its outcome without saying which
    /// demos a policy can imitate. They are computed and compared, not chosen.
    pub fn is_candidate(self) -> bool {
        !self.is_null() && !self.needs_policy()
    }

    /// Reads the base policy (its checkpoint), not only demos and rollouts.
    pub fn needs_policy(self) -> bool {
        matches!(self, Scorer::PolicyLoss | Scorer::GradientSimilarity)
    }
}

/// The tagged form [`Threshold`] is written in.
#[derive(Deserialize)]
#[serde(rename_all = "kebab-case", tag = "kind", content = "value")]
enum TaggedThreshold {
    Gamma,
    GammaStates,
    Fixed(f32),
}

#[derive(Deserialize)]
#[serde(untagged)]
enum AnyThreshold {
    Tagged(TaggedThreshold),
    Name(String),
    Value(f32),
}

impl<'de> Deserialize<'de> for Threshold {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        match AnyThreshold::deserialize(d)? {
            AnyThreshold::Tagged(TaggedThreshold::Gamma) => Ok(Threshold::Gamma),
            AnyThreshold::Tagged(TaggedThreshold::GammaStates) => Ok(Threshold::GammaStates),
            AnyThreshold::Tagged(TaggedThreshold::Fixed(v)) | AnyThreshold::Value(v) => {
                Ok(Threshold::Fixed(v))
            }
            AnyThreshold::Name(s) => Threshold::parse(&s).ok_or_else(|| {
                serde::de::Error::custom(format!(
                    "threshold {s:?}: expected \"gamma\", \"gamma-states\" or a number"
                ))
            }),
        }
    }
}

impl Threshold {
    /// `gamma`, `gamma-states` or a finite number.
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

/// Every field has a default, so a config file names only what it changes;
/// an unknown field is an error (a typo must not silently keep a default).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CurateConfig {
    /// Feature keys concatenated into the classifier input (default: the
    /// format's state key, e.g. `observation.state`).
    pub features: Vec<String>,
    /// The same features' keys in the rollout sets, where they are named
    /// differently there (robomimic demos, LeRobot rollouts: `obs/state` vs
    /// `observation.state`); empty = the same keys as `features`.
    #[serde(default)]
    pub rollout_features: Vec<String>,
    /// Standardise each input dim with mean/std fitted on the training rollouts.
    pub normalize: bool,
    /// Step or trajectory classifier.
    pub classifier: ClassifierKind,
    /// Hidden layer sizes of the step classifier (the authors' [8, 8]).
    pub hidden: Vec<usize>,
    /// Dropout between hidden layers, in [0, 1).
    pub dropout: f32,
    /// AdamW learning rate.
    pub lr: f32,
    /// AdamW decoupled weight decay.
    pub weight_decay: f32,
    /// States per training batch.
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
    /// Keep whole demos or training windows.
    pub level: Level,
    /// Chunk level: the policy's training window length.
    pub chunk_len: usize,
    /// How γ is set.
    pub threshold: Threshold,
    /// Keep the top fraction of demos by score instead of thresholding.
    pub keep_fraction: Option<f32>,
    /// Trajectory classifier: number of leading steps it sees.
    pub traj_steps: usize,
    /// Trajectory classifier: rollouts per batch.
    pub traj_batch: usize,
    /// Seeds initialisation, batches and the no-cross-validation split.
    pub seed: u64,
    /// Worker threads for training candidates concurrently (0 = all cores).
    pub threads: usize,
    /// The step classifier's kernels (results agree to float rounding).
    #[serde(default)]
    pub kernel: Kernel,
    /// What a curation whose verdict is *no signal* keeps.
    #[serde(default)]
    pub on_no_signal: OnNoSignal,
    /// Curations on subsamples of the rollouts that measure the keep set's
    /// stability ([`crate::stability`]); 0 = none (each costs a curation).
    #[serde(default)]
    pub stability: usize,
    /// Share of every rollout set each stability subsample keeps, in (0, 1).
    #[serde(default = "default_stability_fraction")]
    pub stability_fraction: f32,
    /// Which scorer decides the keep set (`demo-score`, the paper's, by default).
    #[serde(default)]
    pub scorer: Scorer,
    /// Score the demos with every scorer, side by side in `scores.json` and
    /// the report, whichever one decides (the other scorers cost seconds,
    /// `bagged` `bags` curations).
    #[serde(default)]
    pub compare_scorers: bool,
    /// `bagged`: classifiers, each on its own half of the training rollouts.
    #[serde(default = "default_bags")]
    pub bags: usize,
    /// `bagged`: a demo is kept when at least this share of the bags keep it.
    #[serde(default = "default_bag_keep_frequency")]
    pub bag_keep_frequency: f32,
    /// `bagged`: which bags the keep frequency counts.
    #[serde(default)]
    pub bag_pool: BagPool,
    /// `bagged`: the share of each training rollout set's successes and of
    /// its failures each bag trains on (0.5: half, the default).
    #[serde(default = "default_bag_fraction")]
    pub bag_fraction: f32,
    /// `gradient-similarity`: the ridge term λ, in units of the demos'
    /// mean gradient variance per sketch dimension (0 = the plain inverse,
    /// reported close to random on diffusion policies; large, the default
    /// 100, ≈ plain inner products).
    #[serde(default = "default_gradient_ridge")]
    pub gradient_ridge: f64,
    /// `gradient-similarity`: dimensions of the gradient sketch.
    #[serde(default = "default_gradient_dims")]
    pub gradient_dims: usize,
    /// The policy scorers: training windows per episode each gradient reads
    /// (spread evenly over the episode).
    #[serde(default = "default_probe_windows")]
    pub probe_windows: usize,
    /// The policy scorers: draws of the training noise each frame's loss and
    /// each window's gradient average.
    #[serde(default = "default_loss_draws")]
    pub loss_draws: usize,
}

/// Large: close to plain inner products, which ranked the demos better than
/// a whitened inverse on the synthetic ground truth (AUROC 0.83 at 100
/// against 0.66 at 1 and 0.57 at 10⁻⁴) and on gap-reach `few-unreliable`
/// seed 0 (65% of `narrow` kept at 100, 75% at 1, 80% at 0.01), as reported
/// for diffusion policies (docs/experiments.md, 2026-12-25).
fn default_gradient_ridge() -> f64 {
    100.0
}

fn default_gradient_dims() -> usize {
    512
}

fn default_probe_windows() -> usize {
    128
}

fn default_loss_draws() -> usize {
    4
}

/// Which bags a bagged keep frequency counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BagPool {
    /// Every bag.
    #[default]
    All,
    /// The bags whose own held-out verdict is informative; every demo is
    /// kept where fewer than half of the bags are (a bag without signal
    /// keeps a draw around its γ: at π ≥ 0.9 over all 8 bags, two such
    /// bags kept gap-reach `even` seed 2 from keeping any demo).
    Informative,
}

impl BagPool {
    /// Its name as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            BagPool::All => "all",
            BagPool::Informative => "informative",
        }
    }
}

fn default_bag_fraction() -> f32 {
    0.5
}

fn default_bags() -> usize {
    8
}

fn default_bag_keep_frequency() -> f32 {
    0.5
}

fn default_stability_fraction() -> f32 {
    0.8
}

/// What a curation keeps when its chosen classifier has no signal (held-out
/// skill ≤ 0 or AUROC indistinguishable from chance): its scores then differ
/// by noise around γ, and the keep set is a random draw. With
/// `keep-all-unless-informative`, also when the signal is only *weak*.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnNoSignal {
    /// The paper's rule regardless: the demos above γ, with a warning.
    #[default]
    Threshold,
    /// Every demo and every successful rollout: without signal, nothing is
    /// known to be worth dropping (on gap-reach `all-reliable`, where the
    /// paper's rule kept no demo on 2 of 5 seeds, docs/experiments.md).
    KeepAll,
    /// Every demo and every successful rollout unless the verdict is
    /// *informative*. On the recorded runs whose verdict was weak or no
    /// signal, the thresholded keep set landed anywhere from −96 to +31
    /// points against base (a draw, right or wrong for no reason the user
    /// can check), and on both ALOHA units at or below it; every demo is
    /// base's own training set, never below it (docs/experiments.md,
    /// 2026-12-24). What `curate` and the Python package do unless told
    /// otherwise ([`OnNoSignal::RECOMMENDED`]).
    KeepAllUnlessInformative,
}

impl OnNoSignal {
    /// The default of `curate` and `demo_score.curate`. The library's
    /// [`CurateConfig::default`] stays the paper's rule, which the recorded
    /// benchmark runs were made with.
    pub const RECOMMENDED: OnNoSignal = OnNoSignal::KeepAllUnlessInformative;

    /// Whether a curation with this verdict keeps everything.
    pub fn keeps_all(self, verdict: crate::signal::Verdict) -> bool {
        use crate::signal::Verdict;
        match self {
            OnNoSignal::Threshold => false,
            OnNoSignal::KeepAll => verdict == Verdict::NoSignal,
            OnNoSignal::KeepAllUnlessInformative => verdict != Verdict::Informative,
        }
    }

    /// Its name as the command line spells it.
    pub fn name(self) -> &'static str {
        match self {
            OnNoSignal::Threshold => "threshold",
            OnNoSignal::KeepAll => "keep-all",
            OnNoSignal::KeepAllUnlessInformative => "keep-all-unless-informative",
        }
    }
}

impl Default for CurateConfig {
    fn default() -> Self {
        CurateConfig {
            features: Vec::new(),
            rollout_features: Vec::new(),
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
            kernel: Kernel::Lanes,
            on_no_signal: OnNoSignal::Threshold,
            stability: 0,
            stability_fraction: default_stability_fraction(),
            scorer: Scorer::DemoScore,
            compare_scorers: false,
            bags: default_bags(),
            bag_keep_frequency: default_bag_keep_frequency(),
            bag_pool: BagPool::All,
            bag_fraction: default_bag_fraction(),
            gradient_ridge: default_gradient_ridge(),
            gradient_dims: default_gradient_dims(),
            probe_windows: default_probe_windows(),
            loss_draws: default_loss_draws(),
        }
    }
}

/// A [`CurateConfig`] field out of its range: the message names the field
/// as the command line spells it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct ConfigError {
    /// The option, e.g. `--lr` (the TOML key is the same without dashes).
    pub field: &'static str,
    /// What is wrong with it.
    pub message: String,
}

fn check(
    ok: bool,
    field: &'static str,
    message: impl FnOnce() -> String,
) -> Result<(), ConfigError> {
    if ok {
        Ok(())
    } else {
        Err(ConfigError {
            field,
            message: message(),
        })
    }
}

impl CurateConfig {
    /// Check every field's range, so that no run starts on a value that
    /// would train nothing, divide by zero or silently mean something else.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(
            self.stability_fraction > 0.0 && self.stability_fraction < 1.0,
            "--stability-fraction",
            || format!("must lie in (0, 1), got {}", self.stability_fraction),
        )?;
        check(
            self.gradient_ridge.is_finite() && self.gradient_ridge >= 0.0,
            "--gradient-ridge",
            || format!("must be a finite number ≥ 0, got {}", self.gradient_ridge),
        )?;
        check(self.gradient_dims >= 2, "--gradient-dims", || {
            format!(
                "a sketch needs at least 2 dimensions, got {}",
                self.gradient_dims
            )
        })?;
        check(self.probe_windows >= 1, "--probe-windows", || {
            "must be at least 1".into()
        })?;
        check(self.loss_draws >= 1, "--loss-draws", || {
            "must be at least 1".into()
        })?;
        check(
            self.bag_fraction > 0.0 && self.bag_fraction < 1.0,
            "--bag-fraction",
            || format!("must lie in (0, 1), got {}", self.bag_fraction),
        )?;
        check(self.bags >= 2, "--bags", || {
            format!("bagging needs at least 2 bags, got {}", self.bags)
        })?;
        check(
            self.bag_keep_frequency > 0.0 && self.bag_keep_frequency <= 1.0,
            "--bag-keep-frequency",
            || format!("must lie in (0, 1], got {}", self.bag_keep_frequency),
        )?;
        check(
            (self.scorer == Scorer::DemoScore && !self.compare_scorers) || self.cross_val,
            "--scorer",
            || {
                "the other scorers are checked on the held-out checkpoint's rollouts: they need cross-validation (drop --no-cross-val)".into()
            },
        )?;
        check(
            self.scorer == Scorer::DemoScore || self.level == Level::Episode,
            "--scorer",
            || {
                format!(
                    "{} keeps whole demos; chunk-level keeping (--level chunk) is demo-score's alone so far",
                    self.scorer.name()
                )
            },
        )?;
        check(
            !self.hidden.is_empty() && !self.hidden.contains(&0),
            "--hidden",
            || "give one or more positive layer sizes, e.g. 8,8".into(),
        )?;
        check((0.0..1.0).contains(&self.dropout), "--dropout", || {
            format!("must be in [0, 1), got {}", self.dropout)
        })?;
        check(self.lr > 0.0 && self.lr.is_finite(), "--lr", || {
            format!("must be positive, got {}", self.lr)
        })?;
        check(
            self.weight_decay >= 0.0 && self.weight_decay.is_finite(),
            "--weight-decay",
            || format!("must be 0 or more, got {}", self.weight_decay),
        )?;
        check(
            self.success_weight > 0.0 && self.success_weight.is_finite(),
            "--success-weight",
            || {
                format!(
                    "must be positive (1 weighs successes and failures alike), got {}",
                    self.success_weight
                )
            },
        )?;
        for (field, v) in [
            ("--batch", self.batch),
            ("--chunk-len", self.chunk_len),
            ("--traj-steps", self.traj_steps),
            ("traj_batch", self.traj_batch),
            ("--epochs", self.epochs.unwrap_or(1)),
        ] {
            check(v > 0, field, || "must be positive".into())?;
        }
        if let Some(f) = self.keep_fraction {
            check(f > 0.0 && f <= 1.0, "--keep-fraction", || {
                format!("must be in (0, 1], got {f}")
            })?;
        }
        if let Threshold::Fixed(g) = self.threshold {
            check((0.0..=1.0).contains(&g), "--threshold", || {
                format!("a fixed γ is a probability in [0, 1], got {g}")
            })?;
        }
        check(
            cfg!(feature = "trajectory") || self.classifier != ClassifierKind::Trajectory,
            "--classifier",
            || crate::engine::TRAJECTORY_MISSING.into(),
        )?;
        check(
            !self.features.iter().any(|f| f.is_empty()),
            "--features",
            || "a feature key is empty".into(),
        )?;
        check(
            !self.rollout_features.iter().any(|f| f.is_empty()),
            "--rollout-features",
            || "a feature key is empty".into(),
        )?;
        check(
            self.rollout_features.is_empty() || !self.features.is_empty(),
            "--rollout-features",
            || "name the demos' features too (--features): the two lists pair up key by key".into(),
        )?;
        check(
            self.rollout_features.is_empty() || self.rollout_features.len() == self.features.len(),
            "--rollout-features",
            || {
                format!(
                    "{} keys, but --features has {}: the two lists pair up key by key",
                    self.rollout_features.len(),
                    self.features.len()
                )
            },
        )?;
        Ok(())
    }

    /// The demos' feature keys: `features`, else the format's state key.
    pub fn demo_keys(&self, demos: &Dataset) -> Vec<String> {
        if self.features.is_empty() {
            vec![demos.format.default_state_key().to_string()]
        } else {
            self.features.clone()
        }
    }

    /// A rollout set's feature keys: `rollout_features`, else the demos'.
    pub fn rollout_keys(&self, demos: &Dataset) -> Vec<String> {
        if self.rollout_features.is_empty() {
            self.demo_keys(demos)
        } else {
            self.rollout_features.clone()
        }
    }

    /// Training epochs, defaults filled in.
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
