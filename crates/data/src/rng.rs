//! The seeded random number generators every crate uses, owned here so that
//! results depend only on the seed and this file, never on a dependency's
//! version: same seed, same scores, same policies, forever.
//!
//! Two generators, each kept bit for bit as the crates first used them (so
//! seeded figures stay put):
//!
//! - [`SplitMix64`]: one `u64` of state, which checkpoints save and restore
//!   ([`SplitMix64::state`]); simulators' resets and noise, and policies'
//!   batching and sampling. Each user salts the seed with its own stream
//!   constant ([`SIM_STREAM`], [`POLICY_STREAM`]), so the same seed gives
//!   the simulator and the policy unrelated streams.
//! - [`Xoshiro256pp`] (xoshiro256++ seeded by SplitMix64): the classifiers'
//!   initialisation, batches and splits, with independent sub-streams per
//!   candidate ([`Xoshiro256pp::derive`]).
//!
//! ```
//! use demo_score_data::rng::{SplitMix64, Xoshiro256pp, SIM_STREAM};
//!
//! let mut a = SplitMix64::salted(7, SIM_STREAM);
//! let mut b = SplitMix64::from_state(a.state());
//! assert_eq!(a.next_u64(), b.next_u64());
//! let x = Xoshiro256pp::new(7).uniform();
//! assert!((0.0..1.0).contains(&x));
//! ```

/// The simulators' salt: `SplitMix64::salted(seed, SIM_STREAM)`.
pub const SIM_STREAM: u64 = 0x5DEE_CE66_D1CE_4E5B;
/// The policies' salt: `SplitMix64::salted(seed, POLICY_STREAM)`.
pub const POLICY_STREAM: u64 = 0x2545_F491_4F6C_DD1D;

fn splitmix(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A uniform in [0, 1) from the top 24 bits.
fn unit24(x: u64) -> f32 {
    (x >> 40) as f32 / (1u64 << 24) as f32
}

/// A standard normal from two draws (Box–Muller in f64).
fn box_muller(a: u64, b: u64) -> f32 {
    let u1 = ((a >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = (b >> 11) as f64 / (1u64 << 53) as f64;
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

/// SplitMix64: fast, one word of state.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SplitMix64(u64);

impl SplitMix64 {
    /// The stream of `seed` for the user whose salt is `salt`.
    pub fn salted(seed: u64, salt: u64) -> SplitMix64 {
        SplitMix64(seed ^ salt)
    }
    /// The generator whose whole state is `state` (as saved by [`SplitMix64::state`]).
    pub fn from_state(state: u64) -> SplitMix64 {
        SplitMix64(state)
    }
    /// The whole state, for checkpoints.
    pub fn state(&self) -> u64 {
        self.0
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        splitmix(&mut self.0)
    }
    /// Uniform in [lo, hi) (24-bit resolution).
    pub fn uniform(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * unit24(self.next_u64())
    }
    /// Uniform integer in 0..n.
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }
    /// Standard normal (Box–Muller, two draws).
    pub fn normal(&mut self) -> f32 {
        let a = self.next_u64();
        let b = self.next_u64();
        box_muller(a, b)
    }
    /// `n` standard normals, two per 64-bit draw (Box–Muller in f32 with
    /// 24-bit uniforms: tails cut at 5.9σ). Training draws ~10⁵ per step,
    /// so this is 6× cheaper than [`SplitMix64::normal`] in a loop.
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

/// xoshiro256++ seeded by SplitMix64.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Xoshiro256pp {
    s: [u64; 4],
}

impl Xoshiro256pp {
    /// The stream of `seed`.
    pub fn new(seed: u64) -> Xoshiro256pp {
        let mut x = seed;
        Xoshiro256pp {
            s: [
                splitmix(&mut x),
                splitmix(&mut x),
                splitmix(&mut x),
                splitmix(&mut x),
            ],
        }
    }

    /// An independent stream for sub-task `k` (a candidate, a fold).
    pub fn derive(seed: u64, k: u64) -> Xoshiro256pp {
        let mut x = seed ^ k.wrapping_mul(0xD1B5_4A32_D192_ED03);
        Xoshiro256pp::new(splitmix(&mut x))
    }

    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let r = (self.s[0].wrapping_add(self.s[3]))
            .rotate_left(23)
            .wrapping_add(self.s[0]);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        r
    }

    /// Uniform in [0, 1) (24-bit resolution).
    pub fn uniform(&mut self) -> f32 {
        unit24(self.next_u64())
    }

    /// Standard normal (Box–Muller, two draws).
    pub fn normal(&mut self) -> f32 {
        let a = self.next_u64();
        let b = self.next_u64();
        box_muller(a, b)
    }

    /// Uniform integer in 0..n.
    pub fn below(&mut self, n: usize) -> usize {
        ((self.next_u64() as u128 * n as u128) >> 64) as usize
    }

    /// Fisher–Yates shuffle.
    pub fn shuffle<T>(&mut self, v: &mut [T]) {
        for i in (1..v.len()).rev() {
            let j = self.below(i + 1);
            v.swap(i, j);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first draws of each stream, recorded before the generators moved
    /// here from `sim`, `policy` and `curate`: a change to these numbers
    /// changes every seeded result.
    #[test]
    fn streams_are_the_ones_the_crates_always_had() {
        let sim = SplitMix64::salted(0, SIM_STREAM).next_u64();
        let policy = SplitMix64::salted(0, POLICY_STREAM).next_u64();
        let curate = Xoshiro256pp::new(0).next_u64();
        let derived = Xoshiro256pp::derive(3, 1).next_u64();
        assert_eq!(
            [sim, policy, curate, derived],
            [SIM_FIRST, POLICY_FIRST, CURATE_FIRST, DERIVED_FIRST]
        );
    }

    const SIM_FIRST: u64 = 0x95b1_6f87_c43b_de85;
    const POLICY_FIRST: u64 = 0xc0e1_6b16_3a85_a4dc;
    const CURATE_FIRST: u64 = 0x5317_5d61_490b_23df;
    const DERIVED_FIRST: u64 = 0x1965_2f03_6168_17f7;

    #[test]
    fn same_seed_same_stream_and_sane_moments() {
        let mut a = Xoshiro256pp::new(3);
        let mut b = Xoshiro256pp::new(3);
        assert!((0..100).all(|_| a.next_u64() == b.next_u64()));
        let mut r = Xoshiro256pp::new(1);
        let xs: Vec<f32> = (0..20000).map(|_| r.normal()).collect();
        let mean = xs.iter().sum::<f32>() / xs.len() as f32;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / xs.len() as f32;
        assert!(
            mean.abs() < 0.03 && (var - 1.0).abs() < 0.05,
            "{mean} {var}"
        );
        assert_ne!(
            Xoshiro256pp::derive(1, 0).next_u64(),
            Xoshiro256pp::derive(1, 1).next_u64()
        );
        let v = SplitMix64::salted(3, POLICY_STREAM).normals(200_001);
        let n = v.len() as f64;
        let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
        let var = v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
        assert!(mean.abs() < 0.01 && (var - 1.0).abs() < 0.01);
    }
}
