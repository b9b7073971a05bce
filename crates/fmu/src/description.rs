//! What the rig reads of an FMU's `modelDescription.xml`, the same for FMI 2.0 and 3.0: its
//! interfaces, the step it can take, its variables, each with the name the rig calls it by, and
//! (for Model Exchange) its continuous states and event indicators.

use std::path::Path;

use fmi_rs::model_description::{fmi2, fmi3};

use crate::error::OpenError;

/// The FMI version of an FMU.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FmiVersion {
    V2,
    V3,
}

impl std::fmt::Display for FmiVersion {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FmiVersion::V2 => "2.0",
            FmiVersion::V3 => "3.0",
        })
    }
}

/// What a variable is to the model (FMI's `causality`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Causality {
    Parameter,
    CalculatedParameter,
    StructuralParameter,
    Input,
    Output,
    Local,
    Independent,
}

impl Causality {
    pub fn name(self) -> &'static str {
        match self {
            Causality::Parameter => "parameter",
            Causality::CalculatedParameter => "calculatedParameter",
            Causality::StructuralParameter => "structuralParameter",
            Causality::Input => "input",
            Causality::Output => "output",
            Causality::Local => "local",
            Causality::Independent => "independent",
        }
    }
}

/// One model variable.
#[derive(Debug, Clone, PartialEq)]
pub struct Variable {
    pub name: String,
    pub value_reference: u32,
    pub causality: Causality,
    /// FMI's type name: `Real` (2.0), `Float64` (3.0), `Integer`, `String`, `Clock`, ...
    pub type_name: &'static str,
    /// A scalar of double precision (`Real` in 2.0, `Float64` in 3.0): the only kind the rig's
    /// signals carry.
    pub is_f64: bool,
    /// Its start value, if it has one and it is a number.
    pub start: Option<f64>,
    pub unit: Option<String>,
    /// Its value may be set before initialization (a parameter, an input, or a start value the
    /// model declares `exact` or `approx`).
    pub settable: bool,
}

/// The Co-Simulation interface as the rig needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct CoSimulation {
    pub model_identifier: String,
    /// `canHandleVariableCommunicationStepSize`.
    pub variable_step: bool,
    /// FMI 3.0's `fixedInternalStepSize` (s).
    pub fixed_internal_step: Option<f64>,
    pub can_not_use_memory_management: bool,
}

/// The Model Exchange interface as the rig needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct ModelExchange {
    pub model_identifier: String,
    /// FMI 2.0's `canNotUseMemoryManagementFunctions` (FMI 3.0 has no such flag).
    pub can_not_use_memory_management: bool,
}

/// A continuous state of the model, by the names of the state and of its derivative, in the
/// order of the state vector (the order of the model structure's derivatives).
#[derive(Debug, Clone, PartialEq)]
pub struct ContinuousState {
    pub name: String,
    pub derivative: String,
}

/// An FMU's model description.
#[derive(Debug, Clone, PartialEq)]
pub struct Description {
    pub version: FmiVersion,
    pub model_name: String,
    /// `guid` (2.0) or `instantiationToken` (3.0).
    pub token: String,
    pub generation_tool: Option<String>,
    pub co_simulation: Option<CoSimulation>,
    pub model_exchange: Option<ModelExchange>,
    /// The default experiment's step size (s).
    pub default_step: Option<f64>,
    /// How many event indicators it declares (FMI 2.0's `numberOfEventIndicators`, FMI 3.0's
    /// `EventIndicator` elements).
    pub event_indicators: usize,
    /// Its continuous states, in the order of the state vector. An FMI 3.0 array state is one
    /// entry here for all its elements.
    pub states: Vec<ContinuousState>,
    pub variables: Vec<Variable>,
}

impl Description {
    /// Reads `modelDescription.xml` of an unzipped FMU (`fmu` names it in errors).
    pub fn read(fmu: &Path, unzipped: &Path) -> Result<Self, OpenError> {
        let xml = unzipped.join("modelDescription.xml");
        if !xml.is_file() {
            return Err(OpenError::NoModelDescription(fmu.to_owned()));
        }
        let bad = |detail: String| OpenError::BadModelDescription {
            fmu: fmu.to_owned(),
            detail,
        };
        let version =
            fmi_rs::model_description::peek_fmi_version(&xml).map_err(|e| bad(e.to_string()))?;
        match version.split('.').next() {
            Some("2") => fmi2::ModelDescription::from_path(&xml)
                .map(|md| from_fmi2(&md))
                .map_err(|e| bad(e.to_string())),
            Some("3") => fmi3::ModelDescription::from_path(&xml)
                .map(|md| from_fmi3(&md))
                .map_err(|e| bad(e.to_string())),
            _ => Err(OpenError::Version {
                fmu: fmu.to_owned(),
                version,
            }),
        }
    }

    /// The variable called `name`.
    pub fn variable(&self, name: &str) -> Option<&Variable> {
        self.variables.iter().find(|v| v.name == name)
    }

    /// The names of the variables of this causality, in the description's order.
    pub fn names_of(&self, causality: Causality) -> Vec<String> {
        self.variables
            .iter()
            .filter(|v| v.causality == causality && v.is_f64)
            .map(|v| v.name.clone())
            .collect()
    }
}

/// The names of the `i`th state and its derivative, or their place where the description does
/// not resolve them.
fn state_names(i: usize, state: Option<&String>, derivative: Option<&String>) -> ContinuousState {
    let name = state
        .cloned()
        .unwrap_or_else(|| format!("continuous state #{}", i + 1));
    let derivative = derivative
        .cloned()
        .unwrap_or_else(|| format!("der({name})"));
    ContinuousState { name, derivative }
}

fn number(s: &Option<String>) -> Option<f64> {
    s.as_deref().and_then(|s| s.trim().parse().ok())
}

fn from_fmi2(md: &fmi2::ModelDescription) -> Description {
    let variables = md
        .modelVariables
        .iter()
        .map(|v| {
            let causality = match v.causality {
                fmi2::Causality::Parameter => Causality::Parameter,
                fmi2::Causality::CalculatedParameter => Causality::CalculatedParameter,
                fmi2::Causality::Input => Causality::Input,
                fmi2::Causality::Output => Causality::Output,
                fmi2::Causality::Local => Causality::Local,
                fmi2::Causality::Independent => Causality::Independent,
            };
            let is_f64 = matches!(v.variableType, fmi2::VariableType::Real { .. });
            let declared_start = matches!(
                v.initial,
                Some(fmi2::Initial::Exact) | Some(fmi2::Initial::Approx)
            );
            Variable {
                name: v.name.clone(),
                value_reference: v.valueReference,
                causality,
                type_name: v.variableType.name(),
                is_f64,
                start: if is_f64 {
                    number(v.variableType.start())
                } else {
                    None
                },
                unit: md.get_unit(v).map(str::to_owned),
                settable: v.variability != fmi2::Variability::Constant
                    && (matches!(causality, Causality::Parameter | Causality::Input)
                        || declared_start),
            }
        })
        .collect();
    Description {
        version: FmiVersion::V2,
        model_name: md.modelName.clone(),
        token: md.guid.clone(),
        generation_tool: md.generationTool.clone(),
        co_simulation: md.coSimulation.as_ref().map(|cs| CoSimulation {
            model_identifier: cs.modelIdentifier.clone(),
            variable_step: cs.canHandleVariableCommunicationStepSize,
            fixed_internal_step: None,
            can_not_use_memory_management: cs.canNotUseMemoryManagementFunctions,
        }),
        model_exchange: md.modelExchange.as_ref().map(|me| ModelExchange {
            model_identifier: me.modelIdentifier.clone(),
            can_not_use_memory_management: me.canNotUseMemoryManagementFunctions,
        }),
        default_step: md
            .defaultExperiment
            .as_ref()
            .and_then(|e| number(&e.stepSize)),
        event_indicators: md.numberOfEventIndicators as usize,
        states: md
            .derivatives
            .iter()
            .enumerate()
            .map(|(i, unknown)| {
                // An index (1-based) into the variables: the derivative, whose `derivative`
                // attribute is the index of its state.
                let der = md.variable_by_index(unknown.index).ok();
                let state = der
                    .and_then(|v| v.variableType.derivative().ok())
                    .and_then(|index| md.variable_by_index(index).ok());
                state_names(i, state.map(|v| &v.name), der.map(|v| &v.name))
            })
            .collect(),
        variables,
    }
}

fn from_fmi3(md: &fmi3::ModelDescription) -> Description {
    let variables = md
        .modelVariables
        .iter()
        .map(|v| {
            let causality = match v.causality {
                fmi3::Causality::Parameter => Causality::Parameter,
                fmi3::Causality::CalculatedParameter => Causality::CalculatedParameter,
                fmi3::Causality::StructuralParameter => Causality::StructuralParameter,
                fmi3::Causality::Input => Causality::Input,
                fmi3::Causality::Output => Causality::Output,
                fmi3::Causality::Local => Causality::Local,
                fmi3::Causality::Independent => Causality::Independent,
            };
            // An array is not a scalar signal: the rig carries scalars only.
            let is_f64 = matches!(v.variableType, fmi3::VariableType::Float64 { .. })
                && v.dimensions.is_empty();
            let start = match &v.variableType {
                fmi3::VariableType::Float64 { start, .. } if is_f64 => number(start),
                _ => None,
            };
            let declared_start = matches!(
                v.initial,
                Some(fmi3::Initial::Exact) | Some(fmi3::Initial::Approx)
            );
            Variable {
                name: v.name.clone(),
                value_reference: v.valueReference,
                causality,
                type_name: v.variableType.name(),
                is_f64,
                start,
                unit: md.get_unit(v).map(str::to_owned),
                settable: v.variability != fmi3::Variability::Constant
                    && (matches!(causality, Causality::Parameter | Causality::Input)
                        || declared_start),
            }
        })
        .collect();
    Description {
        version: FmiVersion::V3,
        model_name: md.modelName.clone(),
        token: md.instantiationToken.clone(),
        generation_tool: md.generationTool.clone(),
        co_simulation: md.coSimulation.as_ref().map(|cs| CoSimulation {
            model_identifier: cs.modelIdentifier.clone(),
            variable_step: cs.canHandleVariableCommunicationStepSize,
            fixed_internal_step: number(&cs.fixedInternalStepSize),
            can_not_use_memory_management: false,
        }),
        model_exchange: md.modelExchange.as_ref().map(|me| ModelExchange {
            model_identifier: me.modelIdentifier.clone(),
            can_not_use_memory_management: false,
        }),
        default_step: md
            .defaultExperiment
            .as_ref()
            .and_then(|e| number(&e.stepSize)),
        event_indicators: md.eventIndicators.len(),
        states: md
            .derivatives
            .iter()
            .enumerate()
            .map(|(i, unknown)| {
                // The derivative by its value reference; its `derivative` attribute is its
                // state's.
                let der = md.variable_by_value_reference(unknown.valueReference).ok();
                let state = der
                    .and_then(|v| v.variableType.derivative())
                    .and_then(|vr| md.variable_by_value_reference(vr).ok());
                state_names(i, state.map(|v| &v.name), der.map(|v| &v.name))
            })
            .collect(),
        variables,
    }
}
