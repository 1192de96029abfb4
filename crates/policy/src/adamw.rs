//! AdamW (decoupled weight decay, bias-corrected moments) with its state in
//! our hands.
//!
//! Why not tch's `nn::AdamW`: LibTorch keeps its moments where they cannot be
//! saved, so a resumed run restarted them and diverged from the run it
//! resumed. Here the moments and the step count go into each checkpoint
//! (`optimizer.safetensors`), and a resumed run takes exactly the steps the
//! uninterrupted one would have.
//!
//! On CPU each parameter is updated in one fused pass over (θ, g, m, v), split
//! across the rayon pool; LibTorch's per-parameter AdamW makes about ten
//! passes over memory, which for the `paper` networks (40–63 M parameters) is
//! a tenth of the training step (`demo-score perf policy`). Other devices
//! (CUDA) use the same arithmetic as in-place tensor ops.

use std::path::Path;

use rayon::prelude::*;
use tch::{Device, Kind, Tensor};

/// Hyper-parameters of one update.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamWConfig {
    /// First-moment decay.
    pub beta1: f64,
    /// Second-moment decay.
    pub beta2: f64,
    /// Added to the second moment's root.
    pub eps: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
}

/// The optimiser over a fixed, named list of parameters.
pub struct AdamW {
    cfg: AdamWConfig,
    names: Vec<String>,
    params: Vec<Tensor>,
    exp_avg: Vec<Tensor>,
    exp_avg_sq: Vec<Tensor>,
    /// Updates taken (bias correction uses it).
    pub steps: i64,
    /// Use the fused CPU pass where it applies (on by default).
    pub fused: bool,
}

/// Elements per rayon task in the fused CPU update.
const CHUNK: usize = 1 << 15;

impl AdamW {
    /// `params`: (name, trainable tensor), names unique (a VarStore's).
    pub fn new(mut params: Vec<(String, Tensor)>, cfg: AdamWConfig) -> AdamW {
        params.sort_by(|a, b| a.0.cmp(&b.0));
        let (names, params): (Vec<_>, Vec<_>) = params.into_iter().unzip();
        let zeros = |p: &Tensor| p.zeros_like().set_requires_grad(false);
        AdamW {
            cfg,
            exp_avg: params.iter().map(zeros).collect(),
            exp_avg_sq: params.iter().map(zeros).collect(),
            names,
            params,
            steps: 0,
            fused: true,
        }
    }

    /// The parameters it updates, in order.
    pub fn parameters(&self) -> &[Tensor] {
        &self.params
    }

    /// Backpropagate `loss`, take one update at `lr`, zero the gradients.
    /// (Accumulating into `.grad` and zeroing measured faster than taking
    /// fresh gradients with `run_backward`: 220 vs 200 steps/s for the MLP
    /// denoiser, and no slower for the U-Net.)
    pub fn backward_step(&mut self, loss: &Tensor, lr: f64) {
        loss.backward();
        self.step_accumulated(lr);
    }

    /// One update with the gradients accumulated in `.grad` (after
    /// `backward`), then zero them.
    pub fn step_accumulated(&mut self, lr: f64) {
        let grads: Vec<Tensor> = self.params.iter().map(Tensor::grad).collect();
        self.step(&grads, lr);
        for p in &mut self.params {
            p.zero_grad();
        }
    }

    /// One update with the given gradients (same order as [`Self::parameters`]).
    pub fn step(&mut self, grads: &[Tensor], lr: f64) {
        self.steps += 1;
        let k = Coeffs::at(self.cfg, self.steps, lr);
        tch::no_grad(|| {
            for (i, g) in grads.iter().enumerate() {
                let (p, m, v) = (&self.params[i], &self.exp_avg[i], &self.exp_avg_sq[i]);
                if self.fused && fusable(&[p, g, m, v]) {
                    fused_cpu(p, g, m, v, &k);
                } else {
                    update_ops(p, g, m, v, &k);
                }
            }
        });
    }

    /// Write the moments and the step count to `path` (safetensors).
    pub fn save(&self, path: &Path) -> Result<(), tch::TchError> {
        let mut named: Vec<(String, Tensor)> = Vec::with_capacity(2 * self.names.len() + 1);
        for (i, n) in self.names.iter().enumerate() {
            named.push((
                format!("exp_avg.{n}"),
                self.exp_avg[i].to_device(Device::Cpu),
            ));
            named.push((
                format!("exp_avg_sq.{n}"),
                self.exp_avg_sq[i].to_device(Device::Cpu),
            ));
        }
        named.push(("steps".into(), Tensor::from_slice(&[self.steps])));
        Tensor::write_safetensors(&named, path)
    }

    /// Restore what [`Self::save`] wrote; every moment must be there with
    /// its parameter's shape.
    pub fn load(&mut self, path: &Path) -> Result<(), String> {
        let read = Tensor::read_safetensors(path).map_err(|e| e.to_string())?;
        let map: std::collections::HashMap<String, Tensor> = read.into_iter().collect();
        let get = |k: &str, like: &Tensor| -> Result<Tensor, String> {
            let t = map.get(k).ok_or_else(|| format!("missing tensor {k:?}"))?;
            if t.size() != like.size() {
                return Err(format!(
                    "tensor {k:?} has shape {:?}, the parameter {:?}",
                    t.size(),
                    like.size()
                ));
            }
            Ok(t.to_device(like.device()).to_kind(like.kind()))
        };
        for i in 0..self.names.len() {
            let m = get(&format!("exp_avg.{}", self.names[i]), &self.params[i])?;
            let v = get(&format!("exp_avg_sq.{}", self.names[i]), &self.params[i])?;
            tch::no_grad(|| {
                self.exp_avg[i].copy_(&m);
                self.exp_avg_sq[i].copy_(&v);
            });
        }
        let steps = map.get("steps").ok_or("missing tensor \"steps\"")?;
        self.steps = steps.int64_value(&[0]);
        Ok(())
    }
}

/// One step's coefficients, shared by every parameter.
struct Coeffs {
    beta1: f64,
    beta2: f64,
    eps: f64,
    /// θ is scaled by this first (decoupled weight decay: 1 − lr·λ).
    decay: f64,
    /// lr / (1 − β1ᵗ).
    step_size: f64,
    /// √(1 − β2ᵗ).
    bias2_sqrt: f64,
}

impl Coeffs {
    fn at(c: AdamWConfig, steps: i64, lr: f64) -> Coeffs {
        Coeffs {
            beta1: c.beta1,
            beta2: c.beta2,
            eps: c.eps,
            decay: 1.0 - lr * c.weight_decay,
            step_size: lr / (1.0 - c.beta1.powi(steps as i32)),
            bias2_sqrt: (1.0 - c.beta2.powi(steps as i32)).sqrt(),
        }
    }
}

/// The same update as in-place tensor ops (any device).
fn update_ops(p: &Tensor, g: &Tensor, m: &Tensor, v: &Tensor, k: &Coeffs) {
    let (mut p, mut m, mut v) = (p.shallow_clone(), m.shallow_clone(), v.shallow_clone());
    let _ = m.lerp_(g, 1.0 - k.beta1);
    let _ = v.lerp_(&g.square(), 1.0 - k.beta2);
    let denom = v.sqrt() / k.bias2_sqrt + k.eps;
    let _ = p.g_mul_scalar_(k.decay);
    let _ = p.g_sub_(&(m.g_div(&denom) * k.step_size));
}

fn fusable(ts: &[&Tensor]) -> bool {
    ts.iter()
        .all(|t| t.device() == Device::Cpu && t.kind() == Kind::Float && t.is_contiguous())
        && ts.windows(2).all(|w| w[0].numel() == w[1].numel())
}

/// θ ← θ·decay − step·m̂/(√v/√(1−β2ᵗ) + ε), with m, v updated in the same pass.
fn fused_cpu(p: &Tensor, g: &Tensor, m: &Tensor, v: &Tensor, k: &Coeffs) {
    let n = p.numel();
    // SAFETY: `fusable` checked all four are contiguous f32 CPU tensors of n
    // elements. p, m and v are distinct allocations owned by this optimiser
    // (moments are created by `zeros_like`, parameters by the VarStore) and g
    // is the parameter's own gradient buffer, so the mutable slices do not
    // alias; no other thread touches them while the update runs.
    let (p, g, m, v) = unsafe {
        (
            std::slice::from_raw_parts_mut(p.data_ptr() as *mut f32, n),
            std::slice::from_raw_parts(g.data_ptr() as *const f32, n),
            std::slice::from_raw_parts_mut(m.data_ptr() as *mut f32, n),
            std::slice::from_raw_parts_mut(v.data_ptr() as *mut f32, n),
        )
    };
    let (b1, b2) = (k.beta1 as f32, k.beta2 as f32);
    let (decay, step_size) = (k.decay as f32, k.step_size as f32);
    let (inv_bias2_sqrt, eps) = (1.0 / k.bias2_sqrt as f32, k.eps as f32);
    // Zipped iterators: no bounds checks, so the loop vectorises.
    let update = |p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32]| {
        for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p = *p * decay - step_size * *m / (v.sqrt() * inv_bias2_sqrt + eps);
        }
    };
    if n < 2 * CHUNK {
        update(p, g, m, v);
    } else {
        p.par_chunks_mut(CHUNK)
            .zip(g.par_chunks(CHUNK))
            .zip(m.par_chunks_mut(CHUNK))
            .zip(v.par_chunks_mut(CHUNK))
            .for_each(|(((p, g), m), v)| update(p, g, m, v));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CFG: AdamWConfig = AdamWConfig {
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        weight_decay: 0.01,
    };

    fn quadratic(opt: &mut AdamW, target: &Tensor, lr: f64) -> f64 {
        let loss = (&opt.parameters()[0] - target).square().sum(Kind::Float);
        let l = loss.double_value(&[]);
        opt.backward_step(&loss, lr);
        l
    }

    /// Both code paths (fused CPU pass, tensor ops) match LibTorch's AdamW.
    #[test]
    fn matches_libtorch_adamw() {
        tch::manual_seed(0);
        let target = Tensor::randn([70_000], (Kind::Float, Device::Cpu));
        let init = Tensor::randn([70_000], (Kind::Float, Device::Cpu));
        let vs = tch::nn::VarStore::new(Device::Cpu);
        let w = vs.root().var_copy("w", &init);
        let reference = tch::nn::AdamW {
            beta1: CFG.beta1,
            beta2: CFG.beta2,
            wd: CFG.weight_decay,
            eps: CFG.eps,
            amsgrad: false,
        };
        let mut reference = tch::nn::OptimizerConfig::build(reference, &vs, 1e-2).unwrap();
        let mut fused = AdamW::new(vec![("w".into(), init.copy().set_requires_grad(true))], CFG);
        let mut ops = AdamW::new(vec![("w".into(), init.copy().set_requires_grad(true))], CFG);
        ops.fused = false;
        for _ in 0..20 {
            let loss = (&w - &target).square().sum(Kind::Float);
            reference.backward_step(&loss);
            quadratic(&mut fused, &target, 1e-2);
            quadratic(&mut ops, &target, 1e-2);
        }
        let max_diff = |a: &Tensor| f64::try_from((a - &w).abs().max()).unwrap();
        assert!(max_diff(&fused.parameters()[0]) < 1e-5);
        assert!(max_diff(&ops.parameters()[0]) < 1e-5);
    }

    #[test]
    fn save_and_load_continue_exactly() {
        tch::manual_seed(1);
        let target = Tensor::randn([100_000], (Kind::Float, Device::Cpu));
        let init = Tensor::randn([100_000], (Kind::Float, Device::Cpu));
        let fresh = || AdamW::new(vec![("w".into(), init.copy().set_requires_grad(true))], CFG);
        let mut straight = fresh();
        for _ in 0..10 {
            quadratic(&mut straight, &target, 1e-2);
        }
        let mut first = fresh();
        for _ in 0..5 {
            quadratic(&mut first, &target, 1e-2);
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("optimizer.safetensors");
        first.save(&path).unwrap();
        let mut resumed = fresh();
        tch::no_grad(|| resumed.params[0].copy_(&first.params[0]));
        resumed.load(&path).unwrap();
        assert_eq!(resumed.steps, 5);
        for _ in 0..5 {
            quadratic(&mut resumed, &target, 1e-2);
        }
        assert!(resumed.parameters()[0].equal(&straight.parameters()[0]));
        // A moment with the wrong shape is refused by name.
        let mut other = AdamW::new(
            vec![("w".into(), Tensor::zeros([3], (Kind::Float, Device::Cpu)))],
            CFG,
        );
        let err = other.load(&path).unwrap_err();
        assert!(err.contains("exp_avg.w"), "{err}");
    }
}
