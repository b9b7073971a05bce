//! ns per call of the plant step (RK4 of the full model) and of the mixer.

use criterion::{Criterion, criterion_group, criterion_main};
use hil_plant::{Mixer, Params, Plant, PlantOptions};
use std::hint::black_box;

fn plant_step(c: &mut Criterion) {
    let params = Params::default();
    let mut plant = Plant::new(params, PlantOptions::default()).unwrap();
    let h = params.hover_rotor_speed();
    plant
        .set_rotor_command([h + 1.0, h - 1.0, h + 0.5, h - 0.5])
        .unwrap();
    c.bench_function("plant_step_rk4", |b| {
        b.iter(|| {
            plant.step();
            black_box(plant.state());
        })
    });
    let mixer = Mixer::new(&params);
    let u = [params.m * params.g, 0.01, -0.02, 0.001];
    c.bench_function("mixer_inverse_clamped", |b| {
        b.iter(|| black_box(mixer.rotor_speeds(black_box(&u), params.omega_max)))
    });
    let w = [h * h; 4];
    c.bench_function("mixer_forward", |b| {
        b.iter(|| black_box(mixer.forward_squared(black_box(&w))))
    });
}

criterion_group!(benches, plant_step);
criterion_main!(benches);
