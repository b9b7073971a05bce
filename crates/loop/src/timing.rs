//! The plant and control rates of a flight and its length, checked once for every process.

use thiserror::Error;

/// Highest plant rate accepted (Hz): beyond it f64 time stamps lose the step.
pub const MAX_RATE_HZ: f64 = 1e6;
/// Longest flight accepted, in plant steps.
pub const MAX_STEPS: u64 = 1 << 36;

/// The plant and control rates of a flight and how long it lasts, checked.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Timing {
    pub plant_rate_hz: f64,
    pub control_rate_hz: f64,
    pub duration_s: f64,
    /// Plant steps per control update.
    pub ratio: u64,
    /// Plant steps in the flight.
    pub steps: u64,
}

#[derive(Debug, Clone, PartialEq, Error)]
pub enum TimingError {
    #[error("--plant-rate must be a finite number in (0, {MAX_RATE_HZ}] Hz, got {0}")]
    PlantRate(f64),
    #[error("--control-rate must be a finite number > 0 Hz, got {0}")]
    ControlRate(f64),
    #[error(
        "--control-rate {control} Hz must divide --plant-rate {plant} Hz into a whole number of \
         plant steps (the control is computed at t = k·Tc from the state at that instant)"
    )]
    NotMultiple { plant: f64, control: f64 },
    #[error("--duration must be a finite number > 0 s, got {0}")]
    Duration(f64),
    #[error("--duration {duration} s at {rate} Hz is more than {MAX_STEPS} plant steps")]
    TooLong { duration: f64, rate: f64 },
}

impl Timing {
    pub fn new(
        plant_rate_hz: f64,
        control_rate_hz: f64,
        duration_s: f64,
    ) -> Result<Self, TimingError> {
        if !(plant_rate_hz.is_finite() && plant_rate_hz > 0.0 && plant_rate_hz <= MAX_RATE_HZ) {
            return Err(TimingError::PlantRate(plant_rate_hz));
        }
        if !(control_rate_hz.is_finite() && control_rate_hz > 0.0) {
            return Err(TimingError::ControlRate(control_rate_hz));
        }
        let ratio_f = plant_rate_hz / control_rate_hz;
        let ratio = ratio_f.round();
        if ratio < 1.0 || (ratio_f - ratio).abs() > 1e-9 * ratio_f {
            return Err(TimingError::NotMultiple {
                plant: plant_rate_hz,
                control: control_rate_hz,
            });
        }
        if !(duration_s.is_finite() && duration_s > 0.0) {
            return Err(TimingError::Duration(duration_s));
        }
        // A duration that is a whole number of steps up to rounding counts as that number.
        let steps_f = (duration_s * plant_rate_hz - 1e-6).ceil().max(1.0);
        if steps_f > MAX_STEPS as f64 {
            return Err(TimingError::TooLong {
                duration: duration_s,
                rate: plant_rate_hz,
            });
        }
        Ok(Self {
            plant_rate_hz,
            control_rate_hz,
            duration_s,
            ratio: ratio as u64,
            steps: steps_f as u64,
        })
    }

    pub fn dt(&self) -> f64 {
        1.0 / self.plant_rate_hz
    }

    /// The plant period in whole nanoseconds (what a real-time loop paces at).
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.plant_rate_hz).round() as u64
    }

    /// The control period in whole nanoseconds.
    pub fn control_period_ns(&self) -> u64 {
        (1e9 / self.control_rate_hz).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_must_divide_and_be_positive() {
        assert_eq!(Timing::new(1000.0, 250.0, 30.0).unwrap().ratio, 4);
        assert_eq!(Timing::new(1000.0, 1000.0, 30.0).unwrap().steps, 30_000);
        assert_eq!(Timing::new(1000.0, 1000.0, 0.0105).unwrap().steps, 11);
        assert!(matches!(
            Timing::new(1000.0, 300.0, 1.0),
            Err(TimingError::NotMultiple { .. })
        ));
        assert!(matches!(
            Timing::new(1000.0, 2000.0, 1.0),
            Err(TimingError::NotMultiple { .. })
        ));
        assert!(matches!(
            Timing::new(0.0, 1.0, 1.0),
            Err(TimingError::PlantRate(_))
        ));
        assert!(matches!(
            Timing::new(f64::NAN, 1.0, 1.0),
            Err(TimingError::PlantRate(_))
        ));
        assert!(matches!(
            Timing::new(1000.0, -1.0, 1.0),
            Err(TimingError::ControlRate(_))
        ));
        assert!(matches!(
            Timing::new(1000.0, 1000.0, -1.0),
            Err(TimingError::Duration(_))
        ));
        assert!(matches!(
            Timing::new(1e6, 1e6, 1e12),
            Err(TimingError::TooLong { .. })
        ));
    }
}
