//! FMUs the rig must refuse before a step, each with a message that names what is wrong. The
//! archives are made here: a model description of our own and, where the test needs one past
//! the library check, a "library" that is not one.

use std::io::Write;
use std::path::{Path, PathBuf};

use hil_fmu::{FmuModel, FmuOptions, Interface, OpenError};

const FMI2: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Cart" guid="{0}" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Cart" canHandleVariableCommunicationStepSize="VARSTEP"/>
  <DefaultExperiment stepSize="0.01"/>
  <ModelVariables>
    <ScalarVariable name="mass" valueReference="0" causality="parameter" variability="fixed"><Real start="1"/></ScalarVariable>
    <ScalarVariable name="gear" valueReference="1" causality="parameter" variability="fixed"><Integer start="3"/></ScalarVariable>
    <ScalarVariable name="force" valueReference="2" causality="input"><Real start="0"/></ScalarVariable>
    <ScalarVariable name="x" valueReference="3" causality="output"><Real/></ScalarVariable>
    <ScalarVariable name="label" valueReference="4" causality="output"><String/></ScalarVariable>
    <ScalarVariable name="v" valueReference="5" causality="local"><Real/></ScalarVariable>
  </ModelVariables>
  <ModelStructure><Outputs><Unknown index="4"/><Unknown index="5"/></Outputs></ModelStructure>
</fmiModelDescription>"#;

const FMI3: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Cart" instantiationToken="{0}">
  <CoSimulation modelIdentifier="Cart" canHandleVariableCommunicationStepSize="true" fixedInternalStepSize="0.01"/>
  <ModelVariables>
    <Float64 name="force" valueReference="1" causality="input" start="0"/>
    <Float64 name="x" valueReference="2" causality="output"/>
  </ModelVariables>
  <ModelStructure><Output valueReference="2"/></ModelStructure>
</fmiModelDescription>"#;

fn archive(dir: &Path, name: &str, files: &[(&str, &[u8])]) -> PathBuf {
    let path = dir.join(name);
    let mut zip = zip::ZipWriter::new(std::fs::File::create(&path).unwrap());
    for (file, bytes) in files {
        zip.start_file(*file, zip::write::SimpleFileOptions::default())
            .unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap();
    path
}

/// A CS FMU of FMI 2.0 whose library is garbage: everything before loading it can be checked.
fn cart2(dir: &Path, variable_step: bool) -> PathBuf {
    let md = FMI2.replace("VARSTEP", if variable_step { "true" } else { "false" });
    archive(
        dir,
        "cart2.fmu",
        &[
            ("modelDescription.xml", md.as_bytes()),
            ("binaries/linux64/Cart.so", b"not a shared object"),
        ],
    )
}

fn open(path: &Path, o: &FmuOptions) -> String {
    match FmuModel::open(path, o) {
        Ok(_) => panic!("{} was opened", path.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn a_file_that_is_not_a_zip_is_refused_as_not_an_fmu() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.fmu");
    std::fs::write(&path, b"#!/bin/sh\necho hello\n").unwrap();
    let e = FmuModel::open(&path, &FmuOptions::new(0.001)).unwrap_err();
    assert!(matches!(e, OpenError::NotAZip { .. }), "{e}");
    assert!(e.to_string().contains("model.fmu: not an FMU"), "{e}");
}

#[test]
fn a_missing_file_is_refused_with_its_path() {
    let e = open(Path::new("/nonexistent/plant.fmu"), &FmuOptions::new(0.001));
    assert!(e.starts_with("/nonexistent/plant.fmu: "), "{e}");
}

#[test]
fn an_archive_without_a_model_description_is_not_an_fmu() {
    let dir = tempfile::tempdir().unwrap();
    let path = archive(dir.path(), "empty.fmu", &[("readme.txt", b"hello")]);
    let e = open(&path, &FmuOptions::new(0.001));
    assert!(e.contains("no modelDescription.xml"), "{e}");
}

#[test]
fn fmi_1_is_refused_with_the_versions_that_are_supported() {
    let dir = tempfile::tempdir().unwrap();
    let md = br#"<?xml version="1.0"?><fmiModelDescription fmiVersion="1.0" modelName="Old" guid="{1}"/>"#;
    let path = archive(dir.path(), "old.fmu", &[("modelDescription.xml", md)]);
    let e = open(&path, &FmuOptions::new(0.001));
    assert!(e.contains("FMI version `1.0` is not supported"), "{e}");
}

#[test]
fn model_exchange_is_refused_where_the_fmu_has_none_and_so_is_an_fmu_with_no_interface() {
    let dir = tempfile::tempdir().unwrap();
    let cs = r#"<CoSimulation modelIdentifier="Cart" canHandleVariableCommunicationStepSize="VARSTEP"/>"#;
    // Model Exchange only: stepped by it by default, so refused only at its missing library.
    let md = FMI2.replace(cs, r#"<ModelExchange modelIdentifier="Cart"/>"#);
    let path = archive(
        dir.path(),
        "me.fmu",
        &[("modelDescription.xml", md.as_bytes())],
    );
    let e = open(&path, &FmuOptions::new(0.001));
    assert!(
        e.contains("no binary for this platform (linux64): binaries/linux64/Cart.so"),
        "{e}"
    );
    // Co-Simulation only, asked for Model Exchange.
    let path = cart2(dir.path(), true);
    let mut o = FmuOptions::new(0.001);
    o.interface = Interface::ModelExchange;
    let e = open(&path, &o);
    assert!(
        e.contains("the FMU has no Model Exchange interface (it has Co-Simulation only"),
        "{e}"
    );
    // Neither.
    let md = FMI2.replace(cs, "");
    let path = archive(
        dir.path(),
        "none.fmu",
        &[("modelDescription.xml", md.as_bytes())],
    );
    let e = FmuModel::open(&path, &FmuOptions::new(0.001)).unwrap_err();
    assert!(matches!(e, OpenError::NoInterface(_)), "{e}");
    assert!(
        e.to_string()
            .contains("has neither a Co-Simulation nor a Model Exchange interface"),
        "{e}"
    );
}

#[test]
fn an_fmu_without_a_binary_for_this_platform_names_the_one_it_looked_for() {
    let dir = tempfile::tempdir().unwrap();
    let md = FMI2.replace("VARSTEP", "true");
    let path = archive(
        dir.path(),
        "win.fmu",
        &[
            ("modelDescription.xml", md.as_bytes()),
            ("binaries/win64/Cart.dll", b"MZ"),
        ],
    );
    let e = open(&path, &FmuOptions::new(0.001));
    assert!(
        e.contains("no binary for this platform (linux64): binaries/linux64/Cart.so"),
        "{e}"
    );
}

#[test]
fn unknown_and_unsuitable_variables_are_refused_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let path = cart2(dir.path(), true);
    let with = |f: &dyn Fn(&mut FmuOptions)| {
        let mut o = FmuOptions::new(0.001);
        f(&mut o);
        open(&path, &o)
    };
    let e = with(&|o| o.params.push(("masss".into(), 2.0)));
    assert!(
        e.contains("--param `masss`: no such variable (it has: mass)"),
        "{e}"
    );
    let e = with(&|o| o.params.push(("gear".into(), 2.0)));
    assert!(e.contains("--param `gear` is of type Integer"), "{e}");
    let e = with(&|o| o.params.push(("x".into(), 2.0)));
    assert!(
        e.contains("--param `x` cannot be set (its causality is output"),
        "{e}"
    );
    let e = with(&|o| o.outputs = Some(vec!["label".into()]));
    assert!(e.contains("--outputs `label` is of type String"), "{e}");
    let e = with(&|o| o.outputs = Some(vec!["y".into()]));
    assert!(e.contains("--outputs `y`: no such variable"), "{e}");
    let e = with(&|o| o.inputs = Some(vec!["x".into()]));
    assert!(
        e.contains("--inputs `x` has causality output, not input"),
        "{e}"
    );
}

#[test]
fn a_library_that_cannot_be_loaded_is_named_with_the_loaders_reason() {
    let dir = tempfile::tempdir().unwrap();
    let path = cart2(dir.path(), true);
    // A local may be read as an output: the choice passes, the library does not.
    let mut o = FmuOptions::new(0.001);
    o.outputs = Some(vec!["x".into(), "v".into()]);
    let e = open(&path, &o);
    assert!(
        e.contains("its library binaries/linux64/Cart.so could not be loaded"),
        "{e}"
    );
}

#[test]
fn a_fixed_step_fmu_is_refused_at_another_step_and_told_the_rate_to_give() {
    let dir = tempfile::tempdir().unwrap();
    let path = cart2(dir.path(), false);
    let e = open(&path, &FmuOptions::new(0.001));
    assert!(e.contains("cannot change its communication step"), "{e}");
    assert!(e.contains("give --plant-rate 100"), "{e}");
    // At its own step it passes the check (and fails at the garbage library).
    assert!(open(&path, &FmuOptions::new(0.01)).contains("could not be loaded"));
}

#[test]
fn an_internal_step_coarser_than_the_plants_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = archive(
        dir.path(),
        "cart3.fmu",
        &[
            ("modelDescription.xml", FMI3.as_bytes()),
            ("binaries/x86_64-linux/Cart.so", b"garbage"),
        ],
    );
    let e = open(&path, &FmuOptions::new(0.001));
    assert!(
        e.contains("fixed internal step 0.01 s is coarser than the plant's step 0.001 s"),
        "{e}"
    );
    assert!(open(&path, &FmuOptions::new(0.01)).contains("could not be loaded"));
}

#[test]
fn a_preload_that_is_not_a_library_is_refused_by_path() {
    let mut o = FmuOptions::new(0.001);
    o.preload.push("/nonexistent/libpython9.so".into());
    let e = open(Path::new("/nonexistent/plant.fmu"), &o);
    assert!(
        e.starts_with("--fmu-preload /nonexistent/libpython9.so: "),
        "{e}"
    );
}
