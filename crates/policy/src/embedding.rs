//! The sinusoidal timestep embedding both diffusion denoisers (the MLP in
//! [`crate::diffusion`] and the U-Net in [`crate::unet`]) condition on; its
//! own module so neither denoiser depends on the other.

use tch::{Kind, Tensor};

/// Sinusoidal embedding of diffusion timesteps `t` (shape `[B]`) into `dims`
/// features: `sin` then `cos` of `t` at geometrically spaced frequencies
/// (1 down to 1/10000), as in the Transformer and Diffusion Policy.
pub fn timestep_embedding(t: &Tensor, dims: i64) -> Tensor {
    let half = dims / 2;
    let freqs = (Tensor::arange(half, (Kind::Float, t.device()))
        * (-(10000f64.ln()) / (half - 1).max(1) as f64))
        .exp();
    let args = t.to_kind(Kind::Float).unsqueeze(-1) * freqs.unsqueeze(0);
    Tensor::cat(&[args.sin(), args.cos()], -1)
}
