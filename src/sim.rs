//! `hil sim`: the plant and the controller stepped in one process, with the same step functions
//! the two processes run, as fast as the machine goes. It is the reference every other run is
//! compared with: deterministic, so two runs give the same log byte for byte.

use std::time::Instant;

use hil_controller::{Controller, DesignError, LawKind, Reference};
use hil_plant::{Plant, PlantError, PlantOptions, state};
use serde::Serialize;
use thiserror::Error;

use crate::config::Config;
use crate::flight_stats::{FlightFigures, FlightStats};
use crate::runlog::RunRow;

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
}

/// Everything a flight is made of.
#[derive(Debug, Clone)]
pub struct Flight {
    pub law: LawKind,
    pub reference: Reference,
    pub timing: Timing,
    pub config: Config,
}

#[derive(Debug, Error)]
pub enum SimError {
    #[error("cannot design the {law} law: {source}")]
    Design { law: LawKind, source: DesignError },
    #[error(transparent)]
    Plant(#[from] PlantError),
}

impl Flight {
    /// The controller of this flight, designed from the nominal parameters.
    pub fn controller(&self) -> Result<Controller, SimError> {
        Controller::new(
            self.law,
            &self.config.params,
            &self.config.controller,
            self.reference.clone(),
        )
        .map_err(|source| SimError::Design {
            law: self.law,
            source,
        })
    }

    /// The plant of this flight, at rest at the reference's first waypoint.
    pub fn plant(&self) -> Result<Plant, SimError> {
        let start = self.reference.start();
        let initial = state::at_rest(start.p[0], start.p[1], start.p[2], start.psi);
        let opts = PlantOptions {
            dt: self.timing.dt(),
            initial,
            disturbance: self.config.disturbance,
        };
        Ok(Plant::new(self.config.params, opts)?)
    }
}

/// What `hil sim --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct SimSummary {
    pub law: String,
    pub reference: String,
    pub duration_s: f64,
    pub plant_rate_hz: f64,
    pub control_rate_hz: f64,
    /// Plant integration steps taken.
    pub steps: u64,
    #[serde(flatten)]
    pub figures: FlightFigures,
    /// Plant steps per second of wall time of the stepping loop alone.
    pub steps_per_s: f64,
    pub loop_wall_time_s: f64,
}

pub struct SimOutcome {
    pub summary: SimSummary,
    /// Every `decimate`-th row, when asked for.
    pub rows: Vec<RunRow>,
}

/// Flies `flight`; keeps every `record_every`-th row of the log if set.
pub fn run(flight: &Flight, record_every: Option<u64>) -> Result<SimOutcome, SimError> {
    let controller = flight.controller()?;
    let mut plant = flight.plant()?;
    let timing = flight.timing;
    let reference = controller.reference();
    let mut stats = FlightStats::new(timing.duration_s);
    let mut rows = match record_every {
        Some(n) => Vec::with_capacity((timing.steps / n.max(1) + 1) as usize),
        None => Vec::new(),
    };
    let decimate = record_every.unwrap_or(u64::MAX).max(1);

    let started = Instant::now();
    for k in 0..=timing.steps {
        let t = plant.time();
        let r = reference.sample(t);
        if k % timing.ratio == 0 {
            let cmd = controller.step_with(&r, plant.state(), plant.rotor_speeds());
            // The controller clamps to the same limits and never emits a non-finite speed.
            let _ = plant.set_rotor_command(cmd.omega);
            stats.control_update(cmd.saturated);
        }
        stats.record(t, plant.state(), &r, plant.rotor_speeds());
        if record_every.is_some() && k % decimate == 0 {
            rows.push(RunRow {
                t,
                state: *plant.state(),
                reference: [r.p[0], r.p[1], r.p[2], r.psi],
                u: *plant.inputs(),
                w: *plant.rotor_speeds(),
            });
        }
        if plant.has_diverged() {
            stats.diverged(t);
            break;
        }
        if k < timing.steps {
            plant.step();
        }
    }
    let wall = started.elapsed().as_secs_f64();

    let summary = SimSummary {
        law: flight.law.to_string(),
        reference: flight.reference.name().to_owned(),
        duration_s: timing.duration_s,
        plant_rate_hz: timing.plant_rate_hz,
        control_rate_hz: timing.control_rate_hz,
        steps: plant.steps(),
        figures: stats.figures(),
        steps_per_s: plant.steps() as f64 / wall,
        loop_wall_time_s: wall,
    };
    Ok(SimOutcome { summary, rows })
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
