//! Diffusion Policy's conditional 1-D temporal U-Net with FiLM conditioning.
//!
//! Built the way LeRobot's `DiffusionConditionalUnet1d` is, with the same
//! parameter names under `diffusion.unet` (e.g.
//! `diffusion.unet.down_modules.0.0.conv1.block.0.weight`), so a checkpoint's
//! safetensors read like a LeRobot one. Three levels for widths [d0, d1, d2]:
//! the horizon is halved after each level but the last and doubled back on the
//! way up; the up path concatenates the skip of the matching level.

use tch::nn::{self, Module};
use tch::Tensor;

use crate::config::UnetConfig;
use crate::embedding::timestep_embedding;

/// Conv1d → GroupNorm → Mish (`block.0`, `block.1`).
#[derive(Debug)]
struct ConvBlock {
    conv: nn::Conv1D,
    norm: nn::GroupNorm,
}

impl ConvBlock {
    fn new(p: &nn::Path, cin: i64, cout: i64, k: i64, groups: i64) -> ConvBlock {
        let b = p / "block";
        ConvBlock {
            conv: nn::conv1d(
                &b / 0,
                cin,
                cout,
                k,
                nn::ConvConfig {
                    padding: k / 2,
                    ..Default::default()
                },
            ),
            norm: nn::group_norm(&b / 1, groups, cout, Default::default()),
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        self.norm.forward(&self.conv.forward(x)).mish()
    }
}

/// Two conv blocks with a FiLM (scale and bias, or bias only) from the
/// conditioning vector between them, plus a residual 1×1 conv when widths differ.
#[derive(Debug)]
struct ResBlock {
    conv1: ConvBlock,
    conv2: ConvBlock,
    cond: nn::Linear,
    residual: Option<nn::Conv1D>,
    out: i64,
    film_scale: bool,
}

impl ResBlock {
    #[allow(clippy::too_many_arguments)]
    fn new(
        p: &nn::Path,
        cin: i64,
        cout: i64,
        cond_dim: i64,
        k: i64,
        groups: i64,
        film_scale: bool,
    ) -> ResBlock {
        let channels = if film_scale { 2 * cout } else { cout };
        ResBlock {
            conv1: ConvBlock::new(&(p / "conv1"), cin, cout, k, groups),
            conv2: ConvBlock::new(&(p / "conv2"), cout, cout, k, groups),
            cond: nn::linear(
                p / "cond_encoder" / 1,
                cond_dim,
                channels,
                Default::default(),
            ),
            residual: (cin != cout)
                .then(|| nn::conv1d(p / "residual_conv", cin, cout, 1, Default::default())),
            out: cout,
            film_scale,
        }
    }

    fn forward(&self, x: &Tensor, cond: &Tensor) -> Tensor {
        let h = self.conv1.forward(x);
        let c = self.cond.forward(&cond.mish()).unsqueeze(-1);
        let h = if self.film_scale {
            let scale = c.narrow(1, 0, self.out);
            let bias = c.narrow(1, self.out, self.out);
            h * scale + bias
        } else {
            h + c
        };
        let h = self.conv2.forward(&h);
        match &self.residual {
            Some(r) => h + r.forward(x),
            None => h + x,
        }
    }
}

#[derive(Debug)]
struct Level {
    res1: ResBlock,
    res2: ResBlock,
    /// Downsample (Conv1d k3 s2) on the way down, upsample (ConvTranspose1d
    /// k4 s2) on the way up; none at the bottom level.
    resample: Option<Box<dyn Module>>,
}

/// Diffusion Policy's conditional 1-D temporal U-Net with FiLM conditioning.
#[derive(Debug)]
pub struct ConditionalUnet1d {
    step_l1: nn::Linear,
    step_l2: nn::Linear,
    step_dims: i64,
    down: Vec<Level>,
    mid: Vec<ResBlock>,
    up: Vec<Level>,
    final_block: ConvBlock,
    final_conv: nn::Conv1D,
    action_dims: i64,
}

impl ConditionalUnet1d {
    /// `global_cond_dim`: the flattened observation history (and flag).
    pub fn new(
        p: &nn::Path,
        action_dims: i64,
        global_cond_dim: i64,
        cfg: &UnetConfig,
    ) -> ConditionalUnet1d {
        let (down_dims, kernel, groups) = (&cfg.down_dims[..], cfg.kernel_size, cfg.n_groups);
        let (step_dims, film_scale) = (cfg.diffusion_step_embed_dim, cfg.film_scale);
        let p = &(p / "diffusion" / "unet");
        let enc = p / "diffusion_step_encoder";
        let step_l1 = nn::linear(&enc / 1, step_dims, step_dims * 4, Default::default());
        let step_l2 = nn::linear(&enc / 3, step_dims * 4, step_dims, Default::default());
        let cond = step_dims + global_cond_dim;
        let res =
            |p: nn::Path, cin, cout| ResBlock::new(&p, cin, cout, cond, kernel, groups, film_scale);
        let mut dims = vec![action_dims];
        dims.extend_from_slice(down_dims);
        let in_out: Vec<(i64, i64)> = dims.windows(2).map(|w| (w[0], w[1])).collect();
        let levels = in_out.len();
        let down = in_out
            .iter()
            .enumerate()
            .map(|(i, &(cin, cout))| {
                let m = p / "down_modules" / i;
                Level {
                    res1: res(&m / 0, cin, cout),
                    res2: res(&m / 1, cout, cout),
                    resample: (i + 1 < levels).then(|| {
                        Box::new(nn::conv1d(
                            &m / 2,
                            cout,
                            cout,
                            3,
                            nn::ConvConfig {
                                stride: 2,
                                padding: 1,
                                ..Default::default()
                            },
                        )) as Box<dyn Module>
                    }),
                }
            })
            .collect();
        let bottom = *down_dims.last().unwrap_or(&action_dims);
        let mid = (0..2)
            .map(|i| res(p / "mid_modules" / i, bottom, bottom))
            .collect();
        let up = in_out[1..]
            .iter()
            .rev()
            .enumerate()
            .map(|(i, &(cout, cin))| {
                let m = p / "up_modules" / i;
                Level {
                    res1: res(&m / 0, cin * 2, cout),
                    res2: res(&m / 1, cout, cout),
                    resample: (i + 1 < levels).then(|| {
                        Box::new(nn::conv_transpose1d(
                            &m / 2,
                            cout,
                            cout,
                            4,
                            nn::ConvTransposeConfig {
                                stride: 2,
                                padding: 1,
                                ..Default::default()
                            },
                        )) as Box<dyn Module>
                    }),
                }
            })
            .collect();
        let d0 = down_dims.first().copied().unwrap_or(action_dims);
        ConditionalUnet1d {
            step_l1,
            step_l2,
            step_dims,
            down,
            mid,
            up,
            final_block: ConvBlock::new(&(p / "final_conv" / 0), d0, d0, kernel, groups),
            final_conv: nn::conv1d(p / "final_conv" / 1, d0, action_dims, 1, Default::default()),
            action_dims,
        }
    }

    /// `x`: (B, H·A) noisy actions; `t`: (B) timesteps; `cond`: (B, C).
    pub fn forward(&self, x: &Tensor, t: &Tensor, cond: &Tensor) -> Tensor {
        let b = x.size()[0];
        // (B, H, A) → channels first (B, A, H).
        let mut h = x.view([b, -1, self.action_dims]).transpose(1, 2);
        let temb = self.step_l2.forward(
            &self
                .step_l1
                .forward(&timestep_embedding(t, self.step_dims))
                .mish(),
        );
        let g = Tensor::cat(&[temb, cond.shallow_clone()], -1);
        let mut skips = Vec::with_capacity(self.down.len());
        for level in &self.down {
            h = level.res2.forward(&level.res1.forward(&h, &g), &g);
            skips.push(h.shallow_clone());
            if let Some(r) = &level.resample {
                h = r.forward(&h);
            }
        }
        for m in &self.mid {
            h = m.forward(&h, &g);
        }
        for level in &self.up {
            let skip = skips.pop().unwrap_or_else(|| h.shallow_clone());
            h = Tensor::cat(&[h, skip], 1);
            h = level.res2.forward(&level.res1.forward(&h, &g), &g);
            if let Some(r) = &level.resample {
                h = r.forward(&h);
            }
        }
        let out = self.final_conv.forward(&self.final_block.forward(&h));
        out.transpose(1, 2).reshape([b, -1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn, Device, Kind};

    #[test]
    fn shapes_and_lerobot_parameter_names() {
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = UnetConfig {
            down_dims: vec![16, 32, 64],
            kernel_size: 5,
            n_groups: 8,
            diffusion_step_embed_dim: 32,
            film_scale: true,
        };
        let net = ConditionalUnet1d::new(&vs.root(), 3, 10, &cfg);
        let out = net.forward(
            &Tensor::zeros([4, 16 * 3], (Kind::Float, Device::Cpu)),
            &Tensor::from_slice(&[0i64, 5, 50, 99]),
            &Tensor::zeros([4, 10], (Kind::Float, Device::Cpu)),
        );
        assert_eq!(out.size(), vec![4, 48]);
        let names = vs.variables();
        for n in [
            "diffusion.unet.diffusion_step_encoder.1.weight",
            "diffusion.unet.diffusion_step_encoder.3.bias",
            "diffusion.unet.down_modules.0.0.conv1.block.0.weight",
            "diffusion.unet.down_modules.0.0.conv1.block.1.weight",
            "diffusion.unet.down_modules.0.0.cond_encoder.1.weight",
            "diffusion.unet.down_modules.0.0.residual_conv.weight",
            "diffusion.unet.down_modules.1.2.weight",
            "diffusion.unet.mid_modules.1.conv2.block.0.bias",
            "diffusion.unet.up_modules.0.0.residual_conv.weight",
            "diffusion.unet.up_modules.1.2.weight",
            "diffusion.unet.final_conv.0.block.0.weight",
            "diffusion.unet.final_conv.1.weight",
        ] {
            assert!(names.contains_key(n), "missing {n}");
        }
        assert!(!names.contains_key("diffusion.unet.down_modules.2.2.weight"));
        // First up block reads the bottom level and its skip: 2 × 64 → 32.
        assert_eq!(
            names["diffusion.unet.up_modules.0.0.conv1.block.0.weight"].size(),
            vec![32, 128, 5]
        );
    }
}
