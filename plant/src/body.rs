//! The body a plant-side node flies, whatever is on the other end (our controller, a bridge's
//! wire, Betaflight): built at rest where its reference starts, its step recorded the same way,
//! its flight summed up the same way.

use hil_loop::timing::Timing;
use hil_record::events::Status;
use hil_record::flight_stats::FlightStats;
use hil_record::log_writer::RowSink;
use hil_record::report::FlightSummary;
use hil_reference::{RefSample, Reference};

use crate::plant::{Plant, PlantError, PlantOptions};
use crate::{Disturbance, Params, state};

/// The body a node flies and the flight it is asked for: the same for the plant process and
/// `hil vehicle`.
#[derive(Debug, Clone)]
pub struct BodyOptions {
    pub params: Params,
    pub disturbance: Disturbance,
    /// A floor at z = 0 ([`PlantOptions::ground`]).
    pub ground: bool,
    pub reference: Reference,
    pub timing: Timing,
    /// The law that flies it, for the summary.
    pub law: String,
}

impl BodyOptions {
    /// What a flight of `plant` on these options came to, in `wall_s` seconds.
    pub fn summary(&self, plant: &Plant, stats: &FlightStats, wall_s: f64) -> FlightSummary {
        summary(
            self.law.clone(),
            self.reference.name().to_owned(),
            &self.timing,
            self.timing.control_rate_hz,
            plant,
            stats,
            wall_s,
        )
    }
}

/// The plant at rest where the reference starts, stepped at the plant rate.
pub fn at_start(o: &BodyOptions) -> Result<Plant, PlantError> {
    let start = o.reference.start();
    Plant::new(
        o.params,
        PlantOptions {
            dt: o.timing.dt(),
            initial: state::at_rest(start.p[0], start.p[1], start.p[2], start.psi),
            disturbance: o.disturbance,
            ground: o.ground,
        },
    )
}

/// Records the plant's current step: the flight figures, the log row (if logging) and a
/// divergence; true if the flight has blown up. Shared by every process that runs a plant.
#[inline]
pub fn record_step(
    plant: &Plant,
    r: &RefSample,
    stats: &mut FlightStats,
    rows: Option<&mut RowSink>,
) -> bool {
    let t = plant.time();
    stats.record(t, plant.state(), r, plant.rotor_speeds());
    if let Some(rows) = rows {
        rows.push(plant.steps(), plant.log_row(r));
    }
    if plant.has_diverged() {
        stats.diverged(t);
        return true;
    }
    false
}

/// What a flight of `plant` came to, flown by `law` on `reference` for `wall_s` seconds.
pub fn summary(
    law: String,
    reference: String,
    timing: &Timing,
    control_rate_hz: f64,
    plant: &Plant,
    stats: &FlightStats,
    wall_s: f64,
) -> FlightSummary {
    let steps = plant.steps();
    FlightSummary {
        law,
        reference,
        duration_s: timing.duration_s,
        plant_rate_hz: timing.plant_rate_hz,
        control_rate_hz,
        steps,
        figures: stats.figures(),
        steps_per_s: steps as f64 / wall_s.max(1e-9),
        loop_wall_time_s: wall_s,
    }
}

/// The body's part of a loop's status event: its time, steps, tracking error and height; the
/// loop's own counts (overruns, late, failsafes, ...) are zero for the caller to fill in.
pub fn status(plant: &Plant, stats: &FlightStats) -> Status {
    Status {
        sim_time: plant.time(),
        steps: plant.steps(),
        position_error_m: Some(stats.last_error()),
        z_m: Some(plant.state()[state::Z]),
        ..Status::default()
    }
}
