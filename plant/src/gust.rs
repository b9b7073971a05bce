//! Random gusts: on each world axis a force that is a first-order Gauss–Markov
//! (Ornstein–Uhlenbeck) process, seeded, on top of the constant wind.
//!
//! Per axis, with standard deviation σ (N) and correlation time τ (s):
//!
//! ```text
//! dF = −F/τ·dt + σ·√(2/τ)·dW          autocorrelation  R(s) = σ²·e^(−|s|/τ)
//! two-sided spectrum  S(ω) = 2σ²τ / (1 + ω²τ²)   [N²·s/rad]; one-sided Φ(f) = 4σ²τ / (1 + (2πfτ)²)  [N²/Hz]
//! ```
//!
//! so its intensity is σ and its bandwidth 1/τ rad/s. It is sampled exactly at the plant steps
//! (F_{k+1} = a·F_k + σ·√(1 − a²)·w_k, a = e^(−dt/τ), w_k standard normal), starting from the
//! stationary distribution, and held over each step like the rotor speeds. The same seed and
//! step gives the same gust, whatever reads it.
//!
//! ```
//! use hil_plant::gust::Gust;
//!
//! let mut g = Gust::new([0.5, 0.0, 0.0], 1.0, 1e-3, 7);
//! let mut sum_sq = 0.0;
//! for _ in 0..200_000 {
//!     sum_sq += g.force()[0].powi(2);
//!     g.advance();
//! }
//! // 200 correlation times: the RMS is σ within a few per cent.
//! let rms = (sum_sq / 200_000.0).sqrt();
//! assert!((rms - 0.5).abs() < 0.1, "{rms}");
//! assert_eq!(g.force()[1], 0.0);
//! ```

use rand::SeedableRng;
use rand_distr::{Distribution, StandardNormal};
use rand_pcg::Pcg64Mcg;

/// The gust process of one plant.
#[derive(Debug, Clone)]
pub struct Gust {
    on: bool,
    a: f64,
    /// σ·√(1 − a²) per axis.
    b: [f64; 3],
    force: [f64; 3],
    rng: Pcg64Mcg,
}

impl Gust {
    /// Gusts of standard deviation `sigma` (N per axis) and correlation time `tau` (s), sampled
    /// every `dt` s. All σ = 0: no gust, and no random draw.
    pub fn new(sigma: [f64; 3], tau: f64, dt: f64, seed: u64) -> Self {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let on = sigma.iter().any(|s| *s > 0.0);
        let a = (-dt / tau).exp();
        // 1 − a² without the cancellation of a close to 1 (τ ≫ dt).
        let c = (-(-2.0 * dt / tau).exp_m1()).sqrt();
        let mut force = [0.0; 3];
        if on {
            for (f, s) in force.iter_mut().zip(sigma) {
                *f = s * normal(&mut rng);
            }
        }
        Self {
            on,
            a,
            b: sigma.map(|s| s * c),
            force,
            rng,
        }
    }

    /// Whether there are gusts at all.
    #[inline]
    pub fn on(&self) -> bool {
        self.on
    }

    /// The gust force of the current step (N, world frame).
    #[inline]
    pub fn force(&self) -> [f64; 3] {
        self.force
    }

    /// To the next step.
    #[inline]
    pub fn advance(&mut self) {
        if !self.on {
            return;
        }
        for i in 0..3 {
            let w = normal(&mut self.rng);
            self.force[i] = self.a * self.force[i] + self.b[i] * w;
        }
    }
}

/// A standard normal draw.
#[inline]
pub(crate) fn normal(rng: &mut Pcg64Mcg) -> f64 {
    StandardNormal.sample(rng)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gust_has_the_documented_variance_and_correlation_time() {
        let (sigma, tau, dt) = (0.3, 0.5, 1e-3);
        let mut g = Gust::new([sigma, sigma, sigma], tau, dt, 42);
        let lag = (tau / dt) as usize;
        let n = 400_000;
        let mut xs = Vec::with_capacity(n);
        for _ in 0..n {
            xs.push(g.force()[2]);
            g.advance();
        }
        let var = xs.iter().map(|x| x * x).sum::<f64>() / n as f64;
        let cov = xs.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (n - lag) as f64;
        // 800 correlation times: a few per cent of sampling error.
        assert!((var.sqrt() / sigma - 1.0).abs() < 0.08, "σ {}", var.sqrt());
        // R(τ)/R(0) = 1/e.
        let rho = cov / var;
        assert!((rho - (-1f64).exp()).abs() < 0.08, "ρ(τ) {rho}");
    }

    #[test]
    fn the_same_seed_gives_the_same_gusts_and_another_seed_others() {
        let run = |seed| {
            let mut g = Gust::new([1.0, 2.0, 0.0], 1.0, 1e-3, seed);
            (0..100)
                .map(|_| {
                    g.advance();
                    g.force()
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
        assert!(run(3).iter().all(|f| f[2] == 0.0));
    }

    #[test]
    fn no_gust_is_exactly_zero() {
        let mut g = Gust::new([0.0; 3], 1.0, 1e-3, 1);
        g.advance();
        assert!(!g.on());
        assert_eq!(g.force(), [0.0; 3]);
    }
}
