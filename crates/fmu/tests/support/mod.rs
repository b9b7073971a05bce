//! The pendulum FMUs of the tests, built here: the C of `pendulum_fmi2.c` / `pendulum_fmi3.c`
//! (over `pendulum.h`, against the standard headers in `include/`) compiled with the system
//! `cc`, zipped with a model description of the test's choosing (its interfaces, its event
//! indicators, with or without continuous states).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fmi {
    V2,
    V3,
}

/// What the pendulum's model description declares.
#[derive(Debug, Clone, Copy)]
pub struct Pendulum {
    pub fmi: Fmi,
    pub model_exchange: bool,
    pub co_simulation: bool,
    pub event_indicators: usize,
    /// Its continuous states theta and omega; without (the library built with `NX=0`), its
    /// one output is y = m u + time.
    pub states: bool,
}

pub const GUID: &str = "{8c4e810f-3df3-4a00-8276-176fa3c9f000}";

impl Pendulum {
    /// Model Exchange only, two states, no event indicators.
    pub fn me(fmi: Fmi) -> Self {
        Self {
            fmi,
            model_exchange: true,
            co_simulation: false,
            event_indicators: 0,
            states: true,
        }
    }

    /// The FMU in `dir`, as `name`.
    pub fn build(&self, dir: &Path, name: &str) -> PathBuf {
        let library = std::fs::read(library(self.fmi, self.states)).unwrap();
        let binary = match self.fmi {
            Fmi::V2 => "binaries/linux64/Pendulum.so",
            Fmi::V3 => "binaries/x86_64-linux/Pendulum.so",
        };
        let md = match self.fmi {
            Fmi::V2 => self.description2(),
            Fmi::V3 => self.description3(),
        };
        let path = dir.join(name);
        let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
        for (file, bytes) in [("modelDescription.xml", md.as_bytes()), (binary, &library)] {
            zip.start_file(file, zip::write::SimpleFileOptions::default())
                .unwrap();
            zip.write_all(bytes).unwrap();
        }
        zip.finish().unwrap();
        path
    }

    fn description2(&self) -> String {
        let mut s = format!(
            r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Pendulum" guid="{GUID}" numberOfEventIndicators="{}">
"#,
            self.event_indicators
        );
        if self.model_exchange {
            s += r#"  <ModelExchange modelIdentifier="Pendulum" canNotUseMemoryManagementFunctions="true"/>
"#;
        }
        if self.co_simulation {
            s += r#"  <CoSimulation modelIdentifier="Pendulum" canHandleVariableCommunicationStepSize="true" canNotUseMemoryManagementFunctions="true"/>
"#;
        }
        let real = |name: &str, vr: u32, rest: &str, real: &str| {
            format!(
                "    <ScalarVariable name=\"{name}\" valueReference=\"{vr}\" {rest}><Real {real}/></ScalarVariable>\n"
            )
        };
        let param = |name: &str, vr: u32, start: &str| {
            real(
                name,
                vr,
                r#"causality="parameter" variability="fixed""#,
                &format!("start=\"{start}\""),
            )
        };
        s += "  <ModelVariables>\n";
        // Their indices (1-based), which the model structure refers to, in the comments.
        s += &param("m", 0, "1"); // 1
        s += &param("l", 1, "1"); // 2
        s += &param("g", 2, "9.81"); // 3
        s += &param("b", 3, "0.1"); // 4
        s += &real("u", 4, r#"causality="input""#, r#"start="0""#); // 5
        if self.states {
            let state = r#"causality="output" initial="exact""#;
            s += &real("theta", 5, state, r#"start="0.5""#); // 6
            s += &real("omega", 6, state, r#"start="0""#); // 7
            s += &real("der(theta)", 7, r#"causality="local""#, r#"derivative="6""#); // 8
            s += &real("der(omega)", 8, r#"causality="local""#, r#"derivative="7""#); // 9
            s += &param("nan_at", 9, "1e300"); // 10
            s += &param("kick_at", 10, "1e300"); // 11
        }
        let y = if self.states { 12 } else { 6 };
        s += &real("y", 11, r#"causality="output""#, "");
        s += "  </ModelVariables>\n  <ModelStructure>\n    <Outputs>\n";
        if self.states {
            s += "      <Unknown index=\"6\"/>\n      <Unknown index=\"7\"/>\n";
        }
        s += &format!("      <Unknown index=\"{y}\"/>\n    </Outputs>\n");
        if self.states {
            s += "    <Derivatives>\n      <Unknown index=\"8\"/>\n      <Unknown index=\"9\"/>\n    </Derivatives>\n";
        }
        s += "  </ModelStructure>\n</fmiModelDescription>\n";
        s
    }

    fn description3(&self) -> String {
        let mut s = format!(
            r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Pendulum" instantiationToken="{GUID}">
"#
        );
        if self.model_exchange {
            s += "  <ModelExchange modelIdentifier=\"Pendulum\" needsCompletedIntegratorStep=\"true\"/>\n";
        }
        if self.co_simulation {
            s += "  <CoSimulation modelIdentifier=\"Pendulum\" canHandleVariableCommunicationStepSize=\"true\"/>\n";
        }
        let float = |name: &str, vr: u32, rest: &str| {
            format!("    <Float64 name=\"{name}\" valueReference=\"{vr}\" {rest}/>\n")
        };
        let param = |name: &str, vr: u32, start: &str| {
            float(
                name,
                vr,
                &format!(r#"causality="parameter" variability="fixed" start="{start}""#),
            )
        };
        s += "  <ModelVariables>\n";
        s += &float(
            "time",
            12,
            r#"causality="independent" variability="continuous""#,
        );
        s += &param("m", 0, "1");
        s += &param("l", 1, "1");
        s += &param("g", 2, "9.81");
        s += &param("b", 3, "0.1");
        s += &float("u", 4, r#"causality="input" start="0""#);
        if self.states {
            s += &float(
                "theta",
                5,
                r#"causality="output" initial="exact" start="0.5""#,
            );
            s += &float(
                "omega",
                6,
                r#"causality="output" initial="exact" start="0""#,
            );
            s += &float("der(theta)", 7, r#"causality="local" derivative="5""#);
            s += &float("der(omega)", 8, r#"causality="local" derivative="6""#);
            s += &param("nan_at", 9, "1e300");
            s += &param("kick_at", 10, "1e300");
        }
        s += &float("y", 11, r#"causality="output""#);
        s += "  </ModelVariables>\n  <ModelStructure>\n";
        if self.states {
            s += "    <Output valueReference=\"5\"/>\n    <Output valueReference=\"6\"/>\n";
        }
        s += "    <Output valueReference=\"11\"/>\n";
        if self.states {
            s += "    <ContinuousStateDerivative valueReference=\"7\"/>\n";
            s += "    <ContinuousStateDerivative valueReference=\"8\"/>\n";
        }
        for _ in 0..self.event_indicators {
            // theta: its zero crossing at the bottom (the rig does not look for it).
            s += "    <EventIndicator valueReference=\"5\"/>\n";
        }
        s += "  </ModelStructure>\n</fmiModelDescription>\n";
        s
    }
}

/// The pendulum's library of `fmi`, with or without states, compiled once per test process.
fn library(fmi: Fmi, states: bool) -> &'static Path {
    static BUILT: [OnceLock<PathBuf>; 4] = [const { OnceLock::new() }; 4];
    let slot = match (fmi, states) {
        (Fmi::V2, true) => 0,
        (Fmi::V2, false) => 1,
        (Fmi::V3, true) => 2,
        (Fmi::V3, false) => 3,
    };
    BUILT[slot].get_or_init(|| {
        let support = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/support");
        let source = support.join(match fmi {
            Fmi::V2 => "pendulum_fmi2.c",
            Fmi::V3 => "pendulum_fmi3.c",
        });
        let out_dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("hil-fmu-me");
        std::fs::create_dir_all(&out_dir).unwrap();
        let name = format!(
            "pendulum-fmi{}-nx{}",
            if fmi == Fmi::V2 { 2 } else { 3 },
            if states { 2 } else { 0 }
        );
        // Built beside its final name and renamed: a test process never loads a half-written one.
        let partial = out_dir.join(format!("{name}.{}.so.partial", std::process::id()));
        let built = out_dir.join(format!("{name}.so"));
        let o = Command::new("cc")
            .args(["-shared", "-fPIC", "-O2", "-ffp-contract=off", "-Wall"])
            .arg(format!("-DNX={}", if states { 2 } else { 0 }))
            .arg("-I")
            .arg(support.join("include"))
            .arg(&source)
            .arg("-lm")
            .arg("-o")
            .arg(&partial)
            .output()
            .expect("cc (the system C compiler) runs");
        assert!(
            o.status.success(),
            "cc {}: {}",
            source.display(),
            String::from_utf8_lossy(&o.stderr)
        );
        std::fs::rename(&partial, &built).unwrap();
        built
    })
}
