//! The base policy behind curate's [`PolicyProbe`]: `demo-score-curate`
//! knows no LibTorch, so the pipeline, the sweeps and the CLI hand it this
//! adapter over `demo-score-policy`'s probe, loaded only when a scorer that
//! reads the policy is asked for or compared.

use std::path::Path;

use demo_score_curate::scorers::{needed, PolicyProbe};
use demo_score_curate::CurateConfig;
use demo_score_data::{DataError, Dataset};
use demo_score_policy::probe::Probe;
use demo_score_policy::train::checkpoint_path;

/// A base checkpoint with the options the policy scorers read.
pub struct BaseProbe {
    probe: Probe,
    windows: usize,
    draws: usize,
}

impl BaseProbe {
    /// The checkpoint in `dir` (a checkpoint folder, or a training run whose
    /// last checkpoint is taken), on the CPU, sketched as `cfg` says.
    pub fn load(dir: &Path, cfg: &CurateConfig) -> Result<BaseProbe, DataError> {
        let ckpt = if dir.join("config.json").is_file() {
            dir.to_path_buf()
        } else {
            checkpoint_path(dir, None)?
        };
        Ok(BaseProbe {
            probe: Probe::load(&ckpt, tch::Device::Cpu, cfg.gradient_dims, cfg.seed)?,
            windows: cfg.probe_windows,
            draws: cfg.loss_draws,
        })
    }

    /// [`BaseProbe::load`] if `cfg` needs a policy scorer, else `None`.
    pub fn if_needed(dir: &Path, cfg: &CurateConfig) -> Result<Option<BaseProbe>, DataError> {
        if needed(cfg).iter().any(|s| s.needs_policy()) || cfg.scorer.needs_policy() {
            BaseProbe::load(dir, cfg).map(Some)
        } else {
            Ok(None)
        }
    }
}

impl PolicyProbe for BaseProbe {
    fn frame_losses(&self, ds: &Dataset, episodes: &[usize]) -> Result<Vec<Vec<f32>>, DataError> {
        self.probe.frame_losses(ds, episodes, self.draws)
    }

    fn gradients(
        &self,
        ds: &Dataset,
        episodes: &[usize],
        prefix: Option<usize>,
    ) -> Result<Vec<Vec<f32>>, DataError> {
        self.probe
            .gradients(ds, episodes, prefix, self.windows, self.draws)
    }
}
