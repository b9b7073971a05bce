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
