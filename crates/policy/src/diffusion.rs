//! Diffusion Policy (low-dim): ε-prediction training loss and DDIM sampling
//! around one of two denoisers (MLP or the temporal U-Net).

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use crate::config::{Denoiser, DiffusionConfig, Prediction};
use crate::embedding::timestep_embedding;
use crate::rng::{Noise, NormalTensor, Rng};
use crate::schedule::{alphas_cumprod, ddim_timesteps};
use crate::unet::ConditionalUnet1d;

/// The MLP denoiser (`cpu` preset): [noisy chunk, observation history,
/// sinusoidal timestep embedding] → ε, Mish between layers.
#[derive(Debug)]
pub struct MlpDenoiser {
    layers: Vec<nn::Linear>,
    temb: i64,
}

impl MlpDenoiser {
    /// The denoiser under `p` for chunks of width `chunk` and conditioning of width `cond`.
    pub fn new(p: &nn::Path, chunk: i64, cond: i64, hidden: &[i64], temb: i64) -> Self {
        let mut sizes = vec![chunk + cond + temb];
        sizes.extend(hidden);
        sizes.push(chunk);
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(i, w)| nn::linear(p / "diffusion" / "mlp" / i, w[0], w[1], Default::default()))
            .collect();
        MlpDenoiser { layers, temb }
    }

    /// The prediction for noisy chunk `x` at timesteps `t` given `cond`.
    pub fn forward(&self, x: &Tensor, t: &Tensor, cond: &Tensor) -> Tensor {
        let mut h = Tensor::cat(
            &[
                x.shallow_clone(),
                cond.shallow_clone(),
                timestep_embedding(t, self.temb),
            ],
            -1,
        );
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(&h);
            if i != last {
                h = h.mish();
            }
        }
        h
    }
}

/// The residual-MLP denoiser: [noisy chunk, observation history, timestep
/// embedding] → width, then pre-LayerNorm residual blocks, then → ε.
#[derive(Debug)]
pub struct ResMlpDenoiser {
    input: nn::Linear,
    blocks: Vec<(nn::LayerNorm, nn::Linear, nn::Linear)>,
    out_norm: nn::LayerNorm,
    output: nn::Linear,
    temb: i64,
}

impl ResMlpDenoiser {
    /// The denoiser under `p` for chunks of width `chunk` and conditioning of width `cond`.
    pub fn new(
        p: &nn::Path,
        chunk: i64,
        cond: i64,
        width: i64,
        blocks: usize,
        expansion: i64,
        temb: i64,
    ) -> Self {
        let p = p / "diffusion" / "resmlp";
        let lin = Default::default();
        let norm = Default::default();
        let input = nn::linear(&p / "input", chunk + cond + temb, width, lin);
        let blocks = (0..blocks)
            .map(|i| {
                let b = &p / "blocks" / i;
                (
                    nn::layer_norm(&b / "norm", vec![width], norm),
                    nn::linear(&b / "fc1", width, width * expansion, lin),
                    nn::linear(&b / "fc2", width * expansion, width, lin),
                )
            })
            .collect();
        ResMlpDenoiser {
            input,
            blocks,
            out_norm: nn::layer_norm(&p / "out_norm", vec![width], norm),
            output: nn::linear(&p / "output", width, chunk, lin),
            temb,
        }
    }

    /// The prediction for noisy chunk `x` at timesteps `t` given `cond`.
    pub fn forward(&self, x: &Tensor, t: &Tensor, cond: &Tensor) -> Tensor {
        let h = Tensor::cat(
            &[
                x.shallow_clone(),
                cond.shallow_clone(),
                timestep_embedding(t, self.temb),
            ],
            -1,
        );
        let mut h = self.input.forward(&h);
        for (norm, fc1, fc2) in &self.blocks {
            h = &h + fc2.forward(&fc1.forward(&norm.forward(&h)).mish());
        }
        self.output.forward(&self.out_norm.forward(&h).mish())
    }
}

#[derive(Debug)]
enum Net {
    Mlp(MlpDenoiser),
    ResMlp(ResMlpDenoiser),
    Unet(Box<ConditionalUnet1d>),
}

/// The denoiser with its noise schedule.
#[derive(Debug)]
pub struct DiffusionModel {
    cfg: DiffusionConfig,
    net: Net,
    chunk: usize,
    alphas: Vec<f64>,
}

impl DiffusionModel {
    /// `cond_dims`: the flattened observation history (plus a success flag).
    pub fn new(
        p: &nn::Path,
        cfg: &DiffusionConfig,
        cond_dims: usize,
        action_dims: usize,
    ) -> Result<DiffusionModel, String> {
        let chunk = cfg.pred_horizon * action_dims;
        let net = match &cfg.denoiser {
            Denoiser::Mlp {
                hidden,
                timestep_embedding,
            } => Net::Mlp(MlpDenoiser::new(
                p,
                chunk as i64,
                cond_dims as i64,
                hidden,
                *timestep_embedding,
            )),
            Denoiser::ResMlp {
                width,
                blocks,
                expansion,
                timestep_embedding,
            } => Net::ResMlp(ResMlpDenoiser::new(
                p,
                chunk as i64,
                cond_dims as i64,
                *width,
                *blocks,
                *expansion,
                *timestep_embedding,
            )),
            Denoiser::Unet(u) => {
                let (down_dims, n_groups) = (&u.down_dims, u.n_groups);
                let halvings = down_dims.len().saturating_sub(1) as u32;
                if down_dims.is_empty() || !cfg.pred_horizon.is_multiple_of(2usize.pow(halvings)) {
                    return Err(format!(
                        "U-Net with {} levels needs a prediction horizon divisible by {} (got {})",
                        down_dims.len(),
                        2usize.pow(halvings),
                        cfg.pred_horizon
                    ));
                }
                if down_dims.iter().any(|d| d % n_groups != 0) {
                    return Err(format!(
                        "U-Net widths {down_dims:?} must be multiples of n_groups {n_groups}"
                    ));
                }
                Net::Unet(Box::new(ConditionalUnet1d::new(
                    p,
                    action_dims as i64,
                    cond_dims as i64,
                    u,
                )))
            }
        };
        Ok(DiffusionModel {
            cfg: cfg.clone(),
            net,
            chunk,
            alphas: alphas_cumprod(cfg.train_timesteps),
        })
    }

    /// The denoiser's output (ε, or x₀ with `Prediction::Sample`) for noisy
    /// chunks `x` at timesteps `t`.
    pub fn eps(&self, x: &Tensor, t: &Tensor, cond: &Tensor) -> Tensor {
        match &self.net {
            Net::Mlp(m) => m.forward(x, t, cond),
            Net::ResMlp(m) => m.forward(x, t, cond),
            Net::Unet(u) => u.forward(x, t, cond),
        }
    }

    /// Per-sample ε-prediction MSE for clean chunks `x0` (B, H·A) given
    /// `cond` (B, C); timesteps and noise come from `rng`.
    pub fn per_sample_loss(&self, x0: &Tensor, cond: &Tensor, rng: &mut Rng) -> Tensor {
        let b = x0.size()[0] as usize;
        let dev = x0.device();
        let ts: Vec<i64> = (0..b)
            .map(|_| rng.below(self.cfg.train_timesteps) as i64)
            .collect();
        let noise = rng.normal_tensor(&[b as i64, self.chunk as i64], dev);
        let coef = |f: &dyn Fn(f64) -> f64| {
            Tensor::from_slice(
                &ts.iter()
                    .map(|&t| f(self.alphas[t as usize]) as f32)
                    .collect::<Vec<_>>(),
            )
            .unsqueeze(-1)
            .to_device(dev)
        };
        let xt = x0 * coef(&|a| a.sqrt()) + &noise * coef(&|a| (1.0 - a).sqrt());
        let pred = self.eps(&xt, &Tensor::from_slice(&ts).to_device(dev), cond);
        let target = match self.cfg.prediction {
            Prediction::Epsilon => noise,
            Prediction::Sample => x0.shallow_clone(),
        };
        (pred - target)
            .square()
            .mean_dim([1i64].as_slice(), false, Kind::Float)
    }

    /// DDIM-sample normalised chunks (B, H·A) given `cond` (B, C).
    pub fn sample(&self, cond: &Tensor, noise: &mut dyn Noise) -> Tensor {
        let b = cond.size()[0];
        let dev = cond.device();
        let c = &self.cfg;
        let mut x = Tensor::from_slice(&noise.draw(b as usize, self.chunk))
            .view([b, self.chunk as i64])
            .to_device(dev);
        let steps = ddim_timesteps(c.train_timesteps, c.inference_steps);
        let ratio = (c.train_timesteps / steps.len().max(1)) as i64;
        tch::no_grad(|| {
            for &t in &steps {
                let tt = Tensor::from_slice(&vec![t as i64; b as usize]).to_device(dev);
                let out = self.eps(&x, &tt, cond);
                let a_t = self.alphas[t];
                let prev = t as i64 - ratio;
                let a_prev = if prev >= 0 {
                    self.alphas[prev as usize]
                } else {
                    1.0
                };
                let x0 = match self.cfg.prediction {
                    Prediction::Epsilon => (&x - &out * (1.0 - a_t).sqrt()) / a_t.sqrt(),
                    Prediction::Sample => out,
                }
                .clamp(-1.0, 1.0);
                let eps = (&x - &x0 * a_t.sqrt()) / (1.0 - a_t).sqrt();
                x = &x0 * a_prev.sqrt() + eps * (1.0 - a_prev).sqrt();
            }
        });
        x
    }
}
