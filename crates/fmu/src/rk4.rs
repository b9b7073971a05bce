//! Model Exchange at the plant's fixed step: one classic RK4 step of the FMU's continuous states
//! over each plant step, and the event iteration the FMU asks for at the end of one. Every
//! buffer is allocated when the model opens; a step allocates nothing.

use crate::instance::{Instance, Status, StepOutcome};

/// How many calls of `newDiscreteStates` / `updateDiscreteStates` an event iteration may take
/// before the rig gives up on it.
pub const MAX_EVENT_ITERATIONS: u32 = 100;

/// Why a step or an event iteration stopped, for the caller to name.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Fault {
    Call {
        call: &'static str,
        status: Status,
        t: f64,
    },
    /// Derivative `index` came back non-finite at RK4 stage `stage` (1 to 4), evaluated at `t`.
    Derivative {
        index: usize,
        value: f64,
        t: f64,
        stage: u8,
    },
    State {
        index: usize,
        value: f64,
        t: f64,
    },
    Terminate {
        t: f64,
    },
    /// The event iteration still asked for more after [`MAX_EVENT_ITERATIONS`] calls of `call`.
    Unsettled {
        call: &'static str,
        t: f64,
    },
}

fn check((call, status): (&'static str, Status), t: f64) -> Result<(), Fault> {
    if status == Status::Ok {
        Ok(())
    } else {
        Err(Fault::Call { call, status, t })
    }
}

fn finite(x: &[f64], t: f64) -> Result<(), Fault> {
    match x.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Fault::State {
            index,
            value: x[index],
            t,
        }),
        None => Ok(()),
    }
}

/// The states and the stage buffers of the classic fourth-order Runge-Kutta method.
#[derive(Debug, Default)]
pub struct Rk4 {
    /// The continuous states at the model's time.
    pub x: Vec<f64>,
    /// The states a stage is evaluated at.
    xs: Vec<f64>,
    k1: Vec<f64>,
    k2: Vec<f64>,
    k3: Vec<f64>,
    k4: Vec<f64>,
}

impl Rk4 {
    /// The buffers for `n` states, all zero.
    pub fn new(n: usize) -> Self {
        Self {
            x: vec![0.0; n],
            xs: vec![0.0; n],
            k1: vec![0.0; n],
            k2: vec![0.0; n],
            k3: vec![0.0; n],
            k4: vec![0.0; n],
        }
    }

    /// One RK4 step of the states from `t` over `h` to `t1` (`t + h`, as the caller counts
    /// time): the derivatives at t, t + h/2 (twice) and t1, each after setting the time and the
    /// stage's states; then the new states set at t1 and `completedIntegratorStep`. The inputs
    /// are the caller's, set before and held over the step. Without states, only the time moves.
    pub fn step(&mut self, fmu: &Instance, t: f64, h: f64, t1: f64) -> Result<StepOutcome, Fault> {
        let Self {
            x,
            xs,
            k1,
            k2,
            k3,
            k4,
        } = self;
        if !x.is_empty() {
            let half = 0.5 * h;
            let mid = t + half;
            derivatives(fmu, t, x, k1, 1)?;
            for ((s, x), k) in xs.iter_mut().zip(x.iter()).zip(k1.iter()) {
                *s = x + half * k;
            }
            derivatives(fmu, mid, xs, k2, 2)?;
            for ((s, x), k) in xs.iter_mut().zip(x.iter()).zip(k2.iter()) {
                *s = x + half * k;
            }
            derivatives(fmu, mid, xs, k3, 3)?;
            for ((s, x), k) in xs.iter_mut().zip(x.iter()).zip(k3.iter()) {
                *s = x + h * k;
            }
            derivatives(fmu, t1, xs, k4, 4)?;
            let sixth = h / 6.0;
            for (i, x) in x.iter_mut().enumerate() {
                *x += sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
            }
            finite(x, t1)?;
        }
        check(fmu.set_time(t1), t1)?;
        if !x.is_empty() {
            check(fmu.set_states(x), t1)?;
        }
        let (call, status, outcome) = fmu.completed_integrator_step();
        check((call, status), t1)?;
        Ok(outcome)
    }
}

/// The derivatives at `t` and the states `x` into `dx`, checked finite.
fn derivatives(fmu: &Instance, t: f64, x: &[f64], dx: &mut [f64], stage: u8) -> Result<(), Fault> {
    check(fmu.set_time(t), t)?;
    check(fmu.set_states(x), t)?;
    check(fmu.get_derivatives(dx), t)?;
    match dx.iter().position(|v| !v.is_finite()) {
        Some(index) => Err(Fault::Derivative {
            index,
            value: dx[index],
            t,
            stage,
        }),
        None => Ok(()),
    }
}

/// The event iteration at `t`: `enterEventMode` if `enter` (not after initialization, which
/// ends in event mode), `newDiscreteStates` (2.0) / `updateDiscreteStates` (3.0) until the FMU
/// needs no more, then `enterContinuousTimeMode`; the states are read again into `x` if the FMU
/// says they changed. Returns the next time event the FMU asks for, if any (the rig does not
/// schedule it).
pub fn event_iteration(
    fmu: &Instance,
    x: &mut [f64],
    t: f64,
    enter: bool,
) -> Result<Option<f64>, Fault> {
    if enter {
        check(fmu.enter_event_mode(), t)?;
    }
    let mut changed = false;
    let mut next_event = None;
    let mut settled = false;
    let mut last = "";
    for _ in 0..MAX_EVENT_ITERATIONS {
        let (call, status, d) = fmu.new_discrete_states();
        check((call, status), t)?;
        last = call;
        if d.terminate {
            return Err(Fault::Terminate { t });
        }
        changed |= d.values_of_states_changed;
        next_event = d.next_event_time;
        if !d.more {
            settled = true;
            break;
        }
    }
    if !settled {
        return Err(Fault::Unsettled { call: last, t });
    }
    check(fmu.enter_continuous_time_mode(), t)?;
    if changed && !x.is_empty() {
        check(fmu.get_states(x), t)?;
        finite(x, t)?;
    }
    Ok(next_event)
}
