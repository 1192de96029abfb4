//! The policies' generator: SplitMix64 from the shared
//! [`demo_score_data::rng`] module, salted with [`POLICY_STREAM`] (the
//! stream this crate always had), independent of LibTorch's global generator
//! so parallel rollouts stay deterministic. [`NormalTensor`] adds normals
//! drawn straight into a tensor.

pub use demo_score_data::rng::{SplitMix64 as Rng, POLICY_STREAM};

/// The policies' stream for `seed`.
pub fn seeded(seed: u64) -> Rng {
    Rng::salted(seed, POLICY_STREAM)
}

/// Standard normals as a tensor, from a [`Rng`].
pub trait NormalTensor {
    /// `n` standard normals as a tensor on `device`: the uniforms come from
    /// this generator (two 24-bit ones per draw), Box–Muller runs in LibTorch's
    /// vectorised kernels. Training draws ~10⁵ per step; this costs a tenth
    /// of computing them one by one in Rust.
    fn normal_tensor(&mut self, shape: &[i64], device: tch::Device) -> tch::Tensor;
}

impl NormalTensor for Rng {
    fn normal_tensor(&mut self, shape: &[i64], device: tch::Device) -> tch::Tensor {
        let n: i64 = shape.iter().product();
        let half = (n as usize).div_ceil(2);
        const SCALE: f32 = 1.0 / (1u32 << 24) as f32;
        let mut u = Vec::with_capacity(2 * half);
        for _ in 0..half {
            let x = self.next_u64();
            u.push(((x >> 40) as f32 + 0.5) * SCALE);
            u.push((x & 0xFF_FFFF) as f32 * SCALE);
        }
        let u = tch::Tensor::from_slice(&u)
            .view([half as i64, 2])
            .to_device(device);
        let r = (u.select(1, 0).log() * -2.0).sqrt();
        let theta = u.select(1, 1) * std::f64::consts::TAU;
        tch::Tensor::cat(&[&r * theta.cos(), r * theta.sin()], 0)
            .narrow(0, 0, n)
            .view(shape)
    }
}

/// Where a sampling call's noise comes from. A batch that stacks several
/// episodes' observations draws each episode's rows from that episode's own
/// generator ([`PerEpisode`]), so an episode gets the same noise batched as
/// alone.
pub trait Noise {
    /// `rows × per_row` standard normals, row-major.
    fn draw(&mut self, rows: usize, per_row: usize) -> Vec<f32>;
}

impl Noise for Rng {
    fn draw(&mut self, rows: usize, per_row: usize) -> Vec<f32> {
        self.normals(rows * per_row)
    }
}

/// Consecutive row groups, each from its own generator: `(generator, rows)`.
pub struct PerEpisode<'a>(pub Vec<(&'a mut Rng, usize)>);

impl Noise for PerEpisode<'_> {
    fn draw(&mut self, rows: usize, per_row: usize) -> Vec<f32> {
        let mut out = Vec::with_capacity(rows * per_row);
        for (rng, k) in &mut self.0 {
            out.extend(rng.normals(*k * per_row));
        }
        // A caller that miscounted gets zeros rather than a panic in a rollout.
        out.resize(rows * per_row, 0.0);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::NormalTensor;

    #[test]
    fn normals_have_unit_moments() {
        let v = super::seeded(3).normals(200_001);
        assert_eq!(v.len(), 200_001);
        let n = v.len() as f64;
        let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
        let var = v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
        let kurt = v.iter().map(|&x| (x as f64 - mean).powi(4)).sum::<f64>() / n / var.powi(2);
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.01 && (kurt - 3.0).abs() < 0.05);
        let t = super::seeded(3).normal_tensor(&[1001, 200], tch::Device::Cpu);
        assert_eq!(t.size(), vec![1001, 200]);
        let (m, v) = (
            t.mean(tch::Kind::Float).double_value(&[]),
            t.var(true).double_value(&[]),
        );
        assert!(m.abs() < 0.01 && (v - 1.0).abs() < 0.01, "{m} {v}");
    }

    #[test]
    #[ignore = "timing probe: cargo test --release -p demo-score-policy normals_cost -- --ignored"]
    fn normals_cost() {
        let mut r = super::seeded(0);
        let t = std::time::Instant::now();
        let mut s = 0f32;
        for _ in 0..100 {
            s += r.normals(256 * 224).iter().sum::<f32>();
        }
        eprintln!(
            "normals: {:.3} ms per 57k ({s})",
            t.elapsed().as_secs_f64() * 10.0
        );
        let t = std::time::Instant::now();
        for _ in 0..100 {
            s += r
                .normal_tensor(&[256, 224], tch::Device::Cpu)
                .sum(tch::Kind::Float)
                .double_value(&[]) as f32;
        }
        eprintln!(
            "normal_tensor: {:.3} ms per 57k ({s})",
            t.elapsed().as_secs_f64() * 10.0
        );
    }
}
