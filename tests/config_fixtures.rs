//! The configuration files shipped with the project parse, and mean what they say.

use std::path::Path;

use hil::config::Config;

#[test]
fn the_example_config_lists_every_default() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/example.toml");
    let c = Config::load(Some(&path)).unwrap();
    assert_eq!(c.params, Config::default().params);
    assert_eq!(c.disturbance, Config::default().disturbance);
    // Written out, the dlqr sub-blocks and the fl gains are the defaults too.
    let design = |cfg: &Config, law| {
        hil_controller::gains::GainsReport::new(
            law,
            &cfg.params,
            &hil_controller::Design::new(law, &cfg.params, &cfg.controller).unwrap(),
        )
        .unwrap()
    };
    for law in hil_controller::LawKind::ALL {
        let (a, b) = (design(&c, law), design(&Config::default(), law));
        assert_eq!(a.k, b.k, "{law}");
        assert_eq!(a.attitude_gains, b.attitude_gains, "{law}");
        assert_eq!(a.position_gains, b.position_gains, "{law}");
    }
}

#[test]
fn every_configuration_file_shipped_parses() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("configs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            Config::load(Some(&path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            n += 1;
        }
    }
    assert!(n >= 2, "{n} files");
    let noisy = Config::load(Some(&dir.join("sensor-noise.toml"))).unwrap();
    assert!(noisy.disturbance.measurement_errors());
}
