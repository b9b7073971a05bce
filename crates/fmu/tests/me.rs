//! Model Exchange, integrated by the rig's RK4: real FMUs of FMI 2.0 and 3.0, built here from C
//! (`support/`), a damped pendulum whose every step is checked against an RK4 of the same ODE
//! computed here, and the warnings and errors the rig gives for what it cannot do.

mod support;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use hil_fmu::{FmuModel, FmuOptions, Interface, StepError};
use support::{Fmi, Pendulum};

/// Counts the allocations of the current thread, for the test that a step makes none.
struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the count is a thread-local `Cell` without a
// destructor, which allocates nothing.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        // SAFETY: the caller's layout, passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above, that is from `System`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

const H: f64 = 0.001;
/// 2 s at 1 kHz.
const STEPS: usize = 2000;
/// The parameters set, none of them the FMU's default.
const M: f64 = 1.2;
const L: f64 = 0.8;
const G: f64 = 9.81;
const B: f64 = 0.15;
const THETA0: f64 = 0.5;

/// The torque of step k, held over it.
fn torque(k: usize) -> f64 {
    0.4 * (2.0 * std::f64::consts::PI * 1.5 * k as f64 * H).sin() + 0.1
}

/// The pendulum's ODE, written as the FMU's C has it.
fn f(u: f64, x: [f64; 2]) -> [f64; 2] {
    [x[1], (u - B * x[1]) / (M * L * L) - G / L * x[0].sin()]
}

/// One classic RK4 step of the ODE with the torque `u` held.
fn rk4(u: f64, x: [f64; 2], h: f64) -> [f64; 2] {
    let half = 0.5 * h;
    let k1 = f(u, x);
    let k2 = f(u, [x[0] + half * k1[0], x[1] + half * k1[1]]);
    let k3 = f(u, [x[0] + half * k2[0], x[1] + half * k2[1]]);
    let k4 = f(u, [x[0] + h * k3[0], x[1] + h * k3[1]]);
    let sixth = h / 6.0;
    let step = |i: usize| x[i] + sixth * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    [step(0), step(1)]
}

fn options(interface: Interface) -> FmuOptions {
    let mut o = FmuOptions::new(H);
    o.interface = interface;
    o.params = vec![
        ("m".into(), M),
        ("l".into(), L),
        ("g".into(), G),
        ("b".into(), B),
    ];
    o
}

/// Steps `model` over the 2 s with the torque, checking every step's theta and omega (its
/// outputs 0 and 1) against `expected(k, x_k) -> x_(k+1)`; returns the largest difference and
/// the range theta swept.
fn compare(
    model: &mut FmuModel,
    mut expected: impl FnMut(usize, [f64; 2]) -> [f64; 2],
) -> (f64, f64) {
    let names: Vec<&str> = model.outputs().iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, ["theta", "omega", "y"]);
    let mut x = [THETA0, 0.0];
    let mut y = [0.0; 3];
    let (mut worst, mut lo, mut hi) = (0.0f64, f64::MAX, f64::MIN);
    for k in 0..STEPS {
        let u = torque(k);
        model.step(&[u], &mut y).unwrap();
        x = expected(k, x);
        for i in 0..2 {
            worst = worst.max((y[i] - x[i]).abs());
        }
        // y = m u + time, at the step's end: time is (k + 1) h.
        assert!(
            (y[2] - (M * u + (k + 1) as f64 * H)).abs() <= 1e-12,
            "k = {k}"
        );
        lo = lo.min(y[0]);
        hi = hi.max(y[0]);
    }
    assert_eq!(model.steps(), STEPS as u64);
    (worst, hi - lo)
}

fn rk4_of_the_ode_to_1e_12(fmi: Fmi) {
    let dir = tempfile::tempdir().unwrap();
    let path = Pendulum::me(fmi).build(dir.path(), "pendulum.fmu");
    let mut model = FmuModel::open(&path, &options(Interface::ModelExchange)).unwrap();
    assert_eq!(model.interface(), Interface::ModelExchange);
    let (worst, swept) = compare(&mut model, |k, x| rk4(torque(k), x, H));
    eprintln!("{fmi:?}: largest difference {worst:e}, theta swept {swept} rad");
    assert!(worst <= 1e-12, "{fmi:?}: largest difference {worst}");
    // Not a pendulum at rest: the check has something to check.
    assert!(swept > 0.5, "{fmi:?}: theta swept {swept} rad only");
}

#[test]
fn fmi2_model_exchange_steps_as_an_rk4_of_the_ode_computed_here_to_1e_12() {
    rk4_of_the_ode_to_1e_12(Fmi::V2);
}

#[test]
fn fmi3_model_exchange_steps_as_an_rk4_of_the_ode_computed_here_to_1e_12() {
    rk4_of_the_ode_to_1e_12(Fmi::V3);
}

#[test]
fn an_fmu_with_model_exchange_only_opens_by_default_and_is_stepped_by_it() {
    for fmi in [Fmi::V2, Fmi::V3] {
        let dir = tempfile::tempdir().unwrap();
        let path = Pendulum::me(fmi).build(dir.path(), "pendulum.fmu");
        let mut model = FmuModel::open(&path, &FmuOptions::new(H)).unwrap();
        assert_eq!(model.interface(), Interface::ModelExchange, "{fmi:?}");
        assert!(
            model.warnings().iter().any(|w| w
                .contains("it has no Co-Simulation interface: it is stepped by Model Exchange")),
            "{fmi:?}: {:?}",
            model.warnings()
        );
        let states: Vec<(&str, &str)> = model
            .states()
            .iter()
            .map(|s| (s.name.as_str(), s.derivative.as_str()))
            .collect();
        assert_eq!(
            states,
            [("theta", "der(theta)"), ("omega", "der(omega)")],
            "{fmi:?}"
        );
        let mut y = [0.0; 3];
        model.read_outputs(&mut y).unwrap();
        assert_eq!(y[..2], [THETA0, 0.0], "{fmi:?}");
        for _ in 0..10 {
            model.step(&[0.0], &mut y).unwrap();
        }
        // The FMU's own parameters (l = 1, g = 9.81): falling from 0.5 rad.
        assert!(y[0] < THETA0 && y[1] < 0.0, "{fmi:?}: {y:?}");
    }
}

#[test]
fn co_simulation_stays_the_default_where_an_fmu_has_both_and_model_exchange_steps_when_asked() {
    for fmi in [Fmi::V2, Fmi::V3] {
        let dir = tempfile::tempdir().unwrap();
        let both = Pendulum {
            co_simulation: true,
            ..Pendulum::me(fmi)
        };
        let path = both.build(dir.path(), "pendulum.fmu");
        let mut cs = FmuModel::open(&path, &options(Interface::CoSimulation)).unwrap();
        assert_eq!(cs.interface(), Interface::CoSimulation, "{fmi:?}");
        assert!(cs.warnings().is_empty(), "{fmi:?}: {:?}", cs.warnings());
        assert!(cs.states().is_empty());
        let mut me = FmuModel::open(&path, &options(Interface::ModelExchange)).unwrap();
        assert_eq!(me.interface(), Interface::ModelExchange, "{fmi:?}");
        // The FMU's doStep is one RK4 step of its own, in C: the rig's, step for step.
        let mut y_cs = [0.0; 3];
        let (worst, _) = compare(&mut me, |k, _| {
            cs.step(&[torque(k)], &mut y_cs).unwrap();
            [y_cs[0], y_cs[1]]
        });
        eprintln!("{fmi:?}: Co-Simulation and Model Exchange differ by {worst:e}");
        assert!(
            worst <= 1e-12,
            "{fmi:?}: Co-Simulation and Model Exchange differ by {worst}"
        );
    }
}

#[test]
fn event_indicators_in_the_description_are_warned_about_as_not_located() {
    for fmi in [Fmi::V2, Fmi::V3] {
        let dir = tempfile::tempdir().unwrap();
        let with = Pendulum {
            event_indicators: 1,
            co_simulation: true,
            ..Pendulum::me(fmi)
        };
        let path = with.build(dir.path(), "indicators.fmu");
        let model = FmuModel::open(&path, &options(Interface::ModelExchange)).unwrap();
        let warned = |m: &FmuModel| {
            m.warnings().iter().any(|w| {
                w == "it declares 1 event indicator: stepped by Model Exchange at a fixed step, \
                      its state events are not located (a zero crossing between two steps is \
                      missed) and its time events are not handled"
            })
        };
        assert!(warned(&model), "{fmi:?}: {:?}", model.warnings());
        // Co-Simulation handles its events itself: nothing to say.
        let cs = FmuModel::open(&path, &options(Interface::CoSimulation)).unwrap();
        assert!(!warned(&cs), "{fmi:?}: {:?}", cs.warnings());
        // Nor is there without indicators.
        let path = Pendulum::me(fmi).build(dir.path(), "none.fmu");
        let model = FmuModel::open(&path, &options(Interface::ModelExchange)).unwrap();
        assert!(
            model.warnings().is_empty(),
            "{fmi:?}: {:?}",
            model.warnings()
        );
    }
}

#[test]
fn a_nan_derivative_ends_the_step_with_an_error_naming_it_and_t() {
    for fmi in [Fmi::V2, Fmi::V3] {
        let dir = tempfile::tempdir().unwrap();
        let path = Pendulum::me(fmi).build(dir.path(), "pendulum.fmu");
        let mut o = options(Interface::ModelExchange);
        o.params.push(("nan_at".into(), 0.25));
        let mut model = FmuModel::open(&path, &o).unwrap();
        let mut y = [0.0; 3];
        let e = loop {
            if let Err(e) = model.step(&[0.1], &mut y) {
                break e;
            }
            assert!(model.steps() < 1000, "{fmi:?}: no error by t = 1 s");
        };
        // The step from 0.249 s evaluates der(omega) at 0.25 s in its fourth stage.
        assert_eq!(model.steps(), 249, "{fmi:?}");
        match &e {
            StepError::DerivativeNotFinite {
                name,
                t,
                value,
                stage,
                step_t,
            } => {
                assert_eq!(name, "der(omega)");
                assert_eq!(*t, 250.0 * H);
                assert!(value.is_nan());
                assert_eq!(*stage, 4);
                assert_eq!(*step_t, 249.0 * H);
            }
            other => panic!("{fmi:?}: {other}"),
        }
        assert!(
            e.to_string()
                .starts_with("derivative `der(omega)` is NaN at t = 0.25 s (RK4 stage 4 of the step from t = 0.249"),
            "{fmi:?}: {e}"
        );
        // The model fails once and steps no more.
        assert_eq!(model.step(&[0.1], &mut y), Err(StepError::Failed));
    }
}

#[test]
fn an_event_the_fmu_asks_for_at_a_completed_step_is_iterated_and_its_new_states_taken() {
    for fmi in [Fmi::V2, Fmi::V3] {
        let dir = tempfile::tempdir().unwrap();
        let path = Pendulum::me(fmi).build(dir.path(), "pendulum.fmu");
        let mut o = options(Interface::ModelExchange);
        o.params.push(("kick_at".into(), 1.0));
        let mut model = FmuModel::open(&path, &o).unwrap();
        // At the first step that ends at or past 1 s, the FMU reverses omega in its event
        // iteration; the rig carries on from the states it reads back.
        let mut kicked = None;
        let (worst, _) = compare(&mut model, |k, x| {
            let mut x = rk4(torque(k), x, H);
            if kicked.is_none() && (k + 1) as f64 * H >= 1.0 {
                x[1] = -x[1];
                kicked = Some(k);
            }
            x
        });
        assert_eq!(kicked, Some(999));
        eprintln!("{fmi:?}: with the kick, largest difference {worst:e}");
        assert!(worst <= 1e-12, "{fmi:?}: largest difference {worst}");
    }
}

#[test]
fn an_fmu_without_continuous_states_steps_its_outputs_algebraic_in_the_inputs() {
    for fmi in [Fmi::V2, Fmi::V3] {
        let dir = tempfile::tempdir().unwrap();
        let algebraic = Pendulum {
            states: false,
            ..Pendulum::me(fmi)
        };
        let path = algebraic.build(dir.path(), "gain.fmu");
        let mut o = FmuOptions::new(H);
        o.params.push(("m".into(), M));
        let mut model = FmuModel::open(&path, &o).unwrap();
        assert_eq!(model.interface(), Interface::ModelExchange);
        assert!(model.states().is_empty());
        let mut y = [0.0];
        for k in 0..STEPS {
            let u = torque(k);
            model.step(&[u], &mut y).unwrap();
            assert_eq!(y[0], M * u + (k + 1) as f64 * H, "{fmi:?}: k = {k}");
        }
    }
}

#[test]
fn a_model_exchange_step_allocates_nothing() {
    for fmi in [Fmi::V2, Fmi::V3] {
        let dir = tempfile::tempdir().unwrap();
        let path = Pendulum::me(fmi).build(dir.path(), "pendulum.fmu");
        let mut model = FmuModel::open(&path, &options(Interface::ModelExchange)).unwrap();
        let mut y = [0.0; 3];
        let before = allocations();
        for k in 0..STEPS {
            model.step(&[torque(k)], &mut y).unwrap();
        }
        assert_eq!(allocations() - before, 0, "{fmi:?}");
    }
}
