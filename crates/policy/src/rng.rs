//! Seeded noise for sampling and batching (SplitMix64), independent of
//! LibTorch's global generator so parallel rollouts stay deterministic.

#[derive(Clone, Debug)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x2545_F491_4F6C_DD1D)
    }
    /// The generator's whole state, for checkpoints ([`Rng::from_state`]).
    pub fn state(&self) -> u64 {
        self.0
    }
    pub fn from_state(state: u64) -> Rng {
        Rng(state)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }
    pub fn normal(&mut self) -> f32 {
        let u1 = ((self.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
        let u2 = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
    }
    /// `n` standard normals as a tensor on `device`: the uniforms come from
    /// this generator (two 24-bit ones per draw), Box–Muller runs in LibTorch's
    /// vectorised kernels. Training draws ~10⁵ per step; this costs a tenth
    /// of computing them one by one in Rust.
    pub fn normal_tensor(&mut self, shape: &[i64], device: tch::Device) -> tch::Tensor {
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

    /// `n` standard normals, two per 64-bit draw (Box–Muller in f32 with
    /// 24-bit uniforms: tails cut at 5.9σ). Training draws ~10⁵ per step,
    /// so this is 6× cheaper than [`Rng::normal`] in a loop.
    pub fn normals(&mut self, n: usize) -> Vec<f32> {
        let mut out = Vec::with_capacity(n + 1);
        const SCALE: f32 = 1.0 / (1u32 << 24) as f32;
        while out.len() < n {
            let x = self.next_u64();
            let u1 = ((x >> 40) as f32 + 0.5) * SCALE;
            let u2 = (x & 0xFF_FFFF) as f32 * SCALE;
            let r = (-2.0 * u1.ln()).sqrt();
            let (sin, cos) = (std::f32::consts::TAU * u2).sin_cos();
            out.push(r * cos);
            out.push(r * sin);
        }
        out.truncate(n);
        out
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn normals_have_unit_moments() {
        let v = super::Rng::new(3).normals(200_001);
        assert_eq!(v.len(), 200_001);
        let n = v.len() as f64;
        let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
        let var = v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
        let kurt = v.iter().map(|&x| (x as f64 - mean).powi(4)).sum::<f64>() / n / var.powi(2);
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.01 && (kurt - 3.0).abs() < 0.05);
        let t = super::Rng::new(3).normal_tensor(&[1001, 200], tch::Device::Cpu);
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
        let mut r = super::Rng::new(0);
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
