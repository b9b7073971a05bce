//! ns per call of each law's controller step (reference sample, law, inverse mixer, limits).

use criterion::{Criterion, criterion_group, criterion_main};
use hil_controller::{ControllerConfig, LawKind, PaperController, Reference};
use hil_plant::Params;
use std::hint::black_box;

fn law_steps(c: &mut Criterion) {
    let params = Params::default();
    // A state a little off the reference, mid-flight, so that every term is live.
    let mut x = [0.0; 12];
    for (i, v) in x.iter_mut().enumerate() {
        *v = 0.01 * (i as f64 + 1.0);
    }
    let omega = [params.hover_rotor_speed(); 4];
    for kind in LawKind::ALL {
        let mut ctl = PaperController::new(
            kind,
            &params,
            &ControllerConfig::default(),
            Reference::paper(),
        )
        .unwrap();
        c.bench_function(&format!("controller_step_{kind}"), |b| {
            b.iter(|| black_box(ctl.step(black_box(5.0), black_box(&x), black_box(&omega))))
        });
    }
    let r = Reference::paper();
    c.bench_function("reference_sample_paper", |b| {
        b.iter(|| black_box(r.sample(black_box(5.0))))
    });
}

criterion_group!(benches, law_steps);
criterion_main!(benches);
