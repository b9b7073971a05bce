//! `hil controller --fmu CONTROLLER.fmu`: a controller exported as an FMU (the way a Simulink
//! controller reaches a HIL rig) flying a model's run, its inputs wired to the plant's outputs
//! by name and its outputs to the plant's inputs (docs/fmu.md).

use anyhow::anyhow;
use hil_fmu::FmuModel;
use hil_model::ModelController;

use super::controller::ControllerArgs;
use super::failure::{Failure, input};

/// A controller FMU behind [`ModelController`]: each answer sets its inputs from the plant's
/// outputs, steps it over one control period and reads the plant's inputs from its outputs.
pub struct FmuController {
    model: FmuModel,
    name: String,
    /// For each of the FMU's inputs, the index of the plant's output it takes.
    from_plant: Vec<usize>,
    /// For each of the plant's inputs, the index of the FMU's output that gives it.
    to_plant: Vec<usize>,
    cin: Vec<f64>,
    cout: Vec<f64>,
    failure: Option<String>,
}

impl FmuController {
    /// Wires `model` to the run's names, by name; every FMU input must be one of the plant's
    /// outputs, and every plant input one of the FMU's outputs.
    pub fn wire(model: FmuModel, names: &hil_link::signals::SignalNames) -> Result<Self, Failure> {
        let fmu = model.path().display().to_string();
        let list = |v: &[String]| v.join(", ");
        let from_plant = model
            .inputs()
            .iter()
            .map(|s| {
                names.output(&s.name).ok_or_else(|| {
                    input(anyhow!(
                        "--fmu {fmu}: the controller's input `{}` is none of the plant's outputs \
                         ({})",
                        s.name,
                        list(names.outputs())
                    ))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let outputs: Vec<&str> = model.outputs().iter().map(|s| s.name.as_str()).collect();
        let to_plant = names
            .inputs()
            .iter()
            .map(|n| {
                outputs.iter().position(|o| o == n).ok_or_else(|| {
                    input(anyhow!(
                        "--fmu {fmu}: the plant's input `{n}` is none of the controller's outputs \
                         ({})",
                        outputs.join(", ")
                    ))
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            name: model.description().model_name.clone(),
            cin: vec![0.0; model.inputs().len()],
            cout: vec![0.0; model.outputs().len()],
            model,
            from_plant,
            to_plant,
            failure: None,
        })
    }
}

impl ModelController for FmuController {
    fn name(&self) -> &str {
        &self.name
    }

    fn step(&mut self, _t: f64, y: &[f64], u: &mut [f64]) -> bool {
        for (c, &i) in self.cin.iter_mut().zip(&self.from_plant) {
            *c = y[i];
        }
        match self.model.step(&self.cin, &mut self.cout) {
            Ok(()) => {
                for (v, &i) in u.iter_mut().zip(&self.to_plant) {
                    *v = self.cout[i];
                }
            }
            Err(e) => {
                // The answer is refused as not finite, and this says why (off the loop: the
                // run ends here).
                if self.failure.is_none() {
                    self.failure = Some(e.to_string());
                }
                u.fill(f64::NAN);
            }
        }
        false
    }

    fn failure(&mut self) -> Option<String> {
        self.failure.take()
    }
}

/// Runs the controller FMU of `args.fmu` as the controller process; how its run ended.
pub fn run(args: ControllerArgs) -> Result<String, Failure> {
    let Some(path) = args.fmu.fmu.clone() else {
        return Err(input(anyhow!("--fmu: no controller FMU given")));
    };
    let course = args.process.course.course()?;
    // The controller FMU steps once per answer: at the control rate.
    let step_s = 1.0 / course.timing.control_rate_hz;
    let model = FmuModel::open(&path, &args.fmu.options(step_s))
        .map_err(|e| input(anyhow::Error::new(e).context("--fmu")))?;
    for w in model.warnings() {
        tracing::warn!("{}: {w}", path.display());
    }
    let names = args.names.names()?;
    let mut ctl = FmuController::wire(model, &names)?;
    super::model_controller::run(&args.process, &course, names, &mut ctl)
}
