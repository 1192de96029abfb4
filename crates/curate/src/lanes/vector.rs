//! Sixteen f32 lanes, three ways: one AVX-512 register, two AVX2 registers,
//! or a plain array. The kernels are generic over [`Vector`]; each operation
//! is the same IEEE operation in every implementation (fused multiply-add
//! included, and `max`/`min`/comparisons with x86's semantics), so the three
//! give the same bits.
//!
//! Why explicit intrinsics rather than loops for the compiler to vectorise:
//! tried first, LLVM vectorised some of the kernel's loops along the wrong
//! dimension (with scatters) and left others scalar; the explicit types make
//! the generated code what the kernel says.

#![allow(clippy::needless_range_loop)]

use super::{LANES, V};

/// Sixteen f32 lanes.
pub(super) trait Vector: Copy {
    fn splat(x: f32) -> Self;
    fn load(a: &V) -> Self;
    fn store(self, a: &mut V);
    /// `self · b + c`, rounded once.
    fn fma(self, b: Self, c: Self) -> Self;
    fn add(self, b: Self) -> Self;
    fn sub(self, b: Self) -> Self;
    fn mul(self, b: Self) -> Self;
    fn div(self, b: Self) -> Self;
    /// `if self > b { self } else { b }`, lane by lane.
    fn max(self, b: Self) -> Self;
    /// `if self < b { self } else { b }`, lane by lane.
    fn min(self, b: Self) -> Self;
    /// `if self > b { t } else { f }`, lane by lane.
    fn select_gt(self, b: Self, t: Self, f: Self) -> Self;
    /// `if self == b { t } else { f }`, lane by lane.
    fn select_eq(self, b: Self, t: Self, f: Self) -> Self;
    /// 2^self for lanes holding integers in [−126, 127].
    fn pow2i(self) -> Self;
    /// `scale` where `self > 0` and bit `bit` of `keep` is set, else 0.
    fn gate(self, keep: &[u32; LANES], bit: u32, scale: f32) -> Self;
    /// Bit `4q + j` set where 16-bit lane `j` of `words[q]` is below `t`
    /// (`t` in [1, 65535]).
    fn keep_bits(words: &[u64; 4], t: u32) -> u32;
}

/// [`Vector::keep_bits`], one lane at a time.
#[inline(always)]
fn keep_bits_scalar(words: &[u64; 4], t: u32) -> u32 {
    let mut bits = 0u32;
    for (q, word) in words.iter().enumerate() {
        for j in 0..4 {
            let lane = ((word >> (16 * j)) & 0xFFFF) as u32;
            bits |= ((lane < t) as u32) << (4 * q + j);
        }
    }
    bits
}

/// A plain array: the portable implementation (and the reference).
#[derive(Clone, Copy)]
pub(super) struct Portable(V);

impl Portable {
    #[inline(always)]
    fn map2(self, b: Self, f: impl Fn(f32, f32) -> f32) -> Self {
        let mut r = self.0;
        for (x, y) in r.iter_mut().zip(b.0) {
            *x = f(*x, y);
        }
        Portable(r)
    }
}

impl Vector for Portable {
    #[inline(always)]
    fn splat(x: f32) -> Self {
        Portable([x; LANES])
    }
    #[inline(always)]
    fn load(a: &V) -> Self {
        Portable(*a)
    }
    #[inline(always)]
    fn store(self, a: &mut V) {
        *a = self.0;
    }
    #[inline(always)]
    fn fma(self, b: Self, c: Self) -> Self {
        let mut r = c.0;
        for l in 0..LANES {
            r[l] = self.0[l].mul_add(b.0[l], r[l]);
        }
        Portable(r)
    }
    #[inline(always)]
    fn add(self, b: Self) -> Self {
        self.map2(b, |x, y| x + y)
    }
    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        self.map2(b, |x, y| x - y)
    }
    #[inline(always)]
    fn mul(self, b: Self) -> Self {
        self.map2(b, |x, y| x * y)
    }
    #[inline(always)]
    fn div(self, b: Self) -> Self {
        self.map2(b, |x, y| x / y)
    }
    #[inline(always)]
    fn max(self, b: Self) -> Self {
        self.map2(b, |x, y| if x > y { x } else { y })
    }
    #[inline(always)]
    fn min(self, b: Self) -> Self {
        self.map2(b, |x, y| if x < y { x } else { y })
    }
    #[inline(always)]
    fn select_gt(self, b: Self, t: Self, f: Self) -> Self {
        let mut r = f.0;
        for l in 0..LANES {
            if self.0[l] > b.0[l] {
                r[l] = t.0[l];
            }
        }
        Portable(r)
    }
    #[inline(always)]
    fn select_eq(self, b: Self, t: Self, f: Self) -> Self {
        let mut r = f.0;
        for l in 0..LANES {
            if self.0[l] == b.0[l] {
                r[l] = t.0[l];
            }
        }
        Portable(r)
    }
    #[inline(always)]
    fn pow2i(self) -> Self {
        let mut r = self.0;
        for x in r.iter_mut() {
            *x = f32::from_bits(((*x as i32 + 127) as u32) << 23);
        }
        Portable(r)
    }
    #[inline(always)]
    fn gate(self, keep: &[u32; LANES], bit: u32, scale: f32) -> Self {
        let mut r = [0.0; LANES];
        for l in 0..LANES {
            if self.0[l] > 0.0 && keep[l] & (1 << bit) != 0 {
                r[l] = scale;
            }
        }
        Portable(r)
    }
    #[inline(always)]
    fn keep_bits(words: &[u64; 4], t: u32) -> u32 {
        keep_bits_scalar(words, t)
    }
}

#[cfg(target_arch = "x86_64")]
pub(super) use x86::{Avx2, Avx512};

/// SAFETY (for every `unsafe` block below): these types are instantiated only
/// inside the `#[target_feature]` variants of the `multiversion!` kernels,
/// which run only where `isa()` detected the features on this CPU; the
/// loads and stores go through `&V`/`&[u32; 16]` (64 bytes, unaligned ops).
#[cfg(target_arch = "x86_64")]
#[allow(unsafe_code)]
mod x86 {
    use super::{Vector, LANES, V};
    use std::arch::x86_64::*;

    /// One AVX-512 register.
    #[derive(Clone, Copy)]
    pub(in crate::lanes) struct Avx512(__m512);

    impl Vector for Avx512 {
        #[inline(always)]
        fn splat(x: f32) -> Self {
            Avx512(unsafe { _mm512_set1_ps(x) })
        }
        #[inline(always)]
        fn load(a: &V) -> Self {
            Avx512(unsafe { _mm512_loadu_ps(a.as_ptr()) })
        }
        #[inline(always)]
        fn store(self, a: &mut V) {
            unsafe { _mm512_storeu_ps(a.as_mut_ptr(), self.0) }
        }
        #[inline(always)]
        fn fma(self, b: Self, c: Self) -> Self {
            Avx512(unsafe { _mm512_fmadd_ps(self.0, b.0, c.0) })
        }
        #[inline(always)]
        fn add(self, b: Self) -> Self {
            Avx512(unsafe { _mm512_add_ps(self.0, b.0) })
        }
        #[inline(always)]
        fn sub(self, b: Self) -> Self {
            Avx512(unsafe { _mm512_sub_ps(self.0, b.0) })
        }
        #[inline(always)]
        fn mul(self, b: Self) -> Self {
            Avx512(unsafe { _mm512_mul_ps(self.0, b.0) })
        }
        #[inline(always)]
        fn div(self, b: Self) -> Self {
            Avx512(unsafe { _mm512_div_ps(self.0, b.0) })
        }
        #[inline(always)]
        fn max(self, b: Self) -> Self {
            // x86's max returns the second operand unless the first is greater.
            Avx512(unsafe { _mm512_max_ps(self.0, b.0) })
        }
        #[inline(always)]
        fn min(self, b: Self) -> Self {
            Avx512(unsafe { _mm512_min_ps(self.0, b.0) })
        }
        #[inline(always)]
        fn select_gt(self, b: Self, t: Self, f: Self) -> Self {
            unsafe {
                let m = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(self.0, b.0);
                Avx512(_mm512_mask_blend_ps(m, f.0, t.0))
            }
        }
        #[inline(always)]
        fn select_eq(self, b: Self, t: Self, f: Self) -> Self {
            unsafe {
                let m = _mm512_cmp_ps_mask::<_CMP_EQ_OQ>(self.0, b.0);
                Avx512(_mm512_mask_blend_ps(m, f.0, t.0))
            }
        }
        #[inline(always)]
        fn pow2i(self) -> Self {
            unsafe {
                let n = _mm512_cvttps_epi32(self.0);
                let e = _mm512_slli_epi32::<23>(_mm512_add_epi32(n, _mm512_set1_epi32(127)));
                Avx512(_mm512_castsi512_ps(e))
            }
        }
        #[inline(always)]
        fn gate(self, keep: &[u32; LANES], bit: u32, scale: f32) -> Self {
            unsafe {
                let k = _mm512_loadu_si512(keep.as_ptr().cast());
                let kept = _mm512_test_epi32_mask(k, _mm512_set1_epi32(1 << bit));
                let on = _mm512_cmp_ps_mask::<_CMP_GT_OQ>(self.0, _mm512_setzero_ps());
                Avx512(_mm512_maskz_mov_ps(kept & on, _mm512_set1_ps(scale)))
            }
        }
        #[inline(always)]
        fn keep_bits(words: &[u64; 4], t: u32) -> u32 {
            // The four words are sixteen u16 lanes in exactly the bit order wanted.
            unsafe {
                let v = _mm256_loadu_si256(words.as_ptr().cast());
                _mm256_cmplt_epu16_mask(v, _mm256_set1_epi16(t as u16 as i16)) as u32
            }
        }
    }

    /// Two AVX2 registers.
    #[derive(Clone, Copy)]
    pub(in crate::lanes) struct Avx2(__m256, __m256);

    /// Both halves through one AVX2 intrinsic (a macro, not a closure: a
    /// closure would not inherit the kernel's target features).
    macro_rules! each {
        ($f:ident, $a:expr, $b:expr) => {
            unsafe { Avx2($f($a.0, $b.0), $f($a.1, $b.1)) }
        };
    }

    #[inline(always)]
    fn pow2i_half(x: __m256) -> __m256 {
        unsafe {
            let n = _mm256_cvttps_epi32(x);
            let e = _mm256_slli_epi32::<23>(_mm256_add_epi32(n, _mm256_set1_epi32(127)));
            _mm256_castsi256_ps(e)
        }
    }

    #[inline(always)]
    fn gate_half(h: __m256, keep: &[u32], bit: u32, scale: f32) -> __m256 {
        unsafe {
            let k = _mm256_loadu_si256(keep.as_ptr().cast());
            let b = _mm256_set1_epi32(1 << bit);
            let dropped = _mm256_cmpeq_epi32(_mm256_and_si256(k, b), _mm256_setzero_si256());
            let on = _mm256_cmp_ps::<_CMP_GT_OQ>(h, _mm256_setzero_ps());
            let gate = _mm256_andnot_ps(_mm256_castsi256_ps(dropped), on);
            _mm256_and_ps(gate, _mm256_set1_ps(scale))
        }
    }

    impl Vector for Avx2 {
        #[inline(always)]
        fn splat(x: f32) -> Self {
            let v = unsafe { _mm256_set1_ps(x) };
            Avx2(v, v)
        }
        #[inline(always)]
        fn load(a: &V) -> Self {
            unsafe {
                Avx2(
                    _mm256_loadu_ps(a.as_ptr()),
                    _mm256_loadu_ps(a.as_ptr().add(8)),
                )
            }
        }
        #[inline(always)]
        fn store(self, a: &mut V) {
            unsafe {
                _mm256_storeu_ps(a.as_mut_ptr(), self.0);
                _mm256_storeu_ps(a.as_mut_ptr().add(8), self.1);
            }
        }
        #[inline(always)]
        fn fma(self, b: Self, c: Self) -> Self {
            unsafe {
                Avx2(
                    _mm256_fmadd_ps(self.0, b.0, c.0),
                    _mm256_fmadd_ps(self.1, b.1, c.1),
                )
            }
        }
        #[inline(always)]
        fn add(self, b: Self) -> Self {
            each!(_mm256_add_ps, self, b)
        }
        #[inline(always)]
        fn sub(self, b: Self) -> Self {
            each!(_mm256_sub_ps, self, b)
        }
        #[inline(always)]
        fn mul(self, b: Self) -> Self {
            each!(_mm256_mul_ps, self, b)
        }
        #[inline(always)]
        fn div(self, b: Self) -> Self {
            each!(_mm256_div_ps, self, b)
        }
        #[inline(always)]
        fn max(self, b: Self) -> Self {
            each!(_mm256_max_ps, self, b)
        }
        #[inline(always)]
        fn min(self, b: Self) -> Self {
            each!(_mm256_min_ps, self, b)
        }
        #[inline(always)]
        fn select_gt(self, b: Self, t: Self, f: Self) -> Self {
            unsafe {
                let m0 = _mm256_cmp_ps::<_CMP_GT_OQ>(self.0, b.0);
                let m1 = _mm256_cmp_ps::<_CMP_GT_OQ>(self.1, b.1);
                Avx2(
                    _mm256_blendv_ps(f.0, t.0, m0),
                    _mm256_blendv_ps(f.1, t.1, m1),
                )
            }
        }
        #[inline(always)]
        fn select_eq(self, b: Self, t: Self, f: Self) -> Self {
            unsafe {
                let m0 = _mm256_cmp_ps::<_CMP_EQ_OQ>(self.0, b.0);
                let m1 = _mm256_cmp_ps::<_CMP_EQ_OQ>(self.1, b.1);
                Avx2(
                    _mm256_blendv_ps(f.0, t.0, m0),
                    _mm256_blendv_ps(f.1, t.1, m1),
                )
            }
        }
        #[inline(always)]
        fn pow2i(self) -> Self {
            Avx2(pow2i_half(self.0), pow2i_half(self.1))
        }
        #[inline(always)]
        fn gate(self, keep: &[u32; LANES], bit: u32, scale: f32) -> Self {
            Avx2(
                gate_half(self.0, &keep[..8], bit, scale),
                gate_half(self.1, &keep[8..], bit, scale),
            )
        }
        #[inline(always)]
        fn keep_bits(words: &[u64; 4], t: u32) -> u32 {
            unsafe {
                // Unsigned u16 compare as a signed one with the top bits flipped.
                let flip = _mm256_set1_epi16(i16::MIN);
                let v = _mm256_xor_si256(_mm256_loadu_si256(words.as_ptr().cast()), flip);
                let tv = _mm256_xor_si256(_mm256_set1_epi16(t as u16 as i16), flip);
                let below = _mm256_cmpgt_epi16(tv, v);
                // Narrow to bytes (within each 128-bit half), then one bit per lane.
                let m = _mm256_movemask_epi8(_mm256_packs_epi16(below, below)) as u32;
                (m & 0xFF) | ((m >> 8) & 0xFF00)
            }
        }
    }
}
