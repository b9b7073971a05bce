//! One instance of the quadrotor FMU: the plant, its parameters and inputs, and the FMI state
//! machine the C functions drive (instantiated → initialization → stepping).

use hil_plant::{Params, Plant, PlantOptions, state};

use crate::description::DEFAULT_STEP_S;
use crate::variables::{Kind, VARIABLES, VR_ACC, VR_STATE, VR_TIME, VR_W, param, set_param};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Instantiated,
    Initializing,
    Stepping,
    Terminated,
}

/// Why a call was refused: a sentence for the importer's logger.
pub type Refusal = String;

pub struct Instance {
    pub name: String,
    defaults: (Params, [f64; 4]),
    params: Params,
    start: [f64; 4],
    w: [f64; 4],
    plant: Option<Plant>,
    pub phase: Phase,
    start_time: f64,
}

impl Instance {
    /// An instance whose parameters start at `defaults` (the archive's start values).
    pub fn new(name: String, defaults: (Params, [f64; 4])) -> Self {
        Self {
            name,
            defaults,
            params: defaults.0,
            start: defaults.1,
            w: [0.0; 4],
            plant: None,
            phase: Phase::Instantiated,
            start_time: 0.0,
        }
    }

    pub fn reset(&mut self) {
        *self = Self::new(std::mem::take(&mut self.name), self.defaults);
    }

    /// FMI 2.0's setupExperiment: the start time, before initialization.
    pub fn setup(&mut self, start_time: f64) -> Result<(), Refusal> {
        if !start_time.is_finite() {
            return Err("the start time is not finite".into());
        }
        self.start_time = start_time;
        Ok(())
    }

    /// Enters initialization (at `start_time`, FMI 3.0's way of giving it).
    pub fn enter_initialization(&mut self, start_time: Option<f64>) -> Result<(), Refusal> {
        if self.phase != Phase::Instantiated {
            return Err("not after instantiation".into());
        }
        if let Some(t) = start_time {
            self.setup(t)?;
        }
        self.phase = Phase::Initializing;
        Ok(())
    }

    /// Every value of `vrs` into `values` (as many).
    pub fn get_all(&self, vrs: &[u32], values: &mut [f64]) -> Result<(), Refusal> {
        for (vr, v) in vrs.iter().zip(values) {
            *v = self.get(*vr)?;
        }
        Ok(())
    }

    /// Sets every value of `vrs` from `values` (as many), up to the first refused.
    pub fn set_all(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), Refusal> {
        for (vr, v) in vrs.iter().zip(values) {
            self.set(*vr, *v)?;
        }
        Ok(())
    }

    /// A `doStep` call: only while stepping.
    pub fn step(&mut self, t: f64, h: f64) -> Result<(), Refusal> {
        if self.phase != Phase::Stepping {
            return Err("not after initialization".into());
        }
        self.do_step(t, h)
    }

    /// The plant at rest at the start pose, stepped at `dt`.
    fn build(&self, dt: f64) -> Result<Plant, Refusal> {
        Self::build_with(self.params, self.start, dt)
    }

    fn build_with(params: Params, start: [f64; 4], dt: f64) -> Result<Plant, Refusal> {
        let [x, y, z, psi] = start;
        Plant::new(
            params,
            PlantOptions {
                dt,
                initial: state::at_rest(x, y, z, psi),
                disturbance: Default::default(),
                ground: false,
            },
        )
        .map_err(|e| format!("the parameters are refused: {e}"))
    }

    /// Leaves initialization: the plant is built from the parameters as set.
    pub fn exit_initialization(&mut self) -> Result<(), Refusal> {
        if self.phase != Phase::Initializing {
            return Err("not in initialization mode".into());
        }
        // The rotors take their first command at the first doStep, as the plant process's do
        // at its first control tick.
        self.plant = Some(self.build(DEFAULT_STEP_S)?);
        self.phase = Phase::Stepping;
        Ok(())
    }

    pub fn time(&self) -> f64 {
        self.start_time + self.plant.as_ref().map_or(0.0, Plant::time)
    }

    pub fn get(&self, vr: u32) -> Result<f64, Refusal> {
        if vr == VR_TIME {
            return Ok(self.time());
        }
        let kind = VARIABLES
            .iter()
            .find(|v| v.vr == vr)
            .map(|v| v.kind)
            .ok_or_else(|| format!("no variable has the value reference {vr}"))?;
        Ok(match kind {
            Kind::Parameter => param(&self.params, vr).unwrap_or(f64::NAN),
            Kind::Start => self.start[(vr - 11) as usize],
            Kind::Input => self.w[(vr - VR_W) as usize],
            Kind::Output => {
                let initial;
                let s = match &self.plant {
                    Some(p) => p.state(),
                    None => {
                        let [x, y, z, psi] = self.start;
                        initial = state::at_rest(x, y, z, psi);
                        &initial
                    }
                };
                if vr < VR_ACC {
                    s[(vr - VR_STATE) as usize]
                } else {
                    let acc = match &self.plant {
                        Some(p) => p.specific_force(),
                        // At rest, before the model is built: what an accelerometer reads
                        // hanging still.
                        None => [0.0, 0.0, self.params.g],
                    };
                    acc[(vr - VR_ACC) as usize]
                }
            }
        })
    }

    pub fn set(&mut self, vr: u32, value: f64) -> Result<(), Refusal> {
        let v = VARIABLES
            .iter()
            .find(|v| v.vr == vr)
            .ok_or_else(|| format!("no variable has the value reference {vr}"))?;
        match v.kind {
            Kind::Input => {
                if !value.is_finite() {
                    return Err(format!("input {} = {value} is not finite", v.name));
                }
                self.w[(vr - VR_W) as usize] = value;
                Ok(())
            }
            Kind::Output => Err(format!("{} is an output: it cannot be set", v.name)),
            Kind::Parameter | Kind::Start if self.plant.is_some() => Err(format!(
                "{} is a fixed parameter: it can be set before initialization ends only",
                v.name
            )),
            Kind::Parameter => {
                set_param(&mut self.params, vr, value);
                Ok(())
            }
            Kind::Start => {
                self.start[(vr - 11) as usize] = value;
                Ok(())
            }
        }
    }

    /// One communication step from `t` over `h`: the rotor commands held, one RK4 step of the
    /// plant. `h` must be the FMU's step (up to rounding: an importer's step may be the
    /// difference of two times); the first step may choose another, kept from then on.
    fn do_step(&mut self, t: f64, h: f64) -> Result<(), Refusal> {
        let Some(plant) = &mut self.plant else {
            return Err("doStep before initialization ended".into());
        };
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * a.abs().max(b.abs());
        if !close(h, plant.dt()) {
            if plant.steps() > 0 {
                return Err(format!(
                    "the communication step {h} s is not the FMU's fixed step {} s",
                    plant.dt()
                ));
            }
            *plant = Self::build_with(self.params, self.start, h)?;
        }
        let now = self.start_time + plant.time();
        if !close(t - self.start_time + 1.0, plant.time() + 1.0) {
            return Err(format!(
                "doStep at t = {t} s, but the model is at t = {now} s"
            ));
        }
        plant
            .set_rotor_command(self.w)
            .map_err(|e| format!("{e}"))?;
        plant.step();
        if plant.has_diverged() {
            return Err(format!(
                "the body left every physical range at t = {} s",
                self.start_time + plant.time()
            ));
        }
        Ok(())
    }
}

/// The start values written into the archive (`VR VALUE` lines), over the defaults.
pub fn read_start_values(text: &str) -> (Params, [f64; 4]) {
    let mut p = Params::default();
    let mut start = [0.0; 4];
    for line in text.lines() {
        let mut it = line.split_whitespace();
        let (Some(vr), Some(value)) = (it.next(), it.next()) else {
            continue;
        };
        let (Ok(vr), Ok(value)) = (vr.parse::<u32>(), value.parse::<f64>()) else {
            continue;
        };
        if !set_param(&mut p, vr, value) && (11..15).contains(&vr) {
            start[(vr - 11) as usize] = value;
        }
    }
    (p, start)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ready() -> Instance {
        let mut i = Instance::new("q".into(), Default::default());
        i.enter_initialization(Some(0.0)).unwrap();
        i.exit_initialization().unwrap();
        i
    }

    #[test]
    fn a_step_of_the_fmu_is_a_step_of_the_plant_with_the_rotor_speeds_held() {
        let mut fmu = ready();
        let mut plant = Instance::build_with(Params::default(), [0.0; 4], DEFAULT_STEP_S).unwrap();
        for (vr, w) in (VR_W..VR_W + 4).zip([400.0, 410.0, 400.0, 390.0]) {
            fmu.set(vr, w).unwrap();
        }
        for k in 0..100 {
            fmu.step(k as f64 * 0.001, 0.001).unwrap();
            plant
                .set_rotor_command([400.0, 410.0, 400.0, 390.0])
                .unwrap();
            plant.step();
        }
        for (i, name) in state::STATE_NAMES.iter().enumerate() {
            assert_eq!(
                fmu.get(VR_STATE + i as u32).unwrap(),
                plant.state()[i],
                "{name}"
            );
        }
        assert_eq!(fmu.get(VR_ACC + 2).unwrap(), plant.specific_force()[2]);
    }

    #[test]
    fn steps_and_settings_the_model_cannot_take_are_refused_with_the_reason() {
        let mut fmu = ready();
        assert!(
            fmu.set(0, 2.0)
                .unwrap_err()
                .contains("m is a fixed parameter")
        );
        assert!(
            fmu.set(VR_STATE, 1.0)
                .unwrap_err()
                .contains("x is an output")
        );
        assert!(
            fmu.set(VR_W, f64::NAN)
                .unwrap_err()
                .contains("w1 = NaN is not finite")
        );
        assert!(fmu.get(99).unwrap_err().contains("value reference 99"));
        assert!(
            fmu.step(0.5, 0.001)
                .unwrap_err()
                .contains("the model is at t = 0 s")
        );
        // The first step may choose the step; later ones must keep it (up to rounding).
        fmu.step(0.0, 0.002).unwrap();
        fmu.step(0.002, 0.004 - 0.002).unwrap();
        assert!(
            fmu.step(0.004, 0.001)
                .unwrap_err()
                .contains("not the FMU's fixed step 0.002 s")
        );
        let mut bad = Instance::new("q".into(), Default::default());
        assert!(
            bad.step(0.0, 0.001)
                .unwrap_err()
                .contains("not after initialization")
        );
        assert!(
            bad.exit_initialization()
                .unwrap_err()
                .contains("not in initialization")
        );
        bad.set(0, -1.0).unwrap();
        bad.enter_initialization(None).unwrap();
        assert!(
            bad.exit_initialization()
                .unwrap_err()
                .contains("`plant.m` must be > 0")
        );
    }

    #[test]
    fn the_archives_start_values_are_the_instances_defaults() {
        let p = Params {
            m: 1.4,
            ..Default::default()
        };
        let text = crate::description::start_values(&p, [1.0, 2.0, 3.0, 0.5]);
        let (q, start) = read_start_values(&text);
        assert_eq!(q.m, 1.4);
        assert_eq!(start, [1.0, 2.0, 3.0, 0.5]);
        let i = Instance::new("q".into(), (q, start));
        assert_eq!(i.get(0).unwrap(), 1.4);
        assert_eq!(i.get(VR_STATE + 2).unwrap(), 3.0);
    }
}
