//! DDPM noise schedule (squared cosine, "squaredcos_cap_v2") and DDIM steps.

/// ᾱ_t for t = 0..T−1 of the squared-cosine schedule (betas capped at 0.999).
pub fn alphas_cumprod(train_steps: usize) -> Vec<f64> {
    let f = |t: f64| {
        ((t / train_steps as f64 + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2)
            .cos()
            .powi(2)
    };
    let mut out = Vec::with_capacity(train_steps);
    let mut prod = 1.0;
    for i in 0..train_steps {
        let beta = (1.0 - f(i as f64 + 1.0) / f(i as f64)).min(0.999);
        prod *= 1.0 - beta;
        out.push(prod);
    }
    out
}

/// DDIM timesteps, "leading" spacing as diffusers does: (0..k)·(T/k), descending.
pub fn ddim_timesteps(train_steps: usize, k: usize) -> Vec<usize> {
    let k = k.clamp(1, train_steps);
    let ratio = train_steps / k;
    (0..k).map(|i| i * ratio).rev().collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_is_monotone_from_one_towards_zero() {
        let a = alphas_cumprod(100);
        assert!(a[0] > 0.999 && a[99] < 1e-3);
        assert!(a.windows(2).all(|w| w[1] < w[0]));
        assert_eq!(
            ddim_timesteps(100, 10),
            vec![90, 80, 70, 60, 50, 40, 30, 20, 10, 0]
        );
    }
}
