//! The step classifier: a tiny MLP (default [8, 8]) with ReLU, dropout and a
//! sigmoid output, trained with AdamW on a weighted BCE — written by hand.
//!
//! Why not tch: for a network this small, framework overhead per op dominates.
//! `demo-score perf curate` measures the hand-written version against a PyTorch
//! implementation of the same training. Weights are stored transposed
//! (`in × out`, row-major) so the inner loops run over the output dimension,
//! which is contiguous and vectorises.
//!
//! These per-state kernels serve any layer sizes; the paper's [8, 8] shape
//! trains and predicts sixteen states at a time in [`crate::lanes`] (the
//! per-state [8, 8] kernels stay as its reference: `--kernel per-state`).

use serde::{Deserialize, Serialize};

use crate::lanes;
use crate::rng::Rng;

/// The step classifier: a small ReLU MLP with a sigmoid output.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    /// Layer widths including input and the single output: `[in, h1, .., 1]`.
    pub sizes: Vec<usize>,
    /// Per layer, `sizes[l] × sizes[l+1]` values (transposed weight).
    pub weights: Vec<Vec<f32>>,
    /// Per layer, `sizes[l+1]` biases.
    pub biases: Vec<Vec<f32>>,
}

impl Mlp {
    /// PyTorch's default `nn.Linear` initialisation: U(−1/√in, 1/√in).
    pub fn new(input: usize, hidden: &[usize], rng: &mut Rng) -> Mlp {
        let mut sizes = vec![input];
        sizes.extend_from_slice(hidden);
        sizes.push(1);
        let mut weights = Vec::new();
        let mut biases = Vec::new();
        for l in 0..sizes.len() - 1 {
            let bound = 1.0 / (sizes[l] as f32).sqrt();
            weights.push(
                (0..sizes[l] * sizes[l + 1])
                    .map(|_| (rng.uniform() * 2.0 - 1.0) * bound)
                    .collect(),
            );
            biases.push(
                (0..sizes[l + 1])
                    .map(|_| (rng.uniform() * 2.0 - 1.0) * bound)
                    .collect(),
            );
        }
        Mlp {
            sizes,
            weights,
            biases,
        }
    }

    /// Layers with weights.
    pub fn num_layers(&self) -> usize {
        self.weights.len()
    }

    /// Input width.
    pub fn input_dims(&self) -> usize {
        self.sizes[0]
    }

    /// Logit for one state (evaluation mode: no dropout). `scratch` must hold
    /// `2 × max width` floats.
    #[inline]
    fn logit_one(&self, x: &[f32], scratch: &mut [f32]) -> f32 {
        let widest = *self.sizes.iter().max().unwrap_or(&1);
        let (a, b) = scratch.split_at_mut(widest);
        a[..x.len()].copy_from_slice(x);
        let mut cur = a;
        let mut next = b;
        let last = self.num_layers() - 1;
        for l in 0..self.num_layers() {
            let (n_in, n_out) = (self.sizes[l], self.sizes[l + 1]);
            let w = &self.weights[l];
            let out = &mut next[..n_out];
            out.copy_from_slice(&self.biases[l]);
            for i in 0..n_in {
                let xi = cur[i];
                let row = &w[i * n_out..(i + 1) * n_out];
                for (o, wv) in out.iter_mut().zip(row) {
                    *o += xi * wv;
                }
            }
            if l != last {
                for o in out.iter_mut() {
                    *o = o.max(0.0);
                }
            }
            std::mem::swap(&mut cur, &mut next);
        }
        cur[0]
    }

    /// The paper's [8, 8] shape, which gets fused fixed-width kernels.
    fn is_h8(&self) -> bool {
        self.sizes.len() == 4 && self.sizes[1] == H && self.sizes[2] == H && self.sizes[3] == 1
    }

    /// Logit of one state for the [8, 8] shape: fixed-width arrays, no bounds checks in the hot loop.
    #[inline]
    fn logit_h8(&self, x: &[f32]) -> f32 {
        let (w1, w2, w3) = (&self.weights[0], &self.weights[1], &self.weights[2]);
        let mut h1: [f32; H] = self.biases[0][..H].try_into().unwrap_or([0.0; H]);
        for (xi, row) in x.iter().zip(w1.chunks_exact(H)) {
            for o in 0..H {
                h1[o] += xi * row[o];
            }
        }
        let mut h2: [f32; H] = self.biases[1][..H].try_into().unwrap_or([0.0; H]);
        for (i, row) in w2.chunks_exact(H).enumerate() {
            let a = h1[i].max(0.0);
            for o in 0..H {
                h2[o] += a * row[o];
            }
        }
        let mut z = self.biases[2][0];
        for o in 0..H {
            z += h2[o].max(0.0) * w3[o];
        }
        z
    }

    /// Success probabilities of `states` (rows of `input_dims()` values).
    pub fn predict(&self, states: &[f32], out: &mut [f32]) {
        if lanes::handles(self) {
            lanes::logits_of_rows(self, states, out);
            out.iter_mut().for_each(|z| *z = sigmoid(*z));
            return;
        }
        self.predict_per_state(states, out);
    }

    /// Logits of `states` (rows of `input_dims()` values).
    pub fn logits(&self, states: &[f32], out: &mut [f32]) {
        if lanes::handles(self) {
            return lanes::logits_of_rows(self, states, out);
        }
        self.logits_per_state(states, out);
    }

    /// Mean unweighted BCE over `states` with `labels` (soft labels allowed).
    pub fn mean_bce(&self, states: &[f32], labels: &[f32]) -> f64 {
        if lanes::handles(self) {
            let packed = lanes::Packed::from_rows(states, self.input_dims());
            return lanes::bce_sum(self, &packed, labels) / labels.len().max(1) as f64;
        }
        self.mean_bce_per_state(states, labels)
    }

    /// [`Mlp::predict`] one state at a time (the reference for the lane kernels).
    pub fn predict_per_state(&self, states: &[f32], out: &mut [f32]) {
        let d = self.input_dims();
        if self.is_h8() {
            for (x, p) in states.chunks_exact(d).zip(out.iter_mut()) {
                *p = sigmoid(self.logit_h8(x));
            }
            return;
        }
        let widest = *self.sizes.iter().max().unwrap_or(&1);
        let mut scratch = vec![0f32; 2 * widest];
        for (x, p) in states.chunks_exact(d).zip(out.iter_mut()) {
            *p = sigmoid(self.logit_one(x, &mut scratch));
        }
    }

    /// [`Mlp::logits`] one state at a time.
    pub fn logits_per_state(&self, states: &[f32], out: &mut [f32]) {
        let d = self.input_dims();
        if self.is_h8() {
            for (x, z) in states.chunks_exact(d).zip(out.iter_mut()) {
                *z = self.logit_h8(x);
            }
            return;
        }
        let widest = *self.sizes.iter().max().unwrap_or(&1);
        let mut scratch = vec![0f32; 2 * widest];
        for (x, z) in states.chunks_exact(d).zip(out.iter_mut()) {
            *z = self.logit_one(x, &mut scratch);
        }
    }

    /// [`Mlp::mean_bce`] one state at a time.
    pub fn mean_bce_per_state(&self, states: &[f32], labels: &[f32]) -> f64 {
        let d = self.input_dims();
        if self.is_h8() {
            let sum: f64 = states
                .chunks_exact(d)
                .zip(labels)
                .map(|(x, &y)| bce_with_logit(self.logit_h8(x), y) as f64)
                .sum();
            return sum / labels.len().max(1) as f64;
        }
        let widest = *self.sizes.iter().max().unwrap_or(&1);
        let mut scratch = vec![0f32; 2 * widest];
        let mut sum = 0f64;
        for (x, &y) in states.chunks_exact(d).zip(labels) {
            sum += bce_with_logit(self.logit_one(x, &mut scratch), y) as f64;
        }
        sum / labels.len().max(1) as f64
    }
}

/// Width of the hidden layers the fused kernels are specialised for.
const H: usize = 8;

/// The logistic function.
#[inline]
pub fn sigmoid(z: f32) -> f32 {
    1.0 / (1.0 + (-z).exp())
}

/// Numerically stable BCE from a logit: max(z,0) − z·y + log(1 + e^−|z|).
#[inline]
pub fn bce_with_logit(z: f32, y: f32) -> f32 {
    z.max(0.0) - z * y + (-z.abs()).exp().ln_1p()
}

/// AdamW with PyTorch's semantics (decoupled weight decay, bias correction).
#[derive(Debug, Clone)]
pub struct AdamW {
    /// Learning rate.
    pub lr: f32,
    /// Decoupled weight decay.
    pub weight_decay: f32,
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Added to the second moment's root.
    pub eps: f32,
    step: i32,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
}

impl AdamW {
    /// AdamW for `model`'s parameters (PyTorch's default betas and eps).
    pub fn new(model: &Mlp, lr: f32, weight_decay: f32) -> AdamW {
        let shapes: Vec<usize> = model
            .weights
            .iter()
            .chain(&model.biases)
            .map(Vec::len)
            .collect();
        AdamW {
            lr,
            weight_decay,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            step: 0,
            m: shapes.iter().map(|&n| vec![0.0; n]).collect(),
            v: shapes.iter().map(|&n| vec![0.0; n]).collect(),
        }
    }

    /// One update of `model` from `grads`.
    pub fn update(&mut self, model: &mut Mlp, grads: &Grads) {
        self.step += 1;
        let bc1 = 1.0 - self.beta1.powi(self.step);
        let bc2 = 1.0 - self.beta2.powi(self.step);
        let step_size = self.lr / bc1;
        let bc2_sqrt = bc2.sqrt();
        let params = model.weights.iter_mut().chain(model.biases.iter_mut());
        let gs = grads.weights.iter().chain(&grads.biases);
        for (k, (p, g)) in params.zip(gs).enumerate() {
            let (m, v) = (&mut self.m[k], &mut self.v[k]);
            for j in 0..p.len() {
                p[j] *= 1.0 - self.lr * self.weight_decay;
                m[j] = self.beta1 * m[j] + (1.0 - self.beta1) * g[j];
                v[j] = self.beta2 * v[j] + (1.0 - self.beta2) * g[j] * g[j];
                p[j] -= step_size * m[j] / (v[j].sqrt() / bc2_sqrt + self.eps);
            }
        }
    }
}

/// Gradients, shaped like the model's parameters.
#[derive(Debug, Clone)]
pub struct Grads {
    /// Per layer, like [`Mlp::weights`].
    pub weights: Vec<Vec<f32>>,
    /// Per layer, like [`Mlp::biases`].
    pub biases: Vec<Vec<f32>>,
}

/// Reusable buffers for one training step (so the hot loop never allocates).
pub struct Trainer {
    /// Dropout between hidden layers.
    pub dropout: f32,
    acts: Vec<Vec<f32>>,
    masks: Vec<Vec<f32>>,
    deltas: Vec<Vec<f32>>,
    /// The last step's gradients.
    pub grads: Grads,
}

impl Trainer {
    /// Buffers for batches of up to `batch` states.
    pub fn new(model: &Mlp, batch: usize, dropout: f32) -> Trainer {
        let s = &model.sizes;
        Trainer {
            dropout,
            acts: s.iter().map(|&n| vec![0.0; n * batch]).collect(),
            masks: s.iter().map(|&n| vec![1.0; n * batch]).collect(),
            deltas: s.iter().map(|&n| vec![0.0; n * batch]).collect(),
            grads: Grads {
                weights: model.weights.iter().map(|w| vec![0.0; w.len()]).collect(),
                biases: model.biases.iter().map(|b| vec![0.0; b.len()]).collect(),
            },
        }
    }

    /// Forward + backward on one batch; fills `self.grads` with the gradient of
    /// mean_b(w_b · BCE(z_b, y_b)) and returns that loss.
    pub fn step(&mut self, model: &Mlp, x: &[f32], y: &[f32], w: &[f32], rng: &mut Rng) -> f32 {
        if model.is_h8() {
            return self.step_h8(model, x, y, w, rng);
        }
        self.step_generic(model, x, y, w, rng)
    }

    /// Any layer sizes; ReLU gate and dropout mask stored per unit.
    fn step_generic(&mut self, model: &Mlp, x: &[f32], y: &[f32], w: &[f32], rng: &mut Rng) -> f32 {
        let b = y.len();
        let layers = model.num_layers();
        let s = &model.sizes;
        self.acts[0][..b * s[0]].copy_from_slice(x);
        let keep = 1.0 - self.dropout;
        for l in 0..layers {
            let (n_in, n_out) = (s[l], s[l + 1]);
            let (lo, hi) = self.acts.split_at_mut(l + 1);
            let a_in = &lo[l];
            let a_out = &mut hi[0];
            let wt = &model.weights[l];
            let bias = &model.biases[l];
            let hidden = l + 1 < layers;
            let mask = &mut self.masks[l + 1];
            for r in 0..b {
                let out = &mut a_out[r * n_out..(r + 1) * n_out];
                out.copy_from_slice(bias);
                let xin = &a_in[r * n_in..(r + 1) * n_in];
                for i in 0..n_in {
                    let xi = xin[i];
                    let row = &wt[i * n_out..(i + 1) * n_out];
                    for (o, wv) in out.iter_mut().zip(row) {
                        *o += xi * wv;
                    }
                }
                if hidden {
                    let m = &mut mask[r * n_out..(r + 1) * n_out];
                    for (o, mv) in out.iter_mut().zip(m.iter_mut()) {
                        // Inverted dropout on the ReLU output; the mask also carries ReLU's gate.
                        let on = *o > 0.0 && (self.dropout == 0.0 || rng.uniform() < keep);
                        *mv = if on { 1.0 / keep } else { 0.0 };
                        *o *= *mv;
                    }
                }
            }
        }
        // Output delta: d/dz of mean_b w_b·BCE = w_b (σ(z) − y) / B.
        let mut loss = 0f32;
        let inv_b = 1.0 / b as f32;
        {
            let z = &self.acts[layers];
            let d = &mut self.deltas[layers];
            for r in 0..b {
                loss += w[r] * bce_with_logit(z[r], y[r]);
                d[r] = w[r] * (sigmoid(z[r]) - y[r]) * inv_b;
            }
        }
        for l in (0..layers).rev() {
            let (n_in, n_out) = (s[l], s[l + 1]);
            let gw = &mut self.grads.weights[l];
            let gb = &mut self.grads.biases[l];
            gw.iter_mut().for_each(|g| *g = 0.0);
            gb.iter_mut().for_each(|g| *g = 0.0);
            let (dlo, dhi) = self.deltas.split_at_mut(l + 1);
            let d_out = &dhi[0];
            let d_in = &mut dlo[l];
            let a_in = &self.acts[l];
            let wt = &model.weights[l];
            let mask_in = &self.masks[l];
            for r in 0..b {
                let dr = &d_out[r * n_out..(r + 1) * n_out];
                for (g, dv) in gb.iter_mut().zip(dr) {
                    *g += dv;
                }
                let xin = &a_in[r * n_in..(r + 1) * n_in];
                for i in 0..n_in {
                    let grow = &mut gw[i * n_out..(i + 1) * n_out];
                    let xi = xin[i];
                    for (g, dv) in grow.iter_mut().zip(dr) {
                        *g += xi * dv;
                    }
                }
                if l > 0 {
                    let di = &mut d_in[r * n_in..(r + 1) * n_in];
                    let m = &mask_in[r * n_in..(r + 1) * n_in];
                    for i in 0..n_in {
                        let row = &wt[i * n_out..(i + 1) * n_out];
                        let mut acc = 0f32;
                        for (wv, dv) in row.iter().zip(dr) {
                            acc += wv * dv;
                        }
                        di[i] = acc * m[i];
                    }
                }
            }
        }
        loss * inv_b
    }
}

/// Dropout masks for 8 units from 2 random words: unit kept when its 16-bit
/// lane is below round(keep·2¹⁶); kept units scaled by 2¹⁶/threshold.
#[inline]
fn mask8(dropout: f32, rng: &mut Rng) -> [f32; H] {
    {
        if dropout == 0.0 {
            return [1.0; H];
        }
        let threshold = ((1.0 - dropout) * 65536.0).round().clamp(1.0, 65536.0) as u32;
        let scale = 65536.0 / threshold as f32;
        let (a, b) = (rng.next_u64(), rng.next_u64());
        let mut m = [0f32; H];
        for (k, mv) in m.iter_mut().enumerate() {
            let word = if k < 4 { a } else { b };
            let lane = ((word >> (16 * (k % 4))) & 0xFFFF) as u32;
            *mv = if lane < threshold { scale } else { 0.0 };
        }
        m
    }
}

impl Trainer {
    /// The fused [8, 8] training step: forward and backward per sample in
    /// registers, accumulating gradients directly.
    fn step_h8(&mut self, model: &Mlp, x: &[f32], y: &[f32], w: &[f32], rng: &mut Rng) -> f32 {
        let b = y.len();
        let d = model.input_dims();
        let (w1, w2, w3) = (&model.weights[0], &model.weights[1], &model.weights[2]);
        let (b1, b2, b3) = (&model.biases[0], &model.biases[1], model.biases[2][0]);
        let dropout = self.dropout;
        let gw1 = &mut self.grads.weights[0];
        gw1.fill(0.0);
        let mut gw2 = [0f32; H * H];
        let mut gw3 = [0f32; H];
        let (mut gb1, mut gb2, mut gb3) = ([0f32; H], [0f32; H], 0f32);
        let inv_b = 1.0 / b as f32;
        let mut loss = 0f32;
        for r in 0..b {
            let xr = &x[r * d..(r + 1) * d];
            let mut h1: [f32; H] = b1[..H].try_into().unwrap_or([0.0; H]);
            for (xi, row) in xr.iter().zip(w1.chunks_exact(H)) {
                for o in 0..H {
                    h1[o] += xi * row[o];
                }
            }
            let m1 = mask8(dropout, rng);
            let mut g1 = [0f32; H]; // ReLU gate × dropout scale
            for o in 0..H {
                g1[o] = if h1[o] > 0.0 { m1[o] } else { 0.0 };
                h1[o] *= g1[o];
            }
            let mut h2: [f32; H] = b2[..H].try_into().unwrap_or([0.0; H]);
            for (i, row) in w2.chunks_exact(H).enumerate() {
                for o in 0..H {
                    h2[o] += h1[i] * row[o];
                }
            }
            let m2 = mask8(dropout, rng);
            let mut g2 = [0f32; H];
            let mut z = b3;
            for o in 0..H {
                g2[o] = if h2[o] > 0.0 { m2[o] } else { 0.0 };
                h2[o] *= g2[o];
                z += h2[o] * w3[o];
            }
            loss += w[r] * bce_with_logit(z, y[r]);
            let dz = w[r] * (sigmoid(z) - y[r]) * inv_b;
            gb3 += dz;
            let mut d2 = [0f32; H];
            for o in 0..H {
                gw3[o] += dz * h2[o];
                d2[o] = dz * w3[o] * g2[o];
                gb2[o] += d2[o];
            }
            let mut d1 = [0f32; H];
            for (i, (grow, row)) in gw2.chunks_exact_mut(H).zip(w2.chunks_exact(H)).enumerate() {
                let mut acc = 0f32;
                for o in 0..H {
                    grow[o] += h1[i] * d2[o];
                    acc += row[o] * d2[o];
                }
                d1[i] = acc * g1[i];
            }
            for o in 0..H {
                gb1[o] += d1[o];
            }
            for (xi, grow) in xr.iter().zip(gw1.chunks_exact_mut(H)) {
                for o in 0..H {
                    grow[o] += xi * d1[o];
                }
            }
        }
        self.grads.weights[1].copy_from_slice(&gw2);
        self.grads.weights[2].copy_from_slice(&gw3);
        self.grads.biases[0].copy_from_slice(&gb1);
        self.grads.biases[1].copy_from_slice(&gb2);
        self.grads.biases[2][0] = gb3;
        loss * inv_b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loss_of(model: &Mlp, x: &[f32], y: &[f32], w: &[f32]) -> f64 {
        let mut p = vec![0f32; y.len()];
        let d = model.input_dims();
        let widest = *model.sizes.iter().max().unwrap();
        let mut scratch = vec![0f32; 2 * widest];
        for (k, xs) in x.chunks(d).enumerate() {
            p[k] = model.logit_one(xs, &mut scratch);
        }
        p.iter()
            .zip(y)
            .zip(w)
            .map(|((&z, &y), &w)| (w * bce_with_logit(z, y)) as f64)
            .sum::<f64>()
            / y.len() as f64
    }

    #[test]
    fn gradients_match_finite_differences() {
        let mut rng = Rng::new(5);
        let model = Mlp::new(3, &[4, 5], &mut rng);
        let x: Vec<f32> = (0..6 * 3).map(|_| rng.normal()).collect();
        let y = vec![1.0, 0.0, 0.3, 1.0, 0.0, 0.7];
        let w = vec![4.0 / 3.0, 1.0 / 3.0, 0.63, 4.0 / 3.0, 1.0 / 3.0, 1.03];
        let mut t = Trainer::new(&model, 6, 0.0);
        let loss = t.step(&model, &x, &y, &w, &mut rng);
        assert!((loss as f64 - loss_of(&model, &x, &y, &w)).abs() < 1e-5);
        let eps = 1e-3;
        for l in 0..model.num_layers() {
            for j in 0..model.weights[l].len() {
                let mut plus = model.clone();
                plus.weights[l][j] += eps;
                let mut minus = model.clone();
                minus.weights[l][j] -= eps;
                let num =
                    (loss_of(&plus, &x, &y, &w) - loss_of(&minus, &x, &y, &w)) / (2.0 * eps as f64);
                let ana = t.grads.weights[l][j] as f64;
                assert!(
                    (num - ana).abs() < 2e-3 * (1.0 + num.abs()),
                    "layer {l} w{j}: {num} vs {ana}"
                );
            }
            for j in 0..model.biases[l].len() {
                let mut plus = model.clone();
                plus.biases[l][j] += eps;
                let mut minus = model.clone();
                minus.biases[l][j] -= eps;
                let num =
                    (loss_of(&plus, &x, &y, &w) - loss_of(&minus, &x, &y, &w)) / (2.0 * eps as f64);
                assert!((num - t.grads.biases[l][j] as f64).abs() < 2e-3 * (1.0 + num.abs()));
            }
        }
    }

    #[test]
    fn fused_h8_kernels_match_the_generic_ones() {
        let mut rng = Rng::new(9);
        let model = Mlp::new(5, &[8, 8], &mut rng);
        assert!(model.is_h8());
        let x: Vec<f32> = (0..7 * 5).map(|_| rng.normal()).collect();
        let y = vec![1.0, 0.0, 0.5, 1.0, 0.0, 0.2, 1.0];
        let w: Vec<f32> = y.iter().map(|l| l + 1.0 / 3.0).collect();
        let mut fast = Trainer::new(&model, 7, 0.0);
        let lf = fast.step(&model, &x, &y, &w, &mut rng);
        // The generic path, forced by comparing against finite differences of logit_one.
        assert!((lf as f64 - loss_of(&model, &x, &y, &w)).abs() < 1e-5);
        let mut slow = Trainer::new(&model, 7, 0.0);
        let ls = slow.step_generic(&model, &x, &y, &w, &mut rng);
        assert!((lf - ls).abs() < 1e-5);
        for l in 0..3 {
            for (a, b) in fast.grads.weights[l].iter().zip(&slow.grads.weights[l]) {
                assert!((a - b).abs() < 1e-5, "layer {l}: {a} vs {b}");
            }
            for (a, b) in fast.grads.biases[l].iter().zip(&slow.grads.biases[l]) {
                assert!((a - b).abs() < 1e-5);
            }
        }
        let mut p = vec![0f32; 7];
        model.predict(&x, &mut p);
        let mut scratch = vec![0f32; 16];
        for (k, xs) in x.chunks(5).enumerate() {
            assert!((p[k] - sigmoid(model.logit_one(xs, &mut scratch))).abs() < 1e-6);
        }
    }

    #[test]
    fn dropout_masks_keep_the_right_fraction() {
        let mut rng = Rng::new(2);
        let mut kept = 0;
        let mut mean = 0f64;
        for _ in 0..20000 {
            for v in mask8(0.3, &mut rng) {
                kept += (v > 0.0) as usize;
                mean += v as f64;
            }
        }
        let frac = kept as f64 / 160000.0;
        assert!((frac - 0.7).abs() < 0.01, "{frac}");
        assert!(
            (mean / 160000.0 - 1.0).abs() < 0.01,
            "inverted dropout keeps the mean"
        );
    }

    #[test]
    fn learns_a_separable_problem() {
        let mut rng = Rng::new(1);
        let mut model = Mlp::new(2, &[8, 8], &mut rng);
        let n = 512;
        let x: Vec<f32> = (0..n * 2).map(|_| rng.normal()).collect();
        let y: Vec<f32> = x
            .chunks(2)
            .map(|p| if p[0] + p[1] > 0.0 { 1.0 } else { 0.0 })
            .collect();
        let w = vec![1.0; n];
        let mut opt = AdamW::new(&model, 1e-2, 0.0);
        let mut t = Trainer::new(&model, n, 0.0);
        let before = model.mean_bce(&x, &y);
        for _ in 0..300 {
            t.step(&model, &x, &y, &w, &mut rng);
            opt.update(&mut model, &t.grads);
        }
        let after = model.mean_bce(&x, &y);
        assert!(after < 0.15 && after < before / 3.0, "{before} -> {after}");
    }
}
