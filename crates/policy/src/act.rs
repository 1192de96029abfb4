//! ACT (Action Chunking with Transformers, Zhao et al. 2023), state-only.
//!
//! A CVAE: at training, a transformer "VAE encoder" reads [CLS, observation,
//! the target action chunk] and gives the posterior over a latent z; the
//! policy's transformer encoder reads [z, observation] tokens and a decoder of
//! `chunk_size` learned queries cross-attends to them and predicts the chunk.
//! Loss = L1 over non-padded actions + kl_weight · KL(q(z) ‖ N(0, I)). At
//! inference z is the prior's mean (0), or a draw from it with
//! `sample_latent`.
//!
//! Layers are post-norm with DETR-style positional embeddings added to queries
//! and keys, as in ACT and LeRobot; parameter names follow LeRobot's
//! `ACT` module under `model.` (`model.encoder.layers.0.self_attn.in_proj_weight`,
//! `model.decoder.layers.0.multihead_attn.out_proj.weight`, `model.action_head.weight`, …).
//! The whole observation vector is one token (LeRobot's robot-state token).

use tch::nn::{self, Module};
use tch::{Kind, Tensor};

use crate::config::ActConfig;
use crate::rng::{NormalTensor, Rng};

/// PyTorch's `nn.MultiheadAttention` parameters (packed in-projection).
#[derive(Debug)]
struct Attention {
    in_w: Tensor,
    in_b: Tensor,
    out: nn::Linear,
    heads: i64,
    dropout: f64,
}

impl Attention {
    fn new(p: &nn::Path, d: i64, heads: i64, dropout: f64) -> Attention {
        let bound = (6.0 / (4 * d) as f64).sqrt(); // xavier_uniform on (3d, d)
        Attention {
            in_w: p.var(
                "in_proj_weight",
                &[3 * d, d],
                nn::Init::Uniform {
                    lo: -bound,
                    up: bound,
                },
            ),
            in_b: p.var("in_proj_bias", &[3 * d], nn::Init::Const(0.0)),
            out: nn::linear(p / "out_proj", d, d, Default::default()),
            heads,
            dropout,
        }
    }

    /// Batch-first (B, L, d). `pad`: (B, Lk) true where the key is padding.
    fn forward(
        &self,
        q: &Tensor,
        k: &Tensor,
        v: &Tensor,
        pad: Option<&Tensor>,
        train: bool,
    ) -> Tensor {
        let (b, lq, d) = q.size3().unwrap_or((1, 1, 1));
        let lk = k.size()[1];
        let dh = d / self.heads;
        let w = self.in_w.chunk(3, 0);
        let bb = self.in_b.chunk(3, 0);
        let proj = |x: &Tensor, i: usize, l: i64| {
            x.linear(&w[i], Some(&bb[i]))
                .view([b, l, self.heads, dh])
                .transpose(1, 2)
        };
        let (qh, kh, vh) = (proj(q, 0, lq), proj(k, 1, lk), proj(v, 2, lk));
        // LibTorch's fused attention; a boolean mask is true where attending.
        let keep = pad.map(|p| p.logical_not().view([b, 1, 1, lk]));
        let p = if train { self.dropout } else { 0.0 };
        let h = Tensor::scaled_dot_product_attention(&qh, &kh, &vh, keep, p, false, None, false)
            .transpose(1, 2)
            .reshape([b, lq, d]);
        self.out.forward(&h)
    }
}

#[derive(Debug)]
struct FeedForward {
    linear1: nn::Linear,
    linear2: nn::Linear,
    dropout: f64,
}

impl FeedForward {
    fn new(p: &nn::Path, d: i64, ff: i64, dropout: f64) -> FeedForward {
        FeedForward {
            linear1: nn::linear(p / "linear1", d, ff, Default::default()),
            linear2: nn::linear(p / "linear2", ff, d, Default::default()),
            dropout,
        }
    }
    fn forward(&self, x: &Tensor, train: bool) -> Tensor {
        self.linear2
            .forward(&self.linear1.forward(x).relu().dropout(self.dropout, train))
    }
}

fn layer_norm(p: nn::Path, d: i64) -> nn::LayerNorm {
    nn::layer_norm(p, vec![d], Default::default())
}

#[derive(Debug)]
struct EncoderLayer {
    self_attn: Attention,
    ff: FeedForward,
    norm1: nn::LayerNorm,
    norm2: nn::LayerNorm,
    dropout: f64,
}

impl EncoderLayer {
    fn new(p: &nn::Path, c: &ActConfig) -> EncoderLayer {
        let d = c.dim_model;
        EncoderLayer {
            self_attn: Attention::new(&(p / "self_attn"), d, c.n_heads, c.dropout),
            ff: FeedForward::new(p, d, c.dim_feedforward, c.dropout),
            norm1: layer_norm(p / "norm1", d),
            norm2: layer_norm(p / "norm2", d),
            dropout: c.dropout,
        }
    }
    fn forward(&self, x: &Tensor, pos: &Tensor, pad: Option<&Tensor>, train: bool) -> Tensor {
        let qk = x + pos;
        let a = self.self_attn.forward(&qk, &qk, x, pad, train);
        let x = self.norm1.forward(&(x + a.dropout(self.dropout, train)));
        let f = self.ff.forward(&x, train);
        self.norm2.forward(&(&x + f.dropout(self.dropout, train)))
    }
}

#[derive(Debug)]
struct Encoder(Vec<EncoderLayer>);

impl Encoder {
    fn new(p: &nn::Path, layers: usize, c: &ActConfig) -> Encoder {
        Encoder(
            (0..layers)
                .map(|i| EncoderLayer::new(&(p / "layers" / i), c))
                .collect(),
        )
    }
    fn forward(&self, x: &Tensor, pos: &Tensor, pad: Option<&Tensor>, train: bool) -> Tensor {
        let mut h = x.shallow_clone();
        for l in &self.0 {
            h = l.forward(&h, pos, pad, train);
        }
        h
    }
}

#[derive(Debug)]
struct DecoderLayer {
    self_attn: Attention,
    cross_attn: Attention,
    ff: FeedForward,
    norm1: nn::LayerNorm,
    norm2: nn::LayerNorm,
    norm3: nn::LayerNorm,
    dropout: f64,
}

impl DecoderLayer {
    fn new(p: &nn::Path, c: &ActConfig) -> DecoderLayer {
        let d = c.dim_model;
        DecoderLayer {
            self_attn: Attention::new(&(p / "self_attn"), d, c.n_heads, c.dropout),
            cross_attn: Attention::new(&(p / "multihead_attn"), d, c.n_heads, c.dropout),
            ff: FeedForward::new(p, d, c.dim_feedforward, c.dropout),
            norm1: layer_norm(p / "norm1", d),
            norm2: layer_norm(p / "norm2", d),
            norm3: layer_norm(p / "norm3", d),
            dropout: c.dropout,
        }
    }
    fn forward(
        &self,
        x: &Tensor,
        mem: &Tensor,
        pos: &Tensor,
        mem_pos: &Tensor,
        train: bool,
    ) -> Tensor {
        let qk = x + pos;
        let a = self.self_attn.forward(&qk, &qk, x, None, train);
        let x = self.norm1.forward(&(x + a.dropout(self.dropout, train)));
        let a = self
            .cross_attn
            .forward(&(&x + pos), &(mem + mem_pos), mem, None, train);
        let x = self.norm2.forward(&(&x + a.dropout(self.dropout, train)));
        let f = self.ff.forward(&x, train);
        self.norm3.forward(&(&x + f.dropout(self.dropout, train)))
    }
}

/// LeRobot's `create_sinusoidal_pos_embedding`: (n, d), sin on even, cos on odd dims.
fn sinusoidal_table(n: i64, d: i64) -> Vec<f32> {
    let mut t = Vec::with_capacity((n * d) as usize);
    for pos in 0..n {
        for j in 0..d {
            let angle = pos as f64 / 10000f64.powf(2.0 * (j / 2) as f64 / d as f64);
            t.push(if j % 2 == 0 { angle.sin() } else { angle.cos() } as f32);
        }
    }
    t
}

/// ACT's network: CVAE encoder, transformer encoder, decoder of action queries.
#[derive(Debug)]
pub struct ActModel {
    cfg: ActConfig,
    action_dims: i64,
    vae_encoder: Encoder,
    vae_cls: nn::Embedding,
    vae_state_proj: nn::Linear,
    vae_action_proj: nn::Linear,
    vae_latent_out: nn::Linear,
    vae_pos: Tensor,
    encoder: Encoder,
    decoder: Vec<DecoderLayer>,
    decoder_norm: nn::LayerNorm,
    state_proj: nn::Linear,
    latent_proj: nn::Linear,
    encoder_pos: nn::Embedding,
    decoder_pos: nn::Embedding,
    action_head: nn::Linear,
}

impl ActModel {
    /// The network under `p` with `cfg`, for observations of width `obs_dims` and actions of width `action_dims`.
    pub fn new(
        p: &nn::Path,
        cfg: &ActConfig,
        obs_dims: usize,
        action_dims: usize,
    ) -> Result<ActModel, String> {
        let c = cfg;
        if c.dim_model % c.n_heads != 0 {
            return Err(format!(
                "ACT dim_model {} must be a multiple of n_heads {}",
                c.dim_model, c.n_heads
            ));
        }
        let m = p / "model";
        let d = c.dim_model;
        let (o, a) = (obs_dims as i64, action_dims as i64);
        let chunk = c.chunk_size as i64;
        let mut vae_pos = m.zeros_no_train("vae_encoder_pos_enc", &[1, chunk + 2, d]);
        tch::no_grad(|| {
            vae_pos.copy_(&Tensor::from_slice(&sinusoidal_table(chunk + 2, d)).view([
                1,
                chunk + 2,
                d,
            ]))
        });
        let lin = |name: &str, i, o| nn::linear(&m / name, i, o, Default::default());
        Ok(ActModel {
            cfg: c.clone(),
            action_dims: a,
            vae_encoder: Encoder::new(&(&m / "vae_encoder"), c.n_vae_encoder_layers, c),
            vae_cls: nn::embedding(&m / "vae_encoder_cls_embed", 1, d, Default::default()),
            vae_state_proj: lin("vae_encoder_robot_state_input_proj", o, d),
            vae_action_proj: lin("vae_encoder_action_input_proj", a, d),
            vae_latent_out: lin("vae_encoder_latent_output_proj", d, 2 * c.latent_dim),
            vae_pos,
            encoder: Encoder::new(&(&m / "encoder"), c.n_encoder_layers, c),
            decoder: (0..c.n_decoder_layers)
                .map(|i| DecoderLayer::new(&(&m / "decoder" / "layers" / i), c))
                .collect(),
            decoder_norm: layer_norm(&m / "decoder" / "norm", d),
            state_proj: lin("encoder_robot_state_input_proj", o, d),
            latent_proj: lin("encoder_latent_input_proj", c.latent_dim, d),
            encoder_pos: nn::embedding(
                &m / "encoder_1d_feature_pos_embed",
                2,
                d,
                Default::default(),
            ),
            decoder_pos: nn::embedding(&m / "decoder_pos_embed", chunk, d, Default::default()),
            action_head: lin("action_head", d, a),
        })
    }

    /// Posterior (μ, log σ²) from the observation and the target chunk.
    fn posterior(
        &self,
        obs: &Tensor,
        actions: &Tensor,
        is_pad: &Tensor,
        train: bool,
    ) -> (Tensor, Tensor) {
        let b = obs.size()[0];
        let chunk = self.cfg.chunk_size as i64;
        let cls = self
            .vae_cls
            .ws
            .unsqueeze(0)
            .expand([b, 1, self.cfg.dim_model], false);
        let state = self.vae_state_proj.forward(obs).unsqueeze(1);
        let acts = self
            .vae_action_proj
            .forward(&actions.view([b, chunk, self.action_dims]));
        let tokens = Tensor::cat(&[cls, state, acts], 1);
        let pad = Tensor::cat(
            &[
                Tensor::zeros([b, 2], (Kind::Bool, obs.device())),
                is_pad.shallow_clone(),
            ],
            1,
        );
        let h = self
            .vae_encoder
            .forward(&tokens, &self.vae_pos, Some(&pad), train);
        let out = self.vae_latent_out.forward(&h.select(1, 0));
        let l = self.cfg.latent_dim;
        (out.narrow(1, 0, l), out.narrow(1, l, l))
    }

    /// The action chunk (B, chunk·A) given the observation and latent.
    /// `images`: the camera's tokens (B, L, d) and their positions (1, L, d),
    /// after the latent and state tokens.
    fn decode(
        &self,
        obs: &Tensor,
        z: &Tensor,
        images: Option<&(Tensor, Tensor)>,
        train: bool,
    ) -> Tensor {
        let b = obs.size()[0];
        let d = self.cfg.dim_model;
        let chunk = self.cfg.chunk_size as i64;
        let mut tokens = Tensor::stack(
            &[self.latent_proj.forward(z), self.state_proj.forward(obs)],
            1,
        );
        let mut enc_pos = self.encoder_pos.ws.unsqueeze(0);
        if let Some((img, pos)) = images {
            tokens = Tensor::cat(&[tokens, img.shallow_clone()], 1);
            enc_pos = Tensor::cat(&[enc_pos, pos.shallow_clone()], 1);
        }
        let mem = self.encoder.forward(&tokens, &enc_pos, None, train);
        let dec_pos = self.decoder_pos.ws.unsqueeze(0);
        let mut x = Tensor::zeros([b, chunk, d], (Kind::Float, obs.device()));
        for l in &self.decoder {
            x = l.forward(&x, &mem, &dec_pos, &enc_pos, train);
        }
        self.action_head
            .forward(&self.decoder_norm.forward(&x))
            .reshape([b, -1])
    }

    /// Per-sample L1 (masked, mean over the chunk) + kl_weight · KL.
    pub fn per_sample_loss(
        &self,
        actions: &Tensor,
        obs: &Tensor,
        is_pad: &Tensor,
        images: Option<&(Tensor, Tensor)>,
        rng: &mut Rng,
        train: bool,
    ) -> Tensor {
        let b = obs.size()[0];
        let (mu, log_var) = self.posterior(obs, actions, is_pad, train);
        let eps = rng.normal_tensor(&[b, self.cfg.latent_dim], obs.device());
        let z = &mu + (&log_var / 2.0).exp() * eps;
        let pred = self.decode(obs, &z, images, train);
        let chunk = self.cfg.chunk_size as i64;
        let keep = is_pad.logical_not().to_kind(Kind::Float).unsqueeze(-1);
        let l1 = ((pred - actions).abs().view([b, chunk, self.action_dims]) * keep).mean_dim(
            [1i64, 2].as_slice(),
            false,
            Kind::Float,
        );
        let kl = ((&mu * &mu) + log_var.exp() - &log_var - 1.0).sum_dim_intlist(
            [1i64].as_slice(),
            false,
            Kind::Float,
        ) * 0.5;
        l1 + kl * self.cfg.kl_weight
    }

    /// Predicted chunks (B, chunk·A) at inference.
    pub fn sample(
        &self,
        obs: &Tensor,
        images: Option<&(Tensor, Tensor)>,
        noise: &mut dyn crate::rng::Noise,
    ) -> Tensor {
        let b = obs.size()[0];
        let l = self.cfg.latent_dim;
        let z = if self.cfg.sample_latent {
            Tensor::from_slice(&noise.draw(b as usize, l as usize)).view([b, l])
        } else {
            Tensor::zeros([b, l], (Kind::Float, tch::Device::Cpu))
        }
        .to_device(obs.device());
        tch::no_grad(|| self.decode(obs, &z, images, false))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{nn, Device};

    #[test]
    fn shapes_loss_and_lerobot_parameter_names() {
        let vs = nn::VarStore::new(Device::Cpu);
        let cfg = ActConfig::cpu();
        let m = ActModel::new(&vs.root(), &cfg, 5, 3).unwrap();
        let b = 4;
        let obs = Tensor::zeros([b, 5], (Kind::Float, Device::Cpu));
        let acts = Tensor::ones([b, 16 * 3], (Kind::Float, Device::Cpu));
        let mut pad = vec![false; 4 * 16];
        pad[63] = true;
        let is_pad = Tensor::from_slice(&pad).view([b, 16]);
        let l = m.per_sample_loss(&acts, &obs, &is_pad, None, &mut crate::rng::seeded(0), true);
        assert_eq!(l.size(), vec![b]);
        assert_eq!(
            m.sample(&obs, None, &mut crate::rng::seeded(0)).size(),
            vec![b, 48]
        );
        let names = vs.variables();
        for n in [
            "model.vae_encoder.layers.0.self_attn.in_proj_weight",
            "model.vae_encoder.layers.1.norm2.weight",
            "model.vae_encoder_cls_embed.weight",
            "model.vae_encoder_robot_state_input_proj.weight",
            "model.vae_encoder_action_input_proj.weight",
            "model.vae_encoder_latent_output_proj.weight",
            "model.vae_encoder_pos_enc",
            "model.encoder.layers.0.self_attn.out_proj.weight",
            "model.encoder.layers.1.linear1.weight",
            "model.decoder.layers.0.multihead_attn.in_proj_bias",
            "model.decoder.layers.0.norm3.bias",
            "model.decoder.norm.weight",
            "model.encoder_robot_state_input_proj.weight",
            "model.encoder_latent_input_proj.weight",
            "model.encoder_1d_feature_pos_embed.weight",
            "model.decoder_pos_embed.weight",
            "model.action_head.weight",
        ] {
            assert!(names.contains_key(n), "missing {n}");
        }
        assert_eq!(
            names["model.encoder.layers.0.self_attn.in_proj_weight"].size(),
            vec![192, 64]
        );
        assert!(!names["model.vae_encoder_pos_enc"].requires_grad());
        assert!(ActModel::new(&vs.root(), &ActConfig { n_heads: 5, ..cfg }, 5, 3).is_err());
    }
}
