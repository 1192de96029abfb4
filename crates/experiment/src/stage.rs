//! The pipeline as an explicit stage graph: each node names its stage, the
//! job it runs, the nodes it waits for, the paths it reads and writes, and
//! the CPU/GPU it wants. [`crate::pipeline`]'s local executor runs it in
//! order; a cluster executor can run the same graph, one node per task.
//! `demo-score pipeline --plan` prints it as JSON.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use demo_score_policy::train::even_checkpoints;
use serde::{Deserialize, Serialize};

use crate::config::PipelineConfig;
use crate::method::{Curation, Method, TrainingData};

/// The kinds of stage, in the order a run goes through them.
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
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Collect the scripted demos (or use the given ones).
    Demos,
    /// Train the base policy on all demos, with checkpoints.
    Base,
    /// Roll out each base checkpoint.
    Rollouts,
    /// Curate with each Demo-SCORE variant.
    Curate,
    /// Train each method's policy.
    Train,
    /// Evaluate each method's policy.
    Eval,
    /// Results tables, run.json and report.html.
    Report,
}

/// What a node runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Job {
    /// Collect `mixture` on `task` with scripted strategies.
    CollectDemos {
        /// The task.
        task: String,
        /// `NAME=COUNT,...`.
        mixture: String,
        /// Seeds the episodes (`seed..`).
        seed: u64,
    },
    /// Use the demos at `path` (nothing to run).
    UseDemos {
        /// The user's dataset.
        path: PathBuf,
    },
    /// Train the base policy, saving `checkpoints`.
    TrainBase {
        /// Steps at which checkpoints are saved.
        checkpoints: Vec<usize>,
    },
    /// Roll out the base checkpoint of `step`.
    RollOut {
        /// The checkpoint's step.
        step: usize,
        /// Rollouts.
        episodes: usize,
        /// First episode seed (disjoint from the demos' and evaluation's).
        seed: u64,
    },
    /// Curate the demos with one Demo-SCORE variant.
    Curate {
        /// Which variant.
        curation: Curation,
    },
    /// Train `method`'s policy on its training set.
    Train {
        /// The method.
        method: Method,
    },
    /// Evaluate `method`'s policy.
    Evaluate {
        /// The method.
        method: Method,
        /// Evaluation episodes.
        episodes: usize,
        /// First episode seed (the same for every method: paired comparison).
        seed: u64,
    },
    /// Write the results, run.json and the report.
    Report,
}

/// What a node wants to run on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Resources {
    /// CPU cores it keeps busy.
    pub cpus: usize,
    /// Whether it uses a GPU when there is one (training, evaluation of
    /// large policies); nothing requires one.
    pub gpu: bool,
}

/// One node of the graph.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageNode {
    /// Unique id, the output's path relative to the run folder
    /// (`rollouts/step_0000750`, `train/auto-il`, `eval/base`).
    pub id: String,
    /// Its kind of stage (what `--force` names).
    pub stage: Stage,
    /// What it runs.
    pub job: Job,
    /// Ids of the nodes whose outputs it reads.
    pub after: Vec<String>,
    /// Paths it reads.
    pub inputs: Vec<PathBuf>,
    /// Paths it writes (under the run folder).
    pub outputs: Vec<PathBuf>,
    /// What it wants to run on.
    pub resources: Resources,
}

/// A run's whole graph, in an order that respects `after`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageGraph {
    /// The run folder.
    pub out: PathBuf,
    /// The nodes, each after all it depends on.
    pub nodes: Vec<StageNode>,
}

/// Seed of the first rollout of the checkpoint at `step`: disjoint from the
/// demos' (0..) and the evaluation's (9e6..).
pub fn rollout_seed(step: usize, seed: u64) -> u64 {
    1_000_000 * (step as u64 + 1) + seed
}

/// Seed of the first evaluation episode, the same for every method.
pub fn eval_seed(seed: u64) -> u64 {
    9_000_000 + seed
}

/// The folder of the rollouts of the checkpoint at `step`.
pub fn rollouts_id(step: usize) -> String {
    format!("rollouts/step_{step:07}")
}

impl StageGraph {
    /// The graph `cfg` runs into `out`.
    pub fn plan(cfg: &PipelineConfig, out: &Path) -> StageGraph {
        let threads = cfg.training_threads();
        let cpu = Resources {
            cpus: threads,
            gpu: false,
        };
        let trainer = Resources {
            cpus: threads,
            gpu: true,
        };
        let mut nodes = Vec::new();
        let p = |id: &str| out.join(id);
        let (demos_job, demos_path) = match &cfg.demos {
            Some(path) => (Job::UseDemos { path: path.clone() }, path.clone()),
            None => (
                Job::CollectDemos {
                    task: cfg.task.clone(),
                    mixture: cfg.mixture.clone(),
                    seed: cfg.seed,
                },
                p("demos"),
            ),
        };
        nodes.push(StageNode {
            id: "demos".into(),
            stage: Stage::Demos,
            job: demos_job,
            after: vec![],
            inputs: cfg.demos.iter().cloned().collect(),
            outputs: if cfg.demos.is_some() {
                vec![]
            } else {
                vec![demos_path.clone()]
            },
            resources: Resources {
                cpus: 1,
                gpu: false,
            },
        });
        let checkpoints = even_checkpoints(cfg.steps, cfg.checkpoints);
        nodes.push(StageNode {
            id: "base".into(),
            stage: Stage::Base,
            job: Job::TrainBase {
                checkpoints: checkpoints.clone(),
            },
            after: vec!["demos".into()],
            inputs: vec![demos_path.clone()],
            outputs: vec![p("base")],
            resources: trainer,
        });
        let rollout_ids: Vec<String> = checkpoints.iter().map(|&s| rollouts_id(s)).collect();
        for (&step, id) in checkpoints.iter().zip(&rollout_ids) {
            nodes.push(StageNode {
                id: id.clone(),
                stage: Stage::Rollouts,
                job: Job::RollOut {
                    step,
                    episodes: cfg.rollouts,
                    seed: rollout_seed(step, cfg.seed),
                },
                after: vec!["base".into()],
                inputs: vec![p(&format!("base/checkpoints/step_{step:07}"))],
                outputs: vec![p(id)],
                resources: cpu,
            });
        }
        let curations: BTreeSet<Curation> =
            cfg.methods.iter().filter_map(|m| m.curation()).collect();
        for c in &curations {
            let id = format!("curate/{}", c.dir_name());
            let mut inputs = vec![demos_path.clone()];
            inputs.extend(rollout_ids.iter().map(|r| p(r)));
            let mut after = vec!["demos".to_string()];
            after.extend(rollout_ids.iter().cloned());
            // The scorers that read the base policy read its checkpoint.
            let cc = c.config(&cfg.curate_config());
            if cc.scorer.needs_policy()
                || demo_score_curate::scorers::needed(&cc)
                    .iter()
                    .any(|s| s.needs_policy())
            {
                after.push("base".into());
                inputs.push(p("base"));
            }
            nodes.push(StageNode {
                id: id.clone(),
                stage: Stage::Curate,
                job: Job::Curate { curation: *c },
                after,
                inputs,
                outputs: vec![p(&id)],
                resources: cpu,
            });
        }
        for &m in &cfg.methods {
            let run_id = Self::run_id(m);
            if m != Method::Base {
                let mut after = vec!["demos".to_string()];
                let mut inputs = vec![demos_path.clone()];
                match m.training_data() {
                    TrainingData::DemosAndSuccessfulRollouts
                    | TrainingData::DemosAndRolloutsConditioned => {
                        after.extend(rollout_ids.iter().cloned());
                        inputs.extend(rollout_ids.iter().map(|r| p(r)));
                    }
                    TrainingData::LossWeightedDemos => {
                        after.push("base".into());
                        inputs.push(p("base"));
                    }
                    _ => {}
                }
                if let Some(c) = m.curation() {
                    let id = format!("curate/{}", c.dir_name());
                    inputs.push(p(&id));
                    after.push(id);
                }
                if cfg.retrain == crate::method::Retrain::Finetune
                    && !m.success_conditioned()
                    && !after.contains(&"base".to_string())
                {
                    after.push("base".into());
                    inputs.push(p("base"));
                }
                nodes.push(StageNode {
                    id: run_id.clone(),
                    stage: Stage::Train,
                    job: Job::Train { method: m },
                    after,
                    inputs,
                    outputs: vec![p(&run_id)],
                    resources: trainer,
                });
            }
            let eval_id = format!("eval/{m}");
            nodes.push(StageNode {
                id: eval_id.clone(),
                stage: Stage::Eval,
                job: Job::Evaluate {
                    method: m,
                    episodes: cfg.eval_episodes,
                    seed: eval_seed(cfg.seed),
                },
                after: vec![run_id.clone()],
                inputs: vec![p(&run_id)],
                outputs: vec![p(&format!("{eval_id}.json")), p(&eval_id)],
                resources: cpu,
            });
        }
        let mut after: Vec<String> = nodes
            .iter()
            .filter(|n| matches!(n.stage, Stage::Eval | Stage::Curate))
            .map(|n| n.id.clone())
            .collect();
        after.extend(rollout_ids.iter().cloned());
        nodes.push(StageNode {
            id: "report".into(),
            stage: Stage::Report,
            job: Job::Report,
            inputs: after.iter().map(|a| p(a)).collect(),
            after,
            outputs: [
                "results.json",
                "results.csv",
                "results.md",
                "run.json",
                "report.html",
                "plots",
            ]
            .iter()
            .map(|f| p(f))
            .collect(),
            resources: Resources {
                cpus: 1,
                gpu: false,
            },
        });
        StageGraph {
            out: out.to_path_buf(),
            nodes,
        }
    }

    /// The training run folder a method's policy lives in (`base` for base).
    pub fn run_id(m: Method) -> String {
        if m == Method::Base {
            "base".into()
        } else {
            format!("train/{m}")
        }
    }

    /// The node with this id.
    pub fn node(&self, id: &str) -> Option<&StageNode> {
        self.nodes.iter().find(|n| n.id == id)
    }

    /// Ids of the nodes of `stages` and of everything downstream of them:
    /// what `--force` redoes.
    pub fn forced(&self, stages: &[Stage]) -> BTreeSet<String> {
        let mut out: BTreeSet<String> = BTreeSet::new();
        for n in &self.nodes {
            if stages.contains(&n.stage) || n.after.iter().any(|a| out.contains(a)) {
                out.insert(n.id.clone());
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(methods: &[Method]) -> StageGraph {
        let cfg = PipelineConfig {
            methods: methods.to_vec(),
            steps: 100,
            checkpoints: 4,
            ..Default::default()
        };
        StageGraph::plan(&cfg, Path::new("/run"))
    }

    #[test]
    fn every_node_comes_after_what_it_reads() {
        let g = plan(&Method::ALL);
        let mut seen = BTreeSet::new();
        for n in &g.nodes {
            for a in &n.after {
                assert!(seen.contains(a), "{} runs before its input {a}", n.id);
            }
            assert!(seen.insert(n.id.clone()), "duplicate id {}", n.id);
        }
        // 1 demos + 1 base + 4 rollouts + 15 curations + 26 trainings + 27 evaluations + report.
        assert_eq!(g.nodes.len(), 1 + 1 + 4 + 15 + 26 + 27 + 1);
        // The policy scorers' curations read the base checkpoint.
        let gs = g.node("curate/scorer-gradient-similarity").unwrap();
        assert!(gs.after.contains(&"base".to_string()));
        assert!(!g
            .node("curate/demo-score")
            .unwrap()
            .after
            .contains(&"base".to_string()));
        assert_eq!(
            g.node("rollouts/step_0000050").unwrap().job,
            Job::RollOut {
                step: 50,
                episodes: 60,
                seed: 51_000_000
            }
        );
    }

    #[test]
    fn demo_score_and_its_demos_ablation_share_one_curation() {
        let g = plan(&[Method::Base, Method::DemoScore, Method::DemoScoreDemos]);
        let curations: Vec<&str> = g
            .nodes
            .iter()
            .filter(|n| n.stage == Stage::Curate)
            .map(|n| n.id.as_str())
            .collect();
        assert_eq!(curations, ["curate/demo-score"]);
        assert!(g.node("train/base").is_none(), "base reuses the base run");
        assert_eq!(g.node("eval/base").unwrap().after, ["base"]);
        assert!(g
            .node("train/demo-score-demos")
            .unwrap()
            .after
            .contains(&"curate/demo-score".to_string()));
    }

    #[test]
    fn forcing_a_stage_redoes_what_follows_from_it() {
        let g = plan(&[Method::Base, Method::AutoIl, Method::DemoScore]);
        let f = g.forced(&[Stage::Curate]);
        assert!(
            f.contains("curate/demo-score")
                && f.contains("train/demo-score")
                && f.contains("eval/demo-score")
        );
        assert!(!f.contains("train/auto-il") && !f.contains("eval/base") && !f.contains("base"));
        assert!(f.contains("report"));
        let all = g.forced(&[Stage::Demos]);
        assert_eq!(all.len(), g.nodes.len());
    }
}
