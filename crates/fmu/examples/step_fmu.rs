//! Steps an FMU open loop at a fixed step, its inputs held at their start values, and prints
//! its outputs as CSV: `cargo run -p hil-fmu --example step_fmu -- MODEL.fmu [STEPS] [STEP_S]
//! [PRELOAD.so]`.

use hil_fmu::{FmuModel, FmuOptions};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let path = args
        .next()
        .ok_or("usage: step_fmu MODEL.fmu [STEPS] [STEP_S] [PRELOAD.so]")?;
    let steps: u64 = args.next().map_or(Ok(1000), |s| s.parse())?;
    let step_s: f64 = args.next().map_or(Ok(0.001), |s| s.parse())?;
    let mut o = FmuOptions::new(step_s);
    o.preload.extend(args.next().map(Into::into));
    let mut model = FmuModel::open(path.as_ref(), &o)?;
    let u = model.input_starts();
    let mut y = vec![0.0; model.outputs().len()];
    let names: Vec<&str> = model.outputs().iter().map(|s| s.name.as_str()).collect();
    println!("t,{}", names.join(","));
    let started = std::time::Instant::now();
    for _ in 0..steps {
        model.step(&u, &mut y)?;
    }
    let per_step = started.elapsed().as_secs_f64() / steps.max(1) as f64;
    let row: Vec<String> = y.iter().map(|v| v.to_string()).collect();
    println!("{},{}", model.time(), row.join(","));
    eprintln!("{steps} steps, {:.2} µs per step", per_step * 1e6);
    Ok(())
}
