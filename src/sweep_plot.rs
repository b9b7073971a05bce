//! The heat map of a sweep: one panel per law, the first varied key across, the second up (one
//! row when there is one key), each cell coloured by the RMS position error on a logarithmic
//! scale shared by every panel (spanning the stable flights), a cross on each flight that is not
//! stable. With more than two
//! keys the map shows the flights at the first value of the others (the title says so).

use std::path::{Path, PathBuf};

use plotters::coord::ranged1d::SegmentValue;
use plotters::prelude::*;
use thiserror::Error;

use crate::sweep::RunResult;

#[derive(Debug, Error)]
pub enum HeatMapError {
    #[error("cannot plot {path}: the sweep has no flights")]
    Empty { path: PathBuf },
    #[error("cannot draw the heat map {path}: {message}")]
    Draw { path: PathBuf, message: String },
}

const PANEL_W: u32 = 560;
const PANEL_H: u32 = 440;
const BAR_W: u32 = 170;
const TITLE_H: u32 = 60;
const FONT: &str = "sans-serif";

/// The values a key takes in `runs`, in their order of first appearance.
fn values_of(runs: &[RunResult], key: &str) -> Vec<serde_json::Value> {
    let mut out: Vec<serde_json::Value> = Vec::new();
    for r in runs {
        if let Some(v) = r.values.get(key)
            && !out.contains(v)
        {
            out.push(v.clone());
        }
    }
    out
}

/// A value as an axis shows it: four significant digits.
fn label(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Number(n) => match n.as_f64() {
            Some(x) if x != 0.0 && x.fract() != 0.0 => {
                let s = format!("{x:.3e}");
                let back: f64 = s.parse().unwrap_or(x);
                format!("{back}")
            }
            _ => n.to_string(),
        },
        other => other.to_string(),
    }
}

/// Draws the heat map of `runs` (keys `keys`, in the order varied) into the PNG `out`.
pub fn plot_heat_map(
    runs: &[RunResult],
    keys: &[String],
    title: &str,
    out: &Path,
) -> Result<(), HeatMapError> {
    let draw_err = |message: String| HeatMapError::Draw {
        path: out.to_owned(),
        message,
    };
    if runs.is_empty() {
        return Err(HeatMapError::Empty {
            path: out.to_owned(),
        });
    }
    if !crate::plot::register_font() {
        return Err(draw_err(
            "the embedded DejaVu Sans font does not load".into(),
        ));
    }
    draw(runs, keys, title, out).map_err(draw_err)
}

fn draw(runs: &[RunResult], keys: &[String], title: &str, out: &Path) -> Result<(), String> {
    let mut laws: Vec<&str> = Vec::new();
    for r in runs {
        if !laws.contains(&r.law.as_str()) {
            laws.push(&r.law);
        }
    }
    let xk = keys.first();
    let yk = keys.get(1);
    let xs = xk.map_or_else(|| vec![serde_json::Value::Null], |k| values_of(runs, k));
    let ys = yk.map_or_else(|| vec![serde_json::Value::Null], |k| values_of(runs, k));
    // The other keys at their first value.
    let rest: Vec<(&String, serde_json::Value)> = keys
        .iter()
        .skip(2)
        .map(|k| (k, values_of(runs, k).into_iter().next().unwrap_or_default()))
        .collect();
    let cell = |law: &str, i: usize, j: usize| -> Option<&RunResult> {
        runs.iter().find(|r| {
            r.law == law
                && xk.is_none_or(|k| r.values.get(k) == Some(&xs[i]))
                && yk.is_none_or(|k| r.values.get(k) == Some(&ys[j]))
                && rest.iter().all(|(k, v)| r.values.get(*k) == Some(v))
        })
    };
    // The colours span the stable flights (a diverged one, crossed anyway, would squash them),
    // or every flight when none is stable.
    let positive = |v: &f64| v.is_finite() && *v > 0.0;
    let mut finite: Vec<f64> = runs
        .iter()
        .filter(|r| r.stable)
        .map(|r| r.rms_position_error_m)
        .filter(positive)
        .collect();
    if finite.is_empty() {
        finite = runs
            .iter()
            .map(|r| r.rms_position_error_m)
            .filter(positive)
            .collect();
    }
    let (lo, hi) = if finite.is_empty() {
        (1e-3, 1.0)
    } else {
        let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = finite.iter().copied().fold(0.0, f64::max);
        if hi / lo < 10.0 {
            (lo / 3.0, hi * 3.0)
        } else {
            (lo, hi)
        }
    };
    let (llo, lhi) = (lo.log10(), hi.log10());
    let color = |rms: f64| -> RGBColor {
        if !(rms.is_finite() && rms > 0.0) {
            return RGBColor(170, 170, 170);
        }
        let t = ((rms.log10() - llo) / (lhi - llo)).clamp(0.0, 1.0);
        ViridisRGB::get_color(t as f32)
    };

    let cols = laws.len().min(3) as u32;
    let rows = (laws.len() as u32).div_ceil(cols);
    let (w, h) = (cols * PANEL_W + BAR_W, rows * PANEL_H + TITLE_H);
    let root = BitMapBackend::new(out, (w, h)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut full_title = title.to_owned();
    if !rest.is_empty() {
        let at: Vec<String> = rest
            .iter()
            .map(|(k, v)| format!("{k} = {}", label(v)))
            .collect();
        full_title.push_str(&format!(" (at {})", at.join(", ")));
    }
    let (top, body) = root.split_vertically(TITLE_H);
    top.titled(&full_title, (FONT, 24))
        .map_err(|e| e.to_string())?;
    let (maps, bar) = body.split_horizontally(cols * PANEL_W);
    let panels = maps.split_evenly((rows as usize, cols as usize));
    let (nx, ny) = (xs.len(), ys.len());
    for (law, area) in laws.iter().zip(&panels) {
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{law}: RMS position error"), (FONT, 20))
            .margin(12)
            .x_label_area_size(if xk.is_some() { 55 } else { 10 })
            .y_label_area_size(if yk.is_some() { 70 } else { 10 })
            // A discrete range includes its end: 0..n−1 is n cells.
            .build_cartesian_2d(
                (0..nx as i32 - 1).into_segmented(),
                (0..ny as i32 - 1).into_segmented(),
            )
            .map_err(|e| e.to_string())?;
        let xl = |v: &SegmentValue<i32>| match v {
            SegmentValue::CenterOf(i) if (*i as usize) < nx && xk.is_some() => {
                label(&xs[*i as usize])
            }
            _ => String::new(),
        };
        let yl = |v: &SegmentValue<i32>| match v {
            SegmentValue::CenterOf(j) if (*j as usize) < ny && yk.is_some() => {
                label(&ys[*j as usize])
            }
            _ => String::new(),
        };
        chart
            .configure_mesh()
            .disable_mesh()
            .x_labels(nx.min(12))
            .y_labels(ny.min(12))
            .x_label_formatter(&xl)
            .y_label_formatter(&yl)
            .x_desc(xk.map_or("", |k| k.as_str()))
            .y_desc(yk.map_or("", |k| k.as_str()))
            .label_style((FONT, 14))
            .axis_desc_style((FONT, 16))
            .draw()
            .map_err(|e| e.to_string())?;
        for i in 0..nx {
            for j in 0..ny {
                let Some(r) = cell(law, i, j) else { continue };
                let c = color(r.rms_position_error_m);
                let (i, j) = (i as i32, j as i32);
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [
                            (SegmentValue::Exact(i), SegmentValue::Exact(j)),
                            (SegmentValue::Exact(i + 1), SegmentValue::Exact(j + 1)),
                        ],
                        c.filled(),
                    )))
                    .map_err(|e| e.to_string())?;
                if !r.stable {
                    chart
                        .draw_series(std::iter::once(Cross::new(
                            (SegmentValue::CenterOf(i), SegmentValue::CenterOf(j)),
                            10,
                            ShapeStyle::from(&RED).stroke_width(3),
                        )))
                        .map_err(|e| e.to_string())?;
                }
            }
        }
    }
    // The colour bar: RMS error, logarithmic; and the cross.
    let mut chart = ChartBuilder::on(&bar)
        .margin_top(40)
        .margin_bottom(60)
        .margin_right(10)
        .margin_left(20)
        .caption("RMS (m)", (FONT, 16))
        .y_label_area_size(0)
        .right_y_label_area_size(75)
        // log10 of the RMS error, labelled as the error.
        .build_cartesian_2d(0f64..1f64, llo..lhi)
        .map_err(|e| e.to_string())?;
    let steps = 100;
    chart
        .draw_series((0..steps).map(|k| {
            let a = llo + (lhi - llo) * k as f64 / steps as f64;
            let b = llo + (lhi - llo) * (k + 1) as f64 / steps as f64;
            let mid = 10f64.powf(0.5 * (a + b));
            Rectangle::new([(0.0, a), (1.0, b)], color(mid).filled())
        }))
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_labels(6)
        .y_label_formatter(&|v| format!("{:.2e}", 10f64.powf(*v)))
        .label_style((FONT, 13))
        .draw()
        .map_err(|e| e.to_string())?;
    bar.draw(&Cross::new(
        (30, (rows * PANEL_H) as i32 - 30),
        8,
        ShapeStyle::from(&RED).stroke_width(3),
    ))
    .map_err(|e| e.to_string())?;
    bar.draw(&Text::new(
        "not stable",
        (45, (rows * PANEL_H) as i32 - 38),
        (FONT, 15),
    ))
    .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())?;
    Ok(())
}
