//! `hil sim`: the plant and the controller stepped in one process, with the same step functions
//! the two processes run, as fast as the machine goes. It is the reference every other run is
//! compared with: deterministic, so two runs give the same log byte for byte.

use std::time::Instant;

use hil_controller::{DesignError, LawKind, PaperController, Reference};
use hil_plant::body::BodyOptions;
use hil_plant::{Plant, PlantError, PlantOptions, state};
use thiserror::Error;

pub use hil_loop::timing::{Timing, TimingError};

use crate::config::{Config, Culprits};
use hil_record::flight_stats::FlightStats;
use hil_record::runlog::RunRow;

/// Everything a flight is made of.
/// What a flight is made of but the law: what a user's own controller is given
/// ([`crate::controller_main`]).
#[derive(Debug, Clone)]
pub struct Course {
    pub reference: Reference,
    pub timing: Timing,
    pub config: Config,
}

#[derive(Debug, Clone)]
pub struct Flight {
    pub law: LawKind,
    pub reference: Reference,
    pub timing: Timing,
    pub config: Config,
}

impl Flight {
    /// The body a plant-side process flies on this flight; `ground_by_default`: a floor at z = 0
    /// unless the configuration says otherwise (the real-time rigs have one, lockstep does not).
    pub fn body(&self, ground_by_default: bool) -> BodyOptions {
        BodyOptions {
            params: self.config.params,
            disturbance: self.config.disturbance,
            ground: self.config.ground.unwrap_or(ground_by_default),
            reference: self.reference.clone(),
            timing: self.timing,
            law: self.law.to_string(),
        }
    }
}

#[derive(Debug, Error)]
pub enum SimError {
    /// `culprits`: the keys of the configuration file the failure is due to.
    #[error("{}cannot design the {law} law: {source}", culprits.as_ref().map(|c| format!("{c}: ")).unwrap_or_default())]
    Design {
        law: LawKind,
        culprits: Option<Culprits>,
        source: DesignError,
    },
    #[error(transparent)]
    Plant(#[from] PlantError),
}

impl Flight {
    /// The controller of this flight, designed from the nominal parameters; a failure names
    /// the keys of the configuration file it is due to.
    pub fn controller(&self) -> Result<PaperController, SimError> {
        PaperController::new(
            self.law,
            &self.config.params,
            &self.config.controller,
            self.reference.clone(),
        )
        .map_err(|source| SimError::Design {
            law: self.law,
            culprits: self.config.culprits(|c| {
                hil_controller::Design::new(self.law, &c.params, &c.controller).is_ok()
            }),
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
            // The paper's free space unless the file asks for a floor: `hil sim` reproduces the
            // paper, and lockstep reproduces `hil sim`.
            ground: self.config.ground.unwrap_or(false),
        };
        Ok(Plant::new(self.config.params, opts)?)
    }
}

/// What `hil sim --json` prints: the flight summary every process shares.
pub use hil_record::report::FlightSummary as SimSummary;

pub struct SimOutcome {
    pub summary: SimSummary,
    /// The true state at the end of the flight (or where it diverged).
    pub final_state: state::State,
    /// Every `decimate`-th row, when asked for.
    pub rows: Vec<RunRow>,
    /// CLOCK_MONOTONIC when each row was stepped (ns): a recording's publish times.
    pub row_ns: Vec<u64>,
}

/// Flies `flight`; keeps every `record_every`-th row of the log if set.
pub fn run(flight: &Flight, record_every: Option<u64>) -> Result<SimOutcome, SimError> {
    let mut controller = flight.controller()?;
    let mut plant = flight.plant()?;
    let timing = flight.timing;
    // The controller's own, apart, as the controller is stepped (mutably) in the loop.
    let reference = controller.reference().clone();
    let mut stats = FlightStats::new(timing.duration_s);
    let mut rows = match record_every {
        Some(n) => Vec::with_capacity((timing.steps / n.max(1) + 1) as usize),
        None => Vec::new(),
    };
    let decimate = record_every.unwrap_or(u64::MAX).max(1);
    let mut row_ns = Vec::with_capacity(rows.capacity());

    let started = Instant::now();
    for k in 0..=timing.steps {
        let t = plant.time();
        let r = reference.sample(t);
        if k.is_multiple_of(timing.ratio) {
            // The controller sees what the plant process would publish: the measured state.
            let cmd = controller.step_with(t, &r, plant.measured_state(), plant.rotor_speeds());
            // The controller clamps to the same limits and never emits a non-finite speed.
            let _ = plant.set_rotor_command(cmd.omega);
            stats.control_update(cmd.saturated);
        }
        stats.record(t, plant.state(), &r, plant.rotor_speeds());
        if record_every.is_some() && k.is_multiple_of(decimate) {
            rows.push(plant.log_row(&r));
            row_ns.push(hil_loop::clock::monotonic_ns());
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
    Ok(SimOutcome {
        summary,
        final_state: *plant.state(),
        rows,
        row_ns,
    })
}
