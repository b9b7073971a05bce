//! The model description (`modelDescription.xml`) of the quadrotor FMU, and the start values
//! the FMU's library reads from its resources, so that both say the same.

use std::fmt::Write as _;

use hil_plant::Params;

use crate::variables::{Kind, VARIABLES, VR_TIME, param};

/// FMI's `modelIdentifier`: the library in the archive is `binaries/<platform>/quadrotor.so`.
pub const MODEL_IDENTIFIER: &str = "quadrotor";
/// The FMI 2.0 `guid` the library checks at instantiation.
pub const GUID: &str = "{hil-quadrotor-fmu-1}";
/// The FMU's step (s): its model steps one fixed RK4 step, as the plant process does.
pub const DEFAULT_STEP_S: f64 = 0.001;
/// The file of start values in the archive's `resources/`: a line `VR VALUE` per parameter.
pub const START_VALUES: &str = "start_values.txt";

/// The start values of the parameters and the start pose, one `VR VALUE` line each.
pub fn start_values(p: &Params, start: [f64; 4]) -> String {
    let mut s = String::new();
    for v in VARIABLES {
        let value = match v.kind {
            Kind::Parameter => param(p, v.vr),
            Kind::Start => Some(start[(v.vr - 11) as usize]),
            _ => None,
        };
        if let Some(value) = value {
            let _ = writeln!(s, "{} {value:?}", v.vr);
        }
    }
    s
}

fn units() -> Vec<&'static str> {
    let mut units: Vec<&str> = VARIABLES.iter().map(|v| v.unit).collect();
    units.sort_unstable();
    units.dedup();
    units
}

/// A variable's causality, variability, `initial` and start value.
fn role(
    v: &crate::variables::Variable,
    p: &Params,
    start: [f64; 4],
) -> (
    &'static str,
    &'static str,
    Option<&'static str>,
    Option<f64>,
) {
    match v.kind {
        Kind::Parameter => ("parameter", "fixed", Some("exact"), param(p, v.vr)),
        Kind::Start => (
            "parameter",
            "fixed",
            Some("exact"),
            Some(start[(v.vr - 11) as usize]),
        ),
        Kind::Input => ("input", "continuous", None, Some(0.0)),
        Kind::Output => ("output", "continuous", None, None),
    }
}

const DESCRIPTION: &str = "The nonlinear quadrotor of Belkheiri et al., corrected (hil's plant): RK4 at a fixed step, rotor limits, motor lag";

/// The FMI 3.0 Co-Simulation model description, as [`fmi2`]'s.
pub fn fmi3(p: &Params, start: [f64; 4], step_s: f64, generation_tool: &str) -> String {
    let mut x = String::new();
    let _ = write!(
        x,
        r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="quadrotor" instantiationToken="{GUID}"
  description="{DESCRIPTION}"
  generationTool="{generation_tool}" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="false"
    fixedInternalStepSize="{step_s:?}" canGetAndSetFMUState="false" canSerializeFMUState="false"
    hasEventMode="false"/>
  <UnitDefinitions>
"#
    );
    for u in units() {
        let _ = writeln!(x, r#"    <Unit name="{u}"/>"#);
    }
    let _ = write!(
        x,
        r#"  </UnitDefinitions>
  <DefaultExperiment startTime="0" stepSize="{step_s:?}"/>
  <ModelVariables>
    <Float64 name="time" valueReference="{VR_TIME}" causality="independent" variability="continuous" unit="s" description="simulated time"/>
"#
    );
    let mut outputs = Vec::new();
    for v in &VARIABLES {
        let (causality, variability, initial, start_value) = role(v, p, start);
        if v.kind == Kind::Output {
            outputs.push(v.vr);
        }
        let _ = write!(
            x,
            r#"    <Float64 name="{}" valueReference="{}" description="{}" causality="{causality}" variability="{variability}" unit="{}""#,
            v.name, v.vr, v.description, v.unit
        );
        if let Some(initial) = initial {
            let _ = write!(x, r#" initial="{initial}""#);
        }
        if let Some(s) = start_value {
            let _ = write!(x, r#" start="{s:?}""#);
        }
        let _ = writeln!(x, "/>");
    }
    let _ = writeln!(x, "  </ModelVariables>\n  <ModelStructure>");
    for vr in &outputs {
        let _ = writeln!(x, r#"    <Output valueReference="{vr}"/>"#);
    }
    for vr in &outputs {
        let _ = writeln!(x, r#"    <InitialUnknown valueReference="{vr}"/>"#);
    }
    let _ = writeln!(x, "  </ModelStructure>\n</fmiModelDescription>");
    x
}

/// The FMI 2.0 Co-Simulation model description, its start values those of `p` and `start`
/// (x0, y0, z0, psi0); `generation_tool` names what wrote it.
pub fn fmi2(p: &Params, start: [f64; 4], step_s: f64, generation_tool: &str) -> String {
    let mut x = String::new();
    let _ = write!(
        x,
        r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="quadrotor" guid="{GUID}"
  description="{DESCRIPTION}"
  generationTool="{generation_tool}" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="{MODEL_IDENTIFIER}" canHandleVariableCommunicationStepSize="false"
    canNotUseMemoryManagementFunctions="true" canGetAndSetFMUstate="false" canSerializeFMUstate="false"/>
  <UnitDefinitions>
"#
    );
    for u in units() {
        let _ = writeln!(x, r#"    <Unit name="{u}"/>"#);
    }
    let _ = write!(
        x,
        r#"  </UnitDefinitions>
  <DefaultExperiment startTime="0" stepSize="{step_s:?}"/>
  <ModelVariables>
"#
    );
    let mut outputs = Vec::new();
    for (i, v) in VARIABLES.iter().enumerate() {
        let (causality, variability, initial, start_value) = role(v, p, start);
        if v.kind == Kind::Output {
            outputs.push(i + 1);
        }
        let _ = write!(
            x,
            r#"    <ScalarVariable name="{}" valueReference="{}" description="{}" causality="{causality}" variability="{variability}""#,
            v.name, v.vr, v.description
        );
        if let Some(initial) = initial {
            let _ = write!(x, r#" initial="{initial}""#);
        }
        let _ = write!(x, r#"><Real unit="{}""#, v.unit);
        if let Some(s) = start_value {
            let _ = write!(x, r#" start="{s:?}""#);
        }
        let _ = writeln!(x, "/></ScalarVariable>");
    }
    let _ = writeln!(x, "  </ModelVariables>\n  <ModelStructure>\n    <Outputs>");
    for i in &outputs {
        let _ = writeln!(x, r#"      <Unknown index="{i}"/>"#);
    }
    let _ = writeln!(x, "    </Outputs>\n    <InitialUnknowns>");
    for i in &outputs {
        let _ = writeln!(x, r#"      <Unknown index="{i}"/>"#);
    }
    let _ = writeln!(
        x,
        "    </InitialUnknowns>\n  </ModelStructure>\n</fmiModelDescription>"
    );
    x
}
