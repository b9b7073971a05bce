//! The body a plant-side node flies, whatever is on the other end (our controller, a bridge's
//! wire, Betaflight): built at rest where its reference starts, its step recorded the same way,
//! its flight summed up the same way.

use hil_loop::timing::Timing;
use hil_record::flight_stats::FlightStats;
use hil_record::log_writer::RowSink;
use hil_record::report::FlightSummary;
use hil_reference::{RefSample, Reference};

use crate::plant::{Plant, PlantError, PlantOptions};
use crate::{Disturbance, Params, state};

/// The plant at rest where `reference` starts, stepped at the plant rate of `timing`.
pub fn at_start(
    params: Params,
    disturbance: Disturbance,
    ground: bool,
    reference: &Reference,
    timing: &Timing,
) -> Result<Plant, PlantError> {
    let start = reference.start();
    Plant::new(
        params,
        PlantOptions {
            dt: timing.dt(),
            initial: state::at_rest(start.p[0], start.p[1], start.p[2], start.psi),
            disturbance,
            ground,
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
