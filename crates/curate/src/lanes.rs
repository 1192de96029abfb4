//! Kernels over sixteen states at a time: the [8, 8] step classifier's
//! training and inference, and the nearest-neighbour distances of
//! [`crate::coverage`].
//!
//! Why: one state's forward and backward pass through the paper's [8, 8]
//! classifier is about 600 flops — far too little for a per-state loop to keep
//! a vector unit busy (the per-state kernels in [`crate::mlp`] reach about
//! 11 GFLOP/s). Here each of 16 SIMD lanes carries its own state: a weight is
//! a broadcast scalar, an activation a 16-lane vector, and the network
//! becomes straight-line vector code (one AVX-512 register, or two AVX2 ones,
//! per activation). Weight gradients accumulate per lane and are summed once
//! per batch.
//!
//! The kernels are written once over plain `[f32; 16]` arrays and compiled
//! three times — AVX-512, AVX2 + FMA and portable — with the variant picked at
//! run time ([`isa`]). Every variant performs the same operations in the same
//! order with fused multiply-adds (`f32::mul_add`, correctly rounded
//! everywhere), so all of them give the same bits: a curation does not depend
//! on which machine ran it. `DEMO_SCORE_SIMD=avx2|portable` caps the variant,
//! for benchmarks and checks.
//!
//! Dropout draws exactly the words the per-state trainer draws, in the same
//! order, so both trainers see the same masks.

// Index loops over lanes and units read like the algebra they implement.
#![allow(clippy::needless_range_loop)]

use std::sync::OnceLock;

use crate::mlp::{Grads, Mlp};
use crate::rng::Rng;

mod vector;
use vector::Vector;

/// States per lane group.
pub const LANES: usize = 16;
/// Hidden width these kernels are specialised for.
pub const H: usize = 8;

type V = [f32; LANES];
const ZERO: V = [0.0; LANES];

/// The instruction set a kernel runs with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Isa {
    /// AVX-512 F, BW and VL (one register per 16-lane vector).
    Avx512,
    /// AVX2 with FMA (two registers per vector).
    Avx2,
    /// Whatever the compilation target offers (SSE2 on x86-64, NEON on aarch64).
    Portable,
}

impl Isa {
    /// Its name, as `DEMO_SCORE_SIMD` spells it.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Portable => "portable",
        }
    }
}

fn detect() -> Isa {
    let cap = std::env::var("DEMO_SCORE_SIMD").unwrap_or_default();
    #[cfg(target_arch = "x86_64")]
    {
        let avx512 = std::arch::is_x86_feature_detected!("avx512f")
            && std::arch::is_x86_feature_detected!("avx512bw")
            && std::arch::is_x86_feature_detected!("avx512vl")
            && std::arch::is_x86_feature_detected!("fma");
        let avx2 = std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma");
        match cap.as_str() {
            "portable" => Isa::Portable,
            "avx2" if avx2 => Isa::Avx2,
            _ if avx512 && cap != "avx2" => Isa::Avx512,
            _ if avx2 => Isa::Avx2,
            _ => Isa::Portable,
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = cap;
        Isa::Portable
    }
}

/// The variant the kernels use on this machine (detected once).
pub fn isa() -> Isa {
    static ISA: OnceLock<Isa> = OnceLock::new();
    *ISA.get_or_init(detect)
}

/// Define `$name` as `$body` compiled for each [`Isa`], dispatching on [`isa`].
macro_rules! multiversion {
    ($(#[$m:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? => $body:ident) => {
        $(#[$m])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            $name::with(isa(), $($arg),*)
        }
        #[allow(non_snake_case)]
        pub(crate) mod $name {
            use super::*;
            /// The kernel compiled for `isa` (falls back to portable where `isa` is unavailable).
            #[allow(clippy::too_many_arguments)]
            pub fn with(isa: Isa, $($arg: $ty),*) $(-> $ret)? {
                #[cfg(target_arch = "x86_64")]
                {
                    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx2,fma")]
                    #[allow(clippy::too_many_arguments)]
                    unsafe fn avx512($($arg: $ty),*) $(-> $ret)? { $body::<vector::Avx512>($($arg),*) }
                    #[target_feature(enable = "avx2,fma")]
                    #[allow(clippy::too_many_arguments)]
                    unsafe fn avx2($($arg: $ty),*) $(-> $ret)? { $body::<vector::Avx2>($($arg),*) }
                    let have = super::isa();
                    // SAFETY: each variant runs only where the CPU has its features:
                    // `have` was detected from the CPU, and Avx512 ⊃ Avx2 ⊃ Portable.
                    match (isa, have) {
                        (Isa::Avx512, Isa::Avx512) => return unsafe { avx512($($arg),*) },
                        (Isa::Avx512 | Isa::Avx2, Isa::Avx512 | Isa::Avx2) => {
                            return unsafe { avx2($($arg),*) }
                        }
                        _ => {}
                    }
                }
                $body::<vector::Portable>($($arg),*)
            }
        }
    };
}

/// e^x to about 1 ulp on [−87, 88] (Cody–Waite reduction, Cephes' polynomial).
#[inline(always)]
fn exp<S: Vector>(x: S) -> S {
    let x = x.max(S::splat(-87.0)).min(S::splat(88.0));
    // Round x·log2(e) to the nearest integer with the 1.5·2²³ trick (no floor).
    let magic = S::splat(12_582_912.0);
    let n = x.fma(S::splat(std::f32::consts::LOG2_E), magic).sub(magic);
    let r = n.fma(S::splat(-0.693_359_4), x);
    let r = n.fma(S::splat(2.121_944_4e-4), r);
    let mut p = S::splat(1.987_569_1e-4);
    for c in [
        1.398_2e-3,
        8.333_452e-3,
        4.166_579_6e-2,
        1.666_666_5e-1,
        0.5,
    ] {
        p = p.fma(r, S::splat(c));
    }
    let e = p.mul(r).fma(r, r).add(S::splat(1.0));
    e.mul(n.pow2i())
}

/// ln(1 + t) for t in [0, 1], to a few ulp (Cephes' logf polynomial on the
/// mantissa of 1 + t, with Kahan's correction for the rounding of 1 + t).
#[inline(always)]
fn ln_1p_unit<S: Vector>(t: S) -> S {
    let one = S::splat(1.0);
    let u = one.add(t);
    // u in [1, 2]: halve it above √2 so the mantissa lies in [√½, √2).
    let sqrt2 = S::splat(std::f32::consts::SQRT_2);
    let m = u.select_gt(sqrt2, u.mul(S::splat(0.5)), u);
    let k = u.select_gt(sqrt2, S::splat(std::f32::consts::LN_2), S::splat(0.0));
    let x = m.sub(one);
    let mut p = S::splat(7.037_683_6e-2);
    for c in [
        -1.151_461e-1,
        1.167_699_9e-1,
        -1.242_014_1e-1,
        1.424_932_3e-1,
        -1.666_805_8e-1,
        2.000_071_5e-1,
        -2.499_999_4e-1,
        3.333_333e-1,
    ] {
        p = p.fma(x, S::splat(c));
    }
    let x2 = x.mul(x);
    let ln = S::splat(-0.5).fma(x2, p.mul(x).fma(x2, x)).add(k);
    // log1p(t) = ln(u) · t / (u − 1) corrects for 1 + t having been rounded.
    let d = u.sub(one);
    d.select_eq(S::splat(0.0), t, ln.mul(t.div(d)))
}

/// Numerically stable BCE from a logit: max(z, 0) − z·y + log(1 + e^−|z|).
#[inline(always)]
fn bce<S: Vector>(z: S, y: S) -> S {
    let zero = S::splat(0.0);
    let abs = z.max(zero.sub(z));
    z.max(zero)
        .sub(z.mul(y))
        .add(ln_1p_unit(exp(zero.sub(abs))))
}

#[inline(always)]
fn sigmoid<S: Vector>(z: S) -> S {
    let one = S::splat(1.0);
    one.div(one.add(exp(S::splat(0.0).sub(z))))
}

/// The [8, 8] network's parameters as the kernels read them.
struct Weights<'a> {
    w1: &'a [f32],
    b1: &'a [f32],
    w2: &'a [f32],
    b2: &'a [f32],
    w3: &'a [f32],
    b3: f32,
}

impl<'a> Weights<'a> {
    fn of(m: &'a Mlp) -> Weights<'a> {
        Weights {
            w1: &m.weights[0],
            b1: &m.biases[0],
            w2: &m.weights[1],
            b2: &m.biases[1],
            w3: &m.weights[2],
            b3: m.biases[2][0],
        }
    }
}

/// States packed sixteen to a group, feature-major within a group:
/// `values[g · dims + f][lane]`. The last group is zero-padded.
#[derive(Debug, Clone, Default)]
pub struct Packed {
    /// Features per state.
    pub dims: usize,
    /// Real states (the rest of the last group is padding).
    pub len: usize,
    values: Vec<V>,
}

impl Packed {
    /// Pack `rows` (row-major, `dims` values per state).
    pub fn from_rows(rows: &[f32], dims: usize) -> Packed {
        let len = rows.len() / dims.max(1);
        let mut p = Packed {
            dims,
            len,
            values: vec![ZERO; len.div_ceil(LANES) * dims],
        };
        for (r, row) in rows.chunks_exact(dims.max(1)).enumerate() {
            p.set_row(r, row);
        }
        p
    }

    /// Groups of sixteen.
    pub fn groups(&self) -> usize {
        self.len.div_ceil(LANES)
    }

    #[inline]
    fn set_row(&mut self, r: usize, row: &[f32]) {
        let (g, lane) = (r / LANES, r % LANES);
        let group = &mut self.values[g * self.dims..(g + 1) * self.dims];
        for (v, &x) in group.iter_mut().zip(row) {
            v[lane] = x;
        }
    }

    #[inline(always)]
    fn group(&self, g: usize) -> &[V] {
        &self.values[g * self.dims..(g + 1) * self.dims]
    }
}

/// h = b + Σ_i x[i] · w[i, ·] for a layer of `H` outputs (`w` is `in × H`).
#[inline(always)]
fn layer<S: Vector>(x: &[S], w: &[f32], b: &[f32]) -> [S; H] {
    let mut h = [S::splat(0.0); H];
    for (o, v) in h.iter_mut().enumerate() {
        *v = S::splat(b[o]);
    }
    for (xi, row) in x.iter().zip(w.chunks_exact(H)) {
        for o in 0..H {
            h[o] = xi.fma(S::splat(row[o]), h[o]);
        }
    }
    h
}

/// The logits of one group of sixteen states (evaluation: no dropout).
#[inline(always)]
fn forward_group<S: Vector>(w: &Weights, x: &[S]) -> S {
    let zero = S::splat(0.0);
    let mut h1 = layer(x, w.w1, w.b1);
    for v in h1.iter_mut() {
        *v = v.max(zero);
    }
    let h2 = layer(&h1, w.w2, w.b2);
    let mut z = S::splat(w.b3);
    for o in 0..H {
        z = h2[o].max(zero).fma(S::splat(w.w3[o]), z);
    }
    z
}

#[inline(always)]
fn logits_body<S: Vector>(model: &Mlp, x: &Packed, out: &mut [f32]) {
    let w = Weights::of(model);
    let mut xs: Vec<S> = Vec::with_capacity(x.dims);
    for (g, o) in out.chunks_mut(LANES).enumerate().take(x.groups()) {
        xs.clear();
        xs.extend(x.group(g).iter().map(S::load));
        let mut z = ZERO;
        forward_group(&w, &xs).store(&mut z);
        o.copy_from_slice(&z[..o.len()]);
    }
}

#[inline(always)]
fn bce_sum_body<S: Vector>(model: &Mlp, x: &Packed, labels: &[f32]) -> f64 {
    let w = Weights::of(model);
    let mut total = 0f64;
    let mut xs: Vec<S> = Vec::with_capacity(x.dims);
    for (g, ys) in labels.chunks(LANES).enumerate().take(x.groups()) {
        xs.clear();
        xs.extend(x.group(g).iter().map(S::load));
        let z = forward_group(&w, &xs);
        let mut y = ZERO;
        y[..ys.len()].copy_from_slice(ys);
        let mut b = ZERO;
        bce(z, S::load(&y)).store(&mut b);
        // Lanes in a fixed order, each group's sum in f64.
        let mut s = 0f64;
        for &v in &b[..ys.len()] {
            s += v as f64;
        }
        total += s;
    }
    total
}

multiversion! {
    /// Logits of every packed state into `out` (`x.len` values).
    pub fn logits(model: &Mlp, x: &Packed, out: &mut [f32]) => logits_body
}

multiversion! {
    /// Sum over packed states of BCE(logit, label).
    pub fn bce_sum(model: &Mlp, x: &Packed, labels: &[f32]) -> f64 => bce_sum_body
}

/// Logits of row-major `states`, packing sixteen at a time on the way.
pub fn logits_of_rows(model: &Mlp, states: &[f32], out: &mut [f32]) {
    const CHUNK: usize = 64 * LANES;
    let d = model.sizes[0];
    for (rows, o) in states.chunks(CHUNK * d).zip(out.chunks_mut(CHUNK)) {
        logits(model, &Packed::from_rows(rows, d), o);
    }
}

/// One training batch, packed: states, labels, per-state loss weights (zero
/// on padding lanes) and each state's dropout bits.
pub struct Batch {
    x: Packed,
    y: Vec<V>,
    w: Vec<V>,
    /// Per state, bit `8·layer + unit` set when that hidden unit is kept.
    keep: Vec<[u32; LANES]>,
}

impl Batch {
    /// Room for `capacity` states of `dims` features.
    pub fn new(capacity: usize, dims: usize) -> Batch {
        let groups = capacity.div_ceil(LANES);
        Batch {
            x: Packed {
                dims,
                len: 0,
                values: vec![ZERO; groups * dims],
            },
            y: vec![ZERO; groups],
            w: vec![ZERO; groups],
            keep: vec![[0; LANES]; groups],
        }
    }

    /// Fill with the states `order` picks from row-major `states`, and draw
    /// their dropout masks from `rng` exactly as the per-state trainer does
    /// (per state, two words for layer 1's units, then two for layer 2's).
    pub fn fill(
        &mut self,
        order: &[u32],
        states: &[f32],
        labels: &[f32],
        weights: &[f32],
        dropout: f32,
        rng: &mut Rng,
    ) {
        let d = self.x.dims;
        let groups = order.len().div_ceil(LANES);
        self.x.len = order.len();
        if !order.len().is_multiple_of(LANES) {
            // Padding lanes of the last group: weight 0 (no gradient), finite inputs.
            let g = groups - 1;
            self.w[g] = ZERO;
            self.y[g] = ZERO;
            self.x.values[g * d..(g + 1) * d].fill(ZERO);
        }
        // The rows are drawn at random from megabytes of states: ask for each
        // a few rows ahead, so the loads overlap instead of waiting in turn.
        const AHEAD: usize = 12;
        for (r, &i) in order.iter().enumerate() {
            if let Some(&next) = order.get(r + AHEAD) {
                let next = next as usize;
                prefetch(&states[next * d..]);
                prefetch(&labels[next..]);
                prefetch(&weights[next..]);
            }
            let i = i as usize;
            let (g, lane) = (r / LANES, r % LANES);
            self.x.set_row(r, &states[i * d..(i + 1) * d]);
            self.y[g][lane] = labels[i];
            self.w[g][lane] = weights[i];
        }
        self.fill_keep(order.len(), dropout, rng);
    }
}

impl Batch {
    /// Each state's dropout bits; `keep_bits` picks the variant.
    fn fill_keep(&mut self, n: usize, dropout: f32, rng: &mut Rng) {
        fill_keep(&mut self.keep, n, dropout, rng);
    }
}

#[inline(always)]
fn fill_keep_body<S: Vector>(keep: &mut [[u32; LANES]], n: usize, dropout: f32, rng: &mut Rng) {
    let threshold = keep_threshold(dropout);
    for r in 0..n {
        keep[r / LANES][r % LANES] = match threshold {
            None => u32::MAX,
            Some(t) => {
                let words = [
                    rng.next_u64(),
                    rng.next_u64(),
                    rng.next_u64(),
                    rng.next_u64(),
                ];
                if t >= 65536 {
                    u32::MAX
                } else {
                    S::keep_bits(&words, t)
                }
            }
        };
    }
}

multiversion! {
    /// Per state, bit `8·layer + unit` set where dropout keeps that unit,
    /// from the words the per-state trainer would draw.
    fn fill_keep(keep: &mut [[u32; LANES]], n: usize, dropout: f32, rng: &mut Rng) => fill_keep_body
}

/// A hint that `data`'s first cache lines will be read soon.
#[inline(always)]
fn prefetch(data: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: a prefetch is only a hint: it never faults and changes no
    // state; SSE is part of x86-64.
    #[allow(unsafe_code)]
    unsafe {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        let p = data.as_ptr().cast::<i8>();
        _mm_prefetch::<_MM_HINT_T0>(p);
        // A row of states may straddle two lines.
        if data.len() > 1 {
            _mm_prefetch::<_MM_HINT_T0>(p.wrapping_add(60));
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = data;
}

/// The 16-bit threshold a dropout mask lane is compared with (as in
/// `mlp::mask8`); `None` without dropout, when no words are drawn.
fn keep_threshold(dropout: f32) -> Option<u32> {
    (dropout != 0.0).then(|| ((1.0 - dropout) * 65536.0).round().clamp(1.0, 65536.0) as u32)
}

/// Per-lane gradient accumulators, summed into [`Grads`] once per batch.
pub struct Accumulators {
    gw1: Vec<V>,
    gw2: [V; H * H],
    gw3: [V; H],
    gb1: [V; H],
    gb2: [V; H],
    gb3: V,
}

impl Accumulators {
    /// Accumulators for states of `dims` features.
    pub fn new(dims: usize) -> Accumulators {
        Accumulators {
            gw1: vec![ZERO; dims * H],
            gw2: [ZERO; H * H],
            gw3: [ZERO; H],
            gb1: [ZERO; H],
            gb2: [ZERO; H],
            gb3: ZERO,
        }
    }
}

/// Lanes summed pairwise in a fixed order.
#[inline(always)]
fn lane_sum(v: &V) -> f32 {
    let mut a = *v;
    let mut width = LANES / 2;
    while width > 0 {
        for l in 0..width {
            a[l] += a[l + width];
        }
        width /= 2;
    }
    a[0]
}

#[inline(always)]
fn train_body<S: Vector>(
    model: &Mlp,
    batch: &Batch,
    dropout: f32,
    acc: &mut Accumulators,
    grads: &mut Grads,
) {
    let w = Weights::of(model);
    let scale = keep_threshold(dropout).map_or(1.0, |t| 65536.0 / t as f32);
    let inv_b = S::splat(1.0 / batch.x.len.max(1) as f32);
    let zero = S::splat(0.0);
    acc.gw1.iter_mut().for_each(|v| *v = ZERO);
    acc.gw2 = [ZERO; H * H];
    acc.gw3 = [ZERO; H];
    acc.gb1 = [ZERO; H];
    acc.gb2 = [ZERO; H];
    acc.gb3 = ZERO;
    // The small accumulators live in registers for the whole batch.
    let mut gw3 = [zero; H];
    let mut gb1 = [zero; H];
    let mut gb2 = [zero; H];
    let mut gb3 = zero;
    let mut xs: Vec<S> = Vec::with_capacity(batch.x.dims);
    let groups = batch.x.groups();
    for (g, ((y, wt), keep)) in batch
        .y
        .iter()
        .zip(&batch.w)
        .zip(&batch.keep)
        .take(groups)
        .enumerate()
    {
        xs.clear();
        xs.extend(batch.x.group(g).iter().map(S::load));
        // Forward, keeping each unit's gate (ReLU × dropout scale).
        let mut h1 = layer(&xs, w.w1, w.b1);
        let mut g1 = [zero; H];
        for o in 0..H {
            g1[o] = h1[o].gate(keep, o as u32, scale);
            h1[o] = h1[o].mul(g1[o]);
        }
        let mut h2 = layer(&h1, w.w2, w.b2);
        let mut g2 = [zero; H];
        let mut z = S::splat(w.b3);
        for o in 0..H {
            g2[o] = h2[o].gate(keep, (H + o) as u32, scale);
            h2[o] = h2[o].mul(g2[o]);
            z = h2[o].fma(S::splat(w.w3[o]), z);
        }
        // d/dz of mean_b w_b·BCE = w_b (σ(z) − y) / B; zero on padding lanes.
        let dz = S::load(wt).mul(sigmoid(z).sub(S::load(y))).mul(inv_b);
        gb3 = gb3.add(dz);
        let mut d2 = [zero; H];
        for o in 0..H {
            gw3[o] = dz.fma(h2[o], gw3[o]);
            d2[o] = dz.mul(S::splat(w.w3[o])).mul(g2[o]);
            gb2[o] = gb2[o].add(d2[o]);
        }
        let mut d1 = [zero; H];
        for i in 0..H {
            let mut s = zero;
            for o in 0..H {
                let a = &mut acc.gw2[i * H + o];
                h1[i].fma(d2[o], S::load(a)).store(a);
                s = d2[o].fma(S::splat(w.w2[i * H + o]), s);
            }
            d1[i] = s.mul(g1[i]);
            gb1[i] = gb1[i].add(d1[i]);
        }
        for (xi, a) in xs.iter().zip(acc.gw1.chunks_exact_mut(H)) {
            for o in 0..H {
                xi.fma(d1[o], S::load(&a[o])).store(&mut a[o]);
            }
        }
    }
    for o in 0..H {
        gw3[o].store(&mut acc.gw3[o]);
        gb1[o].store(&mut acc.gb1[o]);
        gb2[o].store(&mut acc.gb2[o]);
    }
    gb3.store(&mut acc.gb3);
    for (g, a) in grads.weights[0].iter_mut().zip(&acc.gw1) {
        *g = lane_sum(a);
    }
    for (g, a) in grads.weights[1].iter_mut().zip(&acc.gw2) {
        *g = lane_sum(a);
    }
    for (g, a) in grads.weights[2].iter_mut().zip(&acc.gw3) {
        *g = lane_sum(a);
    }
    for (g, a) in grads.biases[0].iter_mut().zip(&acc.gb1) {
        *g = lane_sum(a);
    }
    for (g, a) in grads.biases[1].iter_mut().zip(&acc.gb2) {
        *g = lane_sum(a);
    }
    grads.biases[2][0] = lane_sum(&acc.gb3);
}

multiversion! {
    /// Gradients of mean_b(w_b · BCE) over `batch` into `grads` (the loss itself
    /// is not computed: training never reads it).
    pub fn train_step(model: &Mlp, batch: &Batch, dropout: f32, acc: &mut Accumulators, grads: &mut Grads) => train_body
}

/// Reference rows for nearest-neighbour queries, packed sixteen to a group,
/// with each row's episode (padding lanes lie at infinity).
pub struct Neighbours {
    rows: Packed,
    episodes: Vec<V>,
}

impl Neighbours {
    /// Pack `rows` (row-major, `dims` values each) and their episodes
    /// (below 2²⁴, so that they are exact as f32).
    pub fn new(rows: &[f32], dims: usize, episodes: &[usize]) -> Neighbours {
        let mut packed = Packed::from_rows(rows, dims);
        let n = packed.len;
        if !n.is_multiple_of(LANES) {
            let g = n / LANES;
            for v in &mut packed.values[g * dims..(g + 1) * dims] {
                v[n % LANES..].fill(f32::INFINITY);
            }
        }
        let mut eps = vec![[-1.0; LANES]; packed.groups()];
        for (r, &e) in episodes.iter().enumerate().take(n) {
            eps[r / LANES][r % LANES] = e as f32;
        }
        Neighbours {
            rows: packed,
            episodes: eps,
        }
    }
}

#[inline(always)]
fn nearest_body<S: Vector>(
    refs: &Neighbours,
    queries: &[f32],
    skip: &[Option<usize>],
    out: &mut [f32],
) {
    let d = refs.rows.dims;
    let inf = S::splat(f32::INFINITY);
    for ((q, skip), o) in queries.chunks_exact(d.max(1)).zip(skip).zip(out.iter_mut()) {
        // An episode id no row has, when nothing is skipped.
        let skip = S::splat(skip.map_or(-2.0, |e| e as f32));
        let mut best = inf;
        for g in 0..refs.rows.groups() {
            let rows = refs.rows.group(g);
            let mut s = S::splat(0.0);
            for (r, &x) in rows.iter().zip(q) {
                let diff = S::load(r).sub(S::splat(x));
                s = diff.fma(diff, s);
            }
            let s = S::load(&refs.episodes[g]).select_eq(skip, inf, s);
            best = s.min(best);
        }
        let mut lanes = ZERO;
        best.store(&mut lanes);
        *o = lanes
            .iter()
            .fold(f32::INFINITY, |m, &x| if x < m { x } else { m });
    }
}

multiversion! {
    /// For each query row (`refs`' width), the squared distance to the nearest
    /// reference row whose episode is not the query's `skip` (∞ if none).
    pub fn nearest_sq(refs: &Neighbours, queries: &[f32], skip: &[Option<usize>], out: &mut [f32]) => nearest_body
}

#[inline(always)]
fn fma_loop_body<S: Vector>(iterations: usize) -> f32 {
    // Twelve independent chains hide the FMA latency (4 cycles × up to 2 ports
    // needs 8; 12 leaves room); values stay bounded (x ← 0.999·x + 0.001).
    let bb = std::hint::black_box;
    let (m, a) = (S::splat(bb(0.999)), S::splat(bb(0.001)));
    let mut acc = [S::splat(0.0); 12];
    for (k, v) in acc.iter_mut().enumerate() {
        // Distinct, opaque starting values in every lane: no chain or half of
        // one can be merged with another or folded.
        let mut start = ZERO;
        for (l, x) in start.iter_mut().enumerate() {
            *x = bb(1.0 + k as f32 + l as f32 / 16.0);
        }
        *v = S::load(&start);
    }
    for _ in 0..iterations {
        for v in acc.iter_mut() {
            *v = v.fma(m, a);
        }
    }
    let mut out = ZERO;
    acc.iter()
        .fold(S::splat(0.0), |s, v| s.add(*v))
        .store(&mut out);
    out[0]
}

multiversion! {
    /// `iterations` × 12 sixteen-lane FMAs with nothing else in the loop: the
    /// ceiling these kernels' arithmetic can reach on this core.
    pub fn fma_loop(iterations: usize) -> f32 => fma_loop_body
}

/// This machine's FMA peak for the lane kernels, in GFLOP/s (an FMA counts
/// as two flops), measured on `threads` threads at once for about `seconds`.
pub fn fma_peak_gflops(threads: usize, seconds: f64) -> f64 {
    let threads = threads.max(1);
    // Calibrate one thread's iterations per second, then run all at once.
    let calibrate = 1_000_000;
    let t = std::time::Instant::now();
    std::hint::black_box(fma_loop(std::hint::black_box(calibrate)));
    let per_s = calibrate as f64 / t.elapsed().as_secs_f64().max(1e-9);
    let iterations = (per_s * seconds).max(1.0) as usize;
    let t = std::time::Instant::now();
    std::thread::scope(|scope| {
        for _ in 0..threads {
            scope.spawn(|| std::hint::black_box(fma_loop(std::hint::black_box(iterations))));
        }
    });
    let flops = (iterations * 12 * LANES * 2 * threads) as f64;
    flops / t.elapsed().as_secs_f64() / 1e9
}

/// Whether `model` has the shape these kernels handle.
pub fn handles(model: &Mlp) -> bool {
    model.sizes.len() == 4 && model.sizes[1] == H && model.sizes[2] == H && model.sizes[3] == 1
}

/// Zeroed gradients shaped like `model`'s parameters.
pub fn grads_for(model: &Mlp) -> Grads {
    Grads {
        weights: model.weights.iter().map(|w| vec![0.0; w.len()]).collect(),
        biases: model.biases.iter().map(|b| vec![0.0; b.len()]).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mlp::{bce_with_logit, Trainer};

    fn variants() -> Vec<Isa> {
        vec![Isa::Avx512, Isa::Avx2, Isa::Portable]
    }

    #[test]
    fn exp_and_log1p_are_accurate() {
        use super::vector::Portable;
        let scalar = |f: fn(Portable) -> Portable, x: f32| {
            let mut out = ZERO;
            f(Portable::splat(x)).store(&mut out);
            out[0]
        };
        let exp = |x| scalar(exp::<Portable>, x);
        let ln_1p_unit = |x| scalar(ln_1p_unit::<Portable>, x);
        let mut worst = 0f64;
        for k in -8700..8800 {
            let x = k as f32 / 100.0;
            let rel = ((exp(x) as f64 - (x as f64).exp()) / (x as f64).exp()).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 3e-7, "exp relative error {worst}");
        let mut worst = 0f64;
        for k in 0..=10000 {
            let t = k as f32 / 10000.0;
            let exact = (t as f64).ln_1p();
            let err = (ln_1p_unit(t) as f64 - exact).abs() / exact.max(1e-30);
            worst = worst.max(if t == 0.0 { 0.0 } else { err });
        }
        assert!(worst < 5e-7, "log1p relative error {worst}");
        assert_eq!(ln_1p_unit(1e-30), 1e-30);
    }

    fn setup(n: usize, dims: usize, seed: u64) -> (Mlp, Vec<f32>, Vec<f32>, Vec<f32>) {
        let mut rng = Rng::new(seed);
        let model = Mlp::new(dims, &[8, 8], &mut rng);
        let x: Vec<f32> = (0..n * dims).map(|_| rng.normal()).collect();
        let y: Vec<f32> = (0..n).map(|i| [1.0, 0.0, 0.4][i % 3]).collect();
        let w: Vec<f32> = y.iter().map(|l| 0.5 + l).collect();
        (model, x, y, w)
    }

    #[test]
    fn training_step_matches_the_per_state_trainer() {
        for dropout in [0.0, 0.3] {
            // 37 states: two full groups and a padded one.
            let (model, x, y, w) = setup(37, 14, 3);
            let order: Vec<u32> = (0..37).rev().collect();
            let (mut bx, mut by, mut bw) = (Vec::new(), Vec::new(), Vec::new());
            for &i in &order {
                let i = i as usize;
                bx.extend_from_slice(&x[i * 14..(i + 1) * 14]);
                by.push(y[i]);
                bw.push(w[i]);
            }
            let mut slow = Trainer::new(&model, 37, dropout);
            slow.step(&model, &bx, &by, &bw, &mut Rng::new(11));
            for isa in variants() {
                let mut batch = Batch::new(64, 14);
                let mut rng = Rng::new(11);
                batch.fill(&order, &x, &y, &w, dropout, &mut rng);
                let mut grads = grads_for(&model);
                let mut acc = Accumulators::new(14);
                train_step::with(isa, &model, &batch, dropout, &mut acc, &mut grads);
                // Both consumed the same words.
                let mut after = Rng::new(11);
                for _ in 0..if dropout > 0.0 { 37 * 4 } else { 0 } {
                    after.next_u64();
                }
                assert_eq!(rng.next_u64(), after.next_u64());
                for l in 0..3 {
                    let pairs = grads.weights[l]
                        .iter()
                        .zip(&slow.grads.weights[l])
                        .chain(grads.biases[l].iter().zip(&slow.grads.biases[l]));
                    for (a, b) in pairs {
                        assert!(
                            (a - b).abs() <= 1e-6 + 1e-5 * b.abs(),
                            "{isa:?} dropout {dropout} layer {l}: {a} vs {b}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn every_variant_gives_the_same_bits() {
        let (model, x, y, w) = setup(100, 9, 4);
        let packed = Packed::from_rows(&x, 9);
        let reference = {
            let mut out = vec![0f32; 100];
            logits::with(Isa::Portable, &model, &packed, &mut out);
            out
        };
        let order: Vec<u32> = (0..100).collect();
        let grads_of = |isa| {
            let mut batch = Batch::new(100, 9);
            batch.fill(&order, &x, &y, &w, 0.3, &mut Rng::new(2));
            let mut g = grads_for(&model);
            train_step::with(isa, &model, &batch, 0.3, &mut Accumulators::new(9), &mut g);
            g.weights.concat()
        };
        let want = grads_of(Isa::Portable);
        for isa in variants() {
            let mut out = vec![0f32; 100];
            logits::with(isa, &model, &packed, &mut out);
            assert_eq!(out, reference, "{isa:?}");
            assert_eq!(
                bce_sum::with(isa, &model, &packed, &y).to_bits(),
                bce_sum::with(Isa::Portable, &model, &packed, &y).to_bits()
            );
            assert_eq!(grads_of(isa), want, "{isa:?}");
        }
    }

    #[test]
    fn forward_and_loss_match_the_per_state_kernels() {
        let (model, x, y, _) = setup(50, 14, 5);
        let mut fast = vec![0f32; 50];
        logits_of_rows(&model, &x, &mut fast);
        let mut slow = vec![0f32; 50];
        model.logits_per_state(&x, &mut slow);
        for (a, b) in fast.iter().zip(&slow) {
            assert!((a - b).abs() <= 1e-5 * (1.0 + b.abs()), "{a} vs {b}");
        }
        let packed = Packed::from_rows(&x, 14);
        let sum = bce_sum(&model, &packed, &y);
        let want: f64 = slow
            .iter()
            .zip(&y)
            .map(|(&z, &y)| bce_with_logit(z, y) as f64)
            .sum();
        assert!((sum - want).abs() < 1e-5 * want, "{sum} vs {want}");
    }

    #[test]
    fn nearest_neighbours_match_brute_force() {
        let mut rng = Rng::new(8);
        let (n, d) = (37, 5);
        let refs: Vec<f32> = (0..n * d).map(|_| rng.normal()).collect();
        let eps: Vec<usize> = (0..n).map(|i| i / 6).collect();
        let queries: Vec<f32> = (0..9 * d).map(|_| rng.normal()).collect();
        let skip: Vec<Option<usize>> = (0..9).map(|k| (k % 2 == 0).then_some(k % 7)).collect();
        let packed = Neighbours::new(&refs, d, &eps);
        for isa in variants() {
            let mut out = vec![0f32; 9];
            nearest_sq::with(isa, &packed, &queries, &skip, &mut out);
            for (k, q) in queries.chunks(d).enumerate() {
                let want = refs
                    .chunks(d)
                    .zip(&eps)
                    .filter(|(_, &e)| Some(e) != skip[k])
                    .map(|(r, _)| r.iter().zip(q).map(|(a, b)| (a - b) * (a - b)).sum::<f32>())
                    .fold(f32::INFINITY, f32::min);
                assert!(
                    (out[k] - want).abs() <= 1e-5 * want,
                    "{isa:?} query {k}: {} vs {want}",
                    out[k]
                );
            }
        }
        // Every row skipped: nothing is near.
        let one = Neighbours::new(&refs[..d], d, &[3]);
        let mut out = [0f32];
        nearest_sq(&one, &refs[..d], &[Some(3)], &mut out);
        assert_eq!(out[0], f32::INFINITY);
    }

    #[test]
    #[ignore = "prints this machine's FMA peak: cargo test --release -p demo-score-curate fma_peak -- --ignored --nocapture"]
    fn fma_peak() {
        println!(
            "{}: one core {:.1} GFLOP/s, two {:.1}",
            isa().name(),
            fma_peak_gflops(1, 1.0),
            fma_peak_gflops(2, 1.0)
        );
    }
}
