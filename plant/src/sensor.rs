//! What the controller measures: the true state of a number of plant steps ago, with seeded
//! white noise on each state. The plant keeps it (`Plant::measured_state`), so that every
//! process that publishes a plant's State (`hil plant`, `hil vehicle`) and `hil sim` hand any
//! controller the very same numbers.
//!
//! ```
//! use hil_plant::sensor::Sensor;
//!
//! let mut s = Sensor::new([0.0; 12], 2, 0, &[0.0; 12]);
//! for k in 1..=5 {
//!     s.observe(&[k as f64; 12]);
//! }
//! // Two steps late.
//! assert_eq!(s.measured()[0], 3.0);
//! ```

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use crate::gust::normal;
use crate::state::State;

/// Noise draws are bounded to ±this many standard deviations (a probability of 1e-15 to reach
/// it), so that a measured state stays within what a State may hold.
pub const NOISE_BOUND: f64 = 8.0;

/// The seed of the noise stream is the configured seed mixed with this, so that the gusts and
/// the noise of one seed are independent.
const NOISE_STREAM: u64 = 0x9E37_79B9_7F4A_7C15;

/// A delayed, noisy measurement of the state.
#[derive(Debug, Clone)]
pub struct Sensor {
    sigma: [f64; 12],
    noisy: bool,
    /// The last `delay + 1` true states, a ring; `head` is the newest.
    history: Vec<State>,
    head: usize,
    measured: State,
    rng: Pcg64Mcg,
}

impl Sensor {
    /// A sensor `delay` steps late with noise `sigma` (per state), whose past before the first
    /// [`Sensor::observe`] is `initial` (the body at rest there). The measurement of `initial`
    /// itself is taken at once.
    pub fn new(sigma: [f64; 12], delay: u32, seed: u64, initial: &State) -> Self {
        let mut s = Self {
            sigma,
            noisy: sigma.iter().any(|v| *v > 0.0),
            history: vec![*initial; delay as usize + 1],
            head: 0,
            measured: *initial,
            rng: Pcg64Mcg::seed_from_u64(seed ^ NOISE_STREAM),
        };
        s.measure();
        s
    }

    /// The true state of a new step.
    #[inline]
    pub fn observe(&mut self, x: &State) {
        self.head = (self.head + 1) % self.history.len();
        self.history[self.head] = *x;
        self.measure();
    }

    /// The oldest state kept, plus this step's noise (12 draws, whichever σ are 0).
    #[inline]
    fn measure(&mut self) {
        let oldest = (self.head + 1) % self.history.len();
        self.measured = self.history[oldest];
        if self.noisy {
            for i in 0..12 {
                let w = normal(&mut self.rng).clamp(-NOISE_BOUND, NOISE_BOUND);
                if self.sigma[i] > 0.0 {
                    self.measured[i] += self.sigma[i] * w;
                }
            }
        }
    }

    /// What the controller sees at the current step.
    #[inline]
    pub fn measured(&self) -> &State {
        &self.measured
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_delayed_sensor_holds_the_initial_state_until_its_delay_has_passed() {
        let init = [9.0; 12];
        let mut s = Sensor::new([0.0; 12], 3, 0, &init);
        assert_eq!(s.measured(), &init);
        for k in 1..=3 {
            s.observe(&[k as f64; 12]);
            assert_eq!(s.measured(), &init, "step {k}");
        }
        s.observe(&[4.0; 12]);
        assert_eq!(s.measured(), &[1.0; 12]);
    }

    #[test]
    fn noise_has_the_configured_deviation_per_state_and_none_where_it_is_zero() {
        let mut sigma = [0.0; 12];
        sigma[0] = 0.01;
        sigma[9] = 2.0;
        let mut s = Sensor::new(sigma, 0, 5, &[0.0; 12]);
        let n = 100_000;
        let (mut a, mut b) = (0.0, 0.0);
        for _ in 0..n {
            s.observe(&[1.0; 12]);
            let m = s.measured();
            a += (m[0] - 1.0).powi(2);
            b += (m[9] - 1.0).powi(2);
            assert_eq!(m[1], 1.0);
            assert!((m[9] - 1.0).abs() <= NOISE_BOUND * 2.0);
        }
        let (sa, sb) = ((a / n as f64).sqrt(), (b / n as f64).sqrt());
        assert!((sa / 0.01 - 1.0).abs() < 0.02, "{sa}");
        assert!((sb / 2.0 - 1.0).abs() < 0.02, "{sb}");
    }

    #[test]
    fn the_noise_of_a_seed_is_the_same_every_time() {
        let run = |seed| {
            let mut s = Sensor::new([0.1; 12], 1, seed, &[0.0; 12]);
            (0..50)
                .map(|_| {
                    s.observe(&[0.0; 12]);
                    s.measured()[4]
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(11), run(11));
        assert_ne!(run(11), run(12));
    }
}
