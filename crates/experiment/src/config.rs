//! A pipeline run's configuration (`RUN.toml`): every field documented, with
//! defaults, validated before anything runs. Recorded whole in `run.json`.

use std::path::{Path, PathBuf};

use demo_score_curate::CurateConfig;
use demo_score_policy::PolicyConfig;
use serde::{Deserialize, Deserializer, Serialize};

use crate::error::{Error, Result};
use crate::method::{Method, Retrain};

/// A run's configuration (`--config RUN.toml`; the CLI's flags override it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineConfig {
    /// The simulated task: a built-in one (`demo-score tasks` lists them) or
    /// your own Python environment, `gym:ID` or `python:MODULE:FACTORY`
    /// (then `demos` are yours and `env` says how to read it).
    pub task: String,
    /// For a Python environment: how to read its observations and success
    /// (the `[env]` table; the fields of `eval --env-config`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub env: Option<demo_score_sim::python_env::EnvConfig>,
    /// Existing demos (any format); when absent, `mixture` is collected.
    pub demos: Option<PathBuf>,
    /// Scripted demos to collect: `NAME=COUNT,...`.
    pub mixture: String,
    /// Policy class: `diffusion` or `act`.
    pub policy: String,
    /// The class's preset: `cpu`, `resmlp` (diffusion) or `paper`.
    pub preset: String,
    /// A whole policy config, replacing `policy`/`preset` (the `config`
    /// object of a checkpoint's config.json).
    pub policy_config: Option<PolicyConfig>,
    /// Training steps of the base policy and of every retrained policy.
    pub steps: usize,
    /// Evenly spaced base checkpoints to roll out (at least 2).
    pub checkpoints: usize,
    /// Rollouts per checkpoint.
    pub rollouts: usize,
    /// Evaluation episodes per method (the same seeds for every method).
    pub eval_episodes: usize,
    /// Seeds demos, training, rollouts, curation and evaluation.
    pub seed: u64,
    /// The methods to compare.
    pub methods: Vec<Method>,
    /// How retrained policies start.
    pub retrain: Retrain,
    /// Training steps of every retrained policy (default: `steps`). With
    /// `retrain = "finetune"`, a fraction of them fine-tunes the base policy.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub retrain_steps: Option<usize>,
    /// Demo-SCORE's options (the `[curate]` table; `demo-score curate`'s
    /// flags without dashes). Each variant applies its own change on top.
    #[serde(deserialize_with = "curate_table")]
    pub curate: CurateConfig,
    /// LibTorch threads for training (rollouts use one per worker).
    pub threads: usize,
    /// Policy input features (default: the task's; ALOHA adds the peg and
    /// socket poses, `observation.environment_state`, to the joint state).
    /// Given, they are also what curation's classifiers read, unless
    /// `[curate]` names its own `features`.
    pub obs: Vec<String>,
    /// Override the preset's batch size.
    pub batch: Option<usize>,
    /// Override the preset's learning rate.
    pub lr: Option<f64>,
    /// Override the preset's warm-up steps.
    pub warmup_steps: Option<usize>,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            task: "gap-reach".into(),
            env: None,
            demos: None,
            mixture: "wide=40,wide-loop=30,narrow=30".into(),
            policy: "diffusion".into(),
            preset: "cpu".into(),
            policy_config: None,
            steps: 3000,
            checkpoints: 4,
            rollouts: 60,
            eval_episodes: 200,
            seed: 0,
            methods: Method::defaults(),
            retrain: Retrain::Scratch,
            retrain_steps: None,
            curate: CurateConfig::default(),
            threads: 2,
            obs: Vec::new(),
            batch: None,
            lr: None,
            warmup_steps: None,
        }
    }
}

/// The `[curate]` table; the list of flags earlier versions took is refused
/// with the form that replaces it.
fn curate_table<'de, D: Deserializer<'de>>(d: D) -> std::result::Result<CurateConfig, D::Error> {
    struct V;
    impl<'de> serde::de::Visitor<'de> for V {
        type Value = CurateConfig;
        fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            f.write_str("a [curate] table of curate options")
        }
        fn visit_seq<A: serde::de::SeqAccess<'de>>(
            self,
            _: A,
        ) -> std::result::Result<CurateConfig, A::Error> {
            Err(serde::de::Error::custom(
                "`curate` is a table of options now, not a list of flags: replace \
                 `curate = [\"--epochs\", \"3000\", \"--select\", \"auc\"]` with\n\
                 [curate]\nepochs = 3000\nselect = \"auc\"",
            ))
        }
        fn visit_map<A: serde::de::MapAccess<'de>>(
            self,
            map: A,
        ) -> std::result::Result<CurateConfig, A::Error> {
            CurateConfig::deserialize(serde::de::value::MapAccessDeserializer::new(map))
        }
    }
    d.deserialize_any(V)
}

impl PipelineConfig {
    /// Read a RUN.toml (bad input names the file).
    pub fn from_toml_file(path: &Path) -> Result<PipelineConfig> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| Error::bad(format!("{}: {e}", path.display())))?;
        toml::from_str(&text).map_err(|e| Error::bad(format!("{}: {e}", path.display())))
    }

    /// Check the config before anything runs.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::bad(m));
        if self.checkpoints < 2 {
            return bad("checkpoints: Demo-SCORE needs at least 2 (one to train on, the last to cross-validate)".into());
        }
        for (name, v) in [
            ("steps", self.steps),
            ("rollouts", self.rollouts),
            ("eval_episodes", self.eval_episodes),
        ] {
            if v == 0 {
                return bad(format!("{name} must be positive"));
            }
        }
        if self.retrain_steps == Some(0) {
            return bad("retrain_steps must be positive".into());
        }
        if self.checkpoints > self.steps {
            return bad(format!(
                "checkpoints ({}) cannot exceed steps ({})",
                self.checkpoints, self.steps
            ));
        }
        if self.methods.is_empty() {
            return bad("methods: give at least one".into());
        }
        let python = demo_score_sim::python_env::is_python_task(&self.task);
        if let Some(env) = &self.env {
            if !python {
                return bad(format!(
                    "env: is for Python environments (gym:ID, python:MODULE:FACTORY), not task {}",
                    self.task
                ));
            }
            env.validate()
                .map_err(|e| Error::bad(format!("env: {e}")))?;
        }
        if python && self.demos.is_none() {
            return bad(format!(
                "task {} is your own Python environment: give its demos (`demos`, --demos DIR); \
                 scripted demos can be collected only for the built-in tasks",
                self.task
            ));
        }
        if python && self.methods.contains(&Method::Oracle) {
            return bad(format!(
                "methods: oracle needs the strategy labels of a built-in task's scripted demos, \
                 which task {} has not",
                self.task
            ));
        }
        if let Some(lr) = self.lr {
            if !(lr > 0.0 && lr.is_finite()) {
                return bad(format!("lr must be positive, got {lr}"));
            }
        }
        if self.batch == Some(0) {
            return bad("batch must be positive".into());
        }
        if self.policy_config.is_none() {
            PolicyConfig::preset(&self.policy, &self.preset)?;
        }
        if self.curate.seed != 0 && self.curate.seed != self.seed {
            return bad(format!(
                "curate.seed = {}: the pipeline's `seed` ({}) seeds curation; set that instead",
                self.curate.seed, self.seed
            ));
        }
        self.curate
            .validate()
            .map_err(|e| Error::bad(format!("curate: {e}")))?;
        Ok(())
    }

    /// Training steps of a retrained policy.
    pub fn retrain_steps(&self) -> usize {
        self.retrain_steps.unwrap_or(self.steps)
    }

    /// The curation config every variant starts from, seeded by the run.
    /// Its classifiers read `[curate]`'s features when it names some, else
    /// the policy's `obs` features when those are given or the task's own
    /// observation has no `observation.state` (Square's), else curate's
    /// default (`observation.state`).
    pub fn curate_config(&self) -> CurateConfig {
        let policy_keys = self.obs_keys();
        let features = if !self.curate.features.is_empty() {
            self.curate.features.clone()
        } else if !self.obs.is_empty()
            || !policy_keys
                .iter()
                .any(|k| k == demo_score_data::keys::STATE)
        {
            policy_keys
        } else {
            Vec::new()
        };
        CurateConfig {
            seed: self.seed,
            features,
            ..self.curate.clone()
        }
    }

    /// The policy input features.
    pub fn obs_keys(&self) -> Vec<String> {
        if !self.obs.is_empty() {
            return self.obs.clone();
        }
        if self.task == demo_score_sim::square::NAME {
            return demo_score_sim::square::spec()
                .observation
                .iter()
                .map(|(k, _)| k.to_string())
                .collect();
        }
        let mut keys = vec![demo_score_data::keys::STATE.to_string()];
        // ALOHA's low-dim policies read the peg's and socket's poses; one
        // that sees the camera reads the joints alone and finds them in the
        // image, as the paper's policy does.
        let sees_camera = self.policy().is_ok_and(|c| c.vision().is_some());
        if self.task == demo_score_sim::aloha::NAME && !sees_camera {
            keys.push(demo_score_data::keys::ENVIRONMENT_STATE.into());
        }
        keys
    }

    /// The policy config every training uses: the whole config if given,
    /// else the preset, with the batch/lr/warm-up overrides applied.
    pub fn policy(&self) -> Result<PolicyConfig> {
        let mut c = match &self.policy_config {
            Some(c) => c.clone(),
            None => PolicyConfig::preset(&self.policy, &self.preset)?,
        };
        let o = c.optim_mut();
        if let Some(b) = self.batch {
            o.batch = b.max(1);
        }
        if let Some(lr) = self.lr {
            o.lr = lr;
        }
        if let Some(w) = self.warmup_steps {
            o.warmup_steps = w;
        }
        Ok(c)
    }

    /// The training thread count, capped at the machine's cores.
    pub fn training_threads(&self) -> usize {
        let cores = std::thread::available_parallelism()
            .map(|c| c.get())
            .unwrap_or(1);
        self.threads.clamp(1, cores)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_curate_table_deserialises_into_curate_config_and_the_old_list_is_explained() {
        let c: PipelineConfig = toml::from_str(
            "methods = [\"base\", \"demo-score\"]\n[curate]\nepochs = 50\nselect = \"auc\"\nthreshold = 0.25\n",
        )
        .unwrap();
        assert_eq!(
            c.curate.threshold,
            demo_score_curate::Threshold::Fixed(0.25)
        );
        assert_eq!(c.curate.epochs, Some(50));
        assert_eq!(c.curate.select, demo_score_curate::Selection::Auc);
        assert_eq!(c.methods, vec![Method::Base, Method::DemoScore]);
        assert_eq!(
            c.curate.hidden,
            vec![8, 8],
            "unset options keep their defaults"
        );
        c.validate().unwrap();

        let e =
            toml::from_str::<PipelineConfig>("curate = [\"--epochs\", \"3000\"]\n").unwrap_err();
        assert!(e.to_string().contains("[curate]\nepochs = 3000"), "{e}");
        let e = toml::from_str::<PipelineConfig>("[curate]\nepoch = 3\n").unwrap_err();
        assert!(e.to_string().contains("epoch"), "{e}");
        let e = toml::from_str::<PipelineConfig>("methods = [\"demo-scor\"]\n").unwrap_err();
        assert!(e.to_string().contains("demo-scor"), "{e}");
    }

    #[test]
    fn validation_refuses_what_would_train_nothing() {
        let ok = PipelineConfig::default();
        ok.validate().unwrap();
        for bad in [
            PipelineConfig {
                checkpoints: 1,
                ..ok.clone()
            },
            PipelineConfig {
                steps: 0,
                ..ok.clone()
            },
            PipelineConfig {
                methods: vec![],
                ..ok.clone()
            },
            PipelineConfig {
                lr: Some(-1.0),
                ..ok.clone()
            },
            PipelineConfig {
                preset: "huge".into(),
                ..ok.clone()
            },
            PipelineConfig {
                curate: CurateConfig {
                    lr: 0.0,
                    ..Default::default()
                },
                ..ok.clone()
            },
        ] {
            assert!(bad.validate().unwrap_err().is_bad_input());
        }
    }

    #[test]
    fn each_task_reads_its_own_observation_and_an_explicit_list_wins() {
        let square = PipelineConfig {
            task: demo_score_sim::square::NAME.into(),
            ..Default::default()
        };
        let keys = square.obs_keys();
        assert_eq!(keys.len(), 4);
        assert!(keys.iter().all(|k| k.starts_with("observation.")));
        assert!(!keys.contains(&demo_score_data::keys::STATE.to_string()));
        assert_eq!(square.curate_config().features, keys);

        let aloha = PipelineConfig {
            task: demo_score_sim::aloha::NAME.into(),
            ..Default::default()
        };
        assert_eq!(
            aloha.obs_keys(),
            vec![
                demo_score_data::keys::STATE.to_string(),
                demo_score_data::keys::ENVIRONMENT_STATE.to_string()
            ]
        );
        assert!(
            aloha.curate_config().features.is_empty(),
            "curate's own default"
        );

        let mine = PipelineConfig {
            obs: vec!["observation.object".into()],
            ..square
        };
        assert_eq!(mine.obs_keys(), mine.obs);
        assert_eq!(mine.curate_config().features, mine.obs);
    }
}
