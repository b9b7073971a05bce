//! The options that put an FMU in the plant's place, the same for every command that takes one.

use std::path::PathBuf;

use anyhow::anyhow;
use clap::{Args, ValueEnum};
use hil_fmu::{FmuOptions, Interface};
use hil_link::signals::SignalNames;

use super::failure::{Failure, input};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum InterfaceArg {
    /// The FMU steps itself over each plant step (an FMU with Model Exchange only is
    /// integrated by the rig, with a warning).
    CoSimulation,
    /// The rig integrates the FMU's derivatives with a fixed-step RK4, one step per plant step
    /// (events between steps are not located: docs/fmu.md).
    ModelExchange,
}

#[derive(Debug, Clone, Args)]
pub struct FmuArgs {
    /// A plant model as an FMU (FMI 3.0 or 2.0, Co-Simulation) in the quadrotor's place,
    /// stepped at the plant rate (docs/fmu.md).
    #[arg(long, value_name = "MODEL.fmu")]
    pub fmu: Option<PathBuf>,
    /// Which of the FMU's interfaces to step.
    #[arg(long, value_enum, default_value = "co-simulation", requires = "fmu")]
    pub fmi_interface: InterfaceArg,
    /// Set a parameter (or a start value) of the FMU before it initializes; repeat it for more.
    #[arg(long = "param", value_name = "NAME=VALUE", value_parser = parse_param, requires = "fmu")]
    pub params: Vec<(String, f64)>,
    /// The FMU's inputs the rig sets each step, by name, comma-separated (default: every
    /// input of type Real/Float64).
    #[arg(long, value_name = "NAME,...", value_delimiter = ',', requires = "fmu")]
    pub inputs: Option<Vec<String>>,
    /// The FMU's variables the rig reads each step, by name, comma-separated (default: every
    /// output of type Real/Float64).
    #[arg(long, value_name = "NAME,...", value_delimiter = ',', requires = "fmu")]
    pub outputs: Option<Vec<String>>,
    /// A library to load before the FMU's own, for the symbols it expects of its host (an FMU
    /// built by PythonFMU needs libpython3.X.so); repeat it for more.
    #[arg(long, value_name = "LIB.so", requires = "fmu")]
    pub fmu_preload: Vec<PathBuf>,
}

impl FmuArgs {
    /// The loader's options for a plant step of `step_s`.
    pub fn options(&self, step_s: f64) -> FmuOptions {
        FmuOptions {
            interface: match self.fmi_interface {
                InterfaceArg::CoSimulation => Interface::CoSimulation,
                InterfaceArg::ModelExchange => Interface::ModelExchange,
            },
            step_s,
            params: self.params.clone(),
            inputs: self.inputs.clone(),
            outputs: self.outputs.clone(),
            preload: self.fmu_preload.clone(),
        }
    }
}

impl FmuArgs {
    /// The same options on the command line of a child (`hil run`'s plant).
    pub fn to_args(&self) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(f) = &self.fmu {
            v.extend(["--fmu".into(), f.display().to_string()]);
        }
        if self.fmi_interface == InterfaceArg::ModelExchange {
            v.extend(["--fmi-interface".into(), "model-exchange".into()]);
        }
        for (name, value) in &self.params {
            v.extend(["--param".into(), format!("{name}={value:?}")]);
        }
        if let Some(i) = &self.inputs {
            v.extend(["--inputs".into(), i.join(",")]);
        }
        if let Some(o) = &self.outputs {
            v.extend(["--outputs".into(), o.join(",")]);
        }
        for p in &self.fmu_preload {
            v.extend(["--fmu-preload".into(), p.display().to_string()]);
        }
        v
    }
}

/// The names of a model's signals, as `hil run --fmu` passes them.
#[derive(Debug, Args)]
pub struct ModelNamesArgs {
    /// The model's outputs, comma-separated, in the order of the plant's Signals.
    #[arg(long, value_name = "NAME,...", env = "HIL_MODEL_OUTPUTS")]
    pub model_outputs: Option<String>,
    /// The model's inputs, comma-separated, in the order of the answer.
    #[arg(long, value_name = "NAME,...", env = "HIL_MODEL_INPUTS")]
    pub model_inputs: Option<String>,
}

impl ModelNamesArgs {
    pub fn names(&self) -> Result<SignalNames, Failure> {
        let need = |v: &Option<String>, opt: &str, var: &str| {
            v.clone().filter(|s| !s.trim().is_empty()).ok_or_else(|| {
                input(anyhow!(
                    "{opt} (or {var}) is not set: a model's controller needs the run's signal \
                     names (`hil run --fmu` sets them; `hil contract --fmu MODEL.fmu` prints them)"
                ))
            })
        };
        let outputs = need(&self.model_outputs, "--model-outputs", "HIL_MODEL_OUTPUTS")?;
        let inputs = need(&self.model_inputs, "--model-inputs", "HIL_MODEL_INPUTS")?;
        SignalNames::parse(&outputs, &inputs).map_err(input)
    }
}

/// `NAME=VALUE`, the value a finite number.
fn parse_param(s: &str) -> Result<(String, f64), String> {
    let Some((name, value)) = s.split_once('=') else {
        return Err(format!("`{s}` is not NAME=VALUE"));
    };
    let name = name.trim();
    if name.is_empty() {
        return Err(format!("`{s}` names no variable"));
    }
    match value.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok((name.to_owned(), v)),
        _ => Err(format!(
            "the value of `{name}`, `{value}`, is not a finite number"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_are_name_equals_a_finite_number() {
        assert_eq!(parse_param("l=0.8"), Ok(("l".into(), 0.8)));
        assert_eq!(parse_param(" m = 2 "), Ok(("m".into(), 2.0)));
        assert!(parse_param("l").unwrap_err().contains("is not NAME=VALUE"));
        assert!(parse_param("=1").unwrap_err().contains("names no variable"));
        assert!(
            parse_param("l=NaN")
                .unwrap_err()
                .contains("is not a finite number")
        );
        assert!(
            parse_param("l=x")
                .unwrap_err()
                .contains("`x`, is not a finite number")
        );
    }
}
