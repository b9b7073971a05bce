//! The figure of one flight run, drawn from its run log into a single PNG: a 3 × 2 grid of
//! position x, y, z with their references (dashed, lighter); attitude φ, θ, ψ in degrees, with
//! ψ_ref; the path on the x–y and on the x–z plane, flown and reference, to equal scale, with
//! start and end marked; the rotor speeds w1..w4; and the position error ‖p − p_ref‖ in mm on a
//! logarithmic axis, its RMS and maximum in the legend.

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::coord::ranged1d::{AsRangedCoord, BoldPoints, Ranged, ValueFormatter};
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::FontStyle;
use thiserror::Error;

use hil_record::runlog::RunRow;

#[derive(Debug, Error)]
pub enum PlotError {
    /// `rows` was empty: there is nothing to scale the axes to.
    #[error("cannot plot {path}: the run has no rows")]
    Empty { path: PathBuf },
    /// Drawing or writing the PNG failed; `message` is plotters' (or the encoder's) reason.
    #[error("cannot draw the plot {path}: {message}")]
    Draw { path: PathBuf, message: String },
}

const WIDTH: u32 = 1600;
const HEIGHT: u32 = 1500;
/// Points per drawn line at most; beyond this the line is decimated (min/max per bucket, so
/// spikes survive).
const MAX_POINTS: usize = 4000;
const X_LABELS: usize = 8;
const Y_LABELS: usize = 8;
const FONT: &str = "sans-serif";
const TITLE_PX: u32 = 30;
const CAPTION_PX: u32 = 22;
const AXIS_DESC_PX: u32 = 19;
const LABEL_PX: u32 = 16;
const LEGEND_PX: u32 = 16;
const MARKER_PX: i32 = 5;
/// `configure_series_labels` defaults, needed to predict where the legend box lands.
const LEGEND_MARGIN: f64 = 10.0;
const LEGEND_SAMPLE: u32 = 30;
const LEGEND_OFFSET: f64 = 5.0;

// Tableau-10: distinct, colour-blind tolerable, the usual look of a paper figure.
const BLUE: RGBColor = RGBColor(31, 119, 180);
const ORANGE: RGBColor = RGBColor(255, 127, 14);
const GREEN: RGBColor = RGBColor(44, 160, 44);
const RED: RGBColor = RGBColor(214, 39, 40);
const GREY: RGBColor = RGBColor(90, 90, 90);

/// Draws the figure of `rows` with `title` on top into the PNG `out` (the image format follows
/// the extension). A failed drawing leaves `out` untouched.
pub fn plot_run(rows: &[RunRow], title: &str, out: &Path) -> Result<(), PlotError> {
    let draw_err = |message: String| PlotError::Draw {
        path: out.to_owned(),
        message,
    };
    if rows.is_empty() {
        return Err(PlotError::Empty {
            path: out.to_owned(),
        });
    }
    if !register_font() {
        return Err(draw_err(
            "the embedded DejaVu Sans font does not load".into(),
        ));
    }
    let panels = panels(rows);
    draw_figure(&panels, title, out).map_err(draw_err)
}

/// Registers DejaVu Sans as "sans-serif" once per process: without fontconfig (the `ttf`
/// feature) the `ab_glyph` text path knows only fonts registered by hand.
pub(crate) fn register_font() -> bool {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
    })
}

/// One drawn line: its samples split into finite runs, so a NaN or infinity leaves a gap
/// instead of a stroke to nowhere.
struct Line {
    label: String,
    color: RGBColor,
    stroke: Stroke,
    segments: Vec<Vec<(f64, f64)>>,
}

impl Line {
    fn new(
        label: &str,
        color: RGBColor,
        stroke: Stroke,
        rows: &[RunRow],
        point: impl Fn(&RunRow) -> (f64, f64),
    ) -> Self {
        let points: Vec<(f64, f64)> = rows.iter().map(point).collect();
        Line {
            label: label.to_owned(),
            color,
            stroke,
            segments: segments(&decimate(&points)),
        }
    }

    fn marker(label: &str, color: RGBColor, filled: bool, at: Option<(f64, f64)>) -> Self {
        let segments = at.map(|p| vec![p]).into_iter().collect();
        let stroke = Stroke::Marker { filled };
        Line {
            label: label.to_owned(),
            color,
            stroke,
            segments,
        }
    }

    fn points(&self) -> impl Iterator<Item = &(f64, f64)> {
        self.segments.iter().flatten()
    }
}

#[derive(Clone, Copy)]
enum Stroke {
    Solid,
    Dashed,
    /// A circle at each point: the path's start and end.
    Marker {
        filled: bool,
    },
}

/// `ShapeStyle::filled` only when asked, so markers can be hollow.
trait FilledIf {
    fn filled_if(self, filled: bool) -> Self;
}

impl FilledIf for ShapeStyle {
    fn filled_if(self, filled: bool) -> Self {
        if filled { self.filled() } else { self }
    }
}

#[derive(Clone, Copy, PartialEq)]
enum YAxis {
    Linear,
    /// Values ≤ 0 sit on the bottom edge.
    Log,
}

struct Panel {
    caption: &'static str,
    x_desc: &'static str,
    y_desc: &'static str,
    lines: Vec<Line>,
    x: Range<f64>,
    y: Range<f64>,
    y_axis: YAxis,
    /// Same metres per pixel on both axes, so the path's shape is not distorted.
    equal_aspect: bool,
}

fn panels(rows: &[RunRow]) -> Vec<Panel> {
    let t_range = padded_range(rows.iter().map(|r| r.t), 0.0, 1.0);
    let time = |lines: Vec<Line>, caption, y_desc, min_span| {
        let y = padded_range(
            lines.iter().flat_map(|l| l.points().map(|p| p.1)),
            0.05,
            min_span,
        );
        Panel {
            caption,
            x_desc: "t (s)",
            y_desc,
            lines,
            x: t_range.clone(),
            y,
            y_axis: YAxis::Linear,
            equal_aspect: false,
        }
    };
    let path = |caption, y_desc, j: usize| {
        let flown = |r: &RunRow| (r.state[0], r.state[j]);
        // The reference on top, so its dashes still show where the flight tracks it closely.
        let mut lines = vec![
            Line::new("flown", BLUE, Stroke::Solid, rows, flown),
            Line::new("reference", GREY, Stroke::Dashed, rows, |r| {
                (r.reference[0], r.reference[j])
            }),
        ];
        let start = rows.iter().map(flown).find(|p| is_finite(*p));
        let end = rows.iter().rev().map(flown).find(|p| is_finite(*p));
        lines.push(Line::marker("start", BLUE, false, start));
        lines.push(Line::marker("end", BLUE, true, end));
        let x = padded_range(
            lines.iter().flat_map(|l| l.points().map(|p| p.0)),
            0.05,
            0.1,
        );
        let y = padded_range(
            lines.iter().flat_map(|l| l.points().map(|p| p.1)),
            0.05,
            0.1,
        );
        Panel {
            caption,
            x_desc: "x (m)",
            y_desc,
            lines,
            x,
            y,
            y_axis: YAxis::Linear,
            equal_aspect: true,
        }
    };

    let colors = [BLUE, ORANGE, GREEN, RED];
    let mut position = Vec::new();
    for (i, name) in ["x", "y", "z"].into_iter().enumerate() {
        position.push(Line::new(name, colors[i], Stroke::Solid, rows, |r| {
            (r.t, r.state[i])
        }));
        let label = format!("{name}_ref");
        position.push(Line::new(
            &label,
            lighter(colors[i]),
            Stroke::Dashed,
            rows,
            |r| (r.t, r.reference[i]),
        ));
    }
    let mut attitude = Vec::new();
    for (i, name) in ["φ", "θ", "ψ"].into_iter().enumerate() {
        attitude.push(Line::new(name, colors[i], Stroke::Solid, rows, |r| {
            (r.t, r.state[6 + i].to_degrees())
        }));
    }
    attitude.push(Line::new(
        "ψ_ref",
        lighter(GREEN),
        Stroke::Dashed,
        rows,
        |r| (r.t, r.reference[3].to_degrees()),
    ));
    let rotors = (0..4)
        .map(|i| {
            Line::new(
                &format!("w{}", i + 1),
                colors[i],
                Stroke::Solid,
                rows,
                |r| (r.t, r.w[i]),
            )
        })
        .collect();

    vec![
        time(position, "Position", "position (m)", 0.02),
        time(attitude, "Attitude", "angle (deg)", 0.2),
        path("Path, x–y plane", "y (m)", 1),
        path("Path, x–z plane", "z (m)", 2),
        time(rotors, "Rotor speeds", "rotor speed (rad/s)", 2.0),
        error_panel(rows, t_range),
    ]
}

fn error_panel(rows: &[RunRow], t_range: Range<f64>) -> Panel {
    let error_mm = |r: &RunRow| {
        let d = (0..3)
            .map(|i| (r.state[i] - r.reference[i]).powi(2))
            .sum::<f64>();
        d.sqrt() * 1e3
    };
    let finite: Vec<f64> = rows
        .iter()
        .map(error_mm)
        .filter(|e| e.is_finite())
        .collect();
    let max = finite.iter().copied().fold(0.0, f64::max);
    let rms = (finite.iter().map(|e| e * e).sum::<f64>() / finite.len().max(1) as f64).sqrt();
    let mut label = "‖p − p_ref‖".to_owned();
    if !finite.is_empty() {
        label += &format!(
            "  (RMS {} mm, max {} mm",
            significant(rms),
            significant(max)
        );
        // A diverged run's statistics cover only its finite part; say so.
        let lost = rows.len() - finite.len();
        label += &if lost > 0 {
            format!("; {lost} non-finite)")
        } else {
            ")".to_owned()
        };
    }
    let mut line = Line::new(&label, RED, Stroke::Solid, rows, |r| (r.t, error_mm(r)));
    // The bottom decade holds the smallest positive error but reaches at most six decades below
    // the largest: exact zeros (a perfect start) would otherwise pull the axis to -infinity.
    // Below a picometre counts as zero, which keeps the decades representable.
    let max = max.min(1e300);
    let hi = if max > 1e-9 { decade_up(max) } else { 1.0 };
    let min_pos = finite
        .iter()
        .copied()
        .filter(|e| *e > 0.0)
        .fold(f64::INFINITY, f64::min);
    let lo = if min_pos.is_finite() {
        decade_down(min_pos.max(hi * 1e-7))
    } else {
        hi / 1e3
    };
    let lo = if lo < hi { lo } else { hi / 10.0 };
    // A hair beyond the end decades, so rounding cannot drop their ticks.
    let (lo, hi) = (lo * 0.999, hi * 1.001);
    for p in line.segments.iter_mut().flatten() {
        p.1 = p.1.max(lo);
    }
    Panel {
        caption: "Position error",
        x_desc: "t (s)",
        y_desc: "‖p − p_ref‖ (mm)",
        lines: vec![line],
        x: t_range,
        y: lo..hi,
        y_axis: YAxis::Log,
        equal_aspect: false,
    }
}

fn decade_up(v: f64) -> f64 {
    10f64.powf(v.log10().ceil())
}

fn decade_down(v: f64) -> f64 {
    10f64.powf(v.log10().floor())
}

/// The reference's colour: the same hue, washed towards white.
fn lighter(c: RGBColor) -> RGBColor {
    let mix = |v: u8| (f64::from(v) + (255.0 - f64::from(v)) * 0.45).round() as u8;
    RGBColor(mix(c.0), mix(c.1), mix(c.2))
}

/// The range of the finite `values`, widened by `pad` of its span on each side and to at least
/// `min_span`, so a constant series still gets an axis with height; [-1, 1] when none is
/// finite. Magnitudes are capped so the tick arithmetic stays finite.
fn padded_range(values: impl Iterator<Item = f64>, pad: f64, min_span: f64) -> Range<f64> {
    const CAP: f64 = 1e15;
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .map(|v| v.clamp(-CAP, CAP))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo > hi {
        return -1.0..1.0;
    }
    let mid = 0.5 * (lo + hi);
    let span = ((hi - lo) * (1.0 + 2.0 * pad))
        .max(min_span)
        .max(mid.abs() * 1e-9);
    (mid - 0.5 * span)..(mid + 0.5 * span)
}

/// Keeps, per bucket of consecutive samples, the first, last, lowest and highest finite point
/// (the M4 scheme: the drawn envelope is unchanged) and the first non-finite one as a gap marker.
fn decimate(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    if points.len() <= MAX_POINTS {
        return points.to_vec();
    }
    let bucket = points.len().div_ceil(MAX_POINTS / 5);
    let mut out = Vec::with_capacity(MAX_POINTS);
    for chunk in points.chunks(bucket) {
        let (mut first, mut last, mut lo, mut hi, mut gap) = (None, None, None, None, None);
        for (i, p) in chunk.iter().enumerate() {
            if !is_finite(*p) {
                gap.get_or_insert(i);
                continue;
            }
            first.get_or_insert(i);
            last = Some(i);
            if lo.is_none_or(|j: usize| p.1 < chunk[j].1) {
                lo = Some(i);
            }
            if hi.is_none_or(|j: usize| p.1 > chunk[j].1) {
                hi = Some(i);
            }
        }
        let mut keep: Vec<usize> = [first, last, lo, hi, gap].into_iter().flatten().collect();
        keep.sort_unstable();
        keep.dedup();
        out.extend(keep.into_iter().map(|i| chunk[i]));
    }
    out
}

fn is_finite(p: (f64, f64)) -> bool {
    p.0.is_finite() && p.1.is_finite()
}

/// Splits at non-finite points into runs of finite ones.
fn segments(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    points
        .split(|p| !is_finite(*p))
        .filter(|s| !s.is_empty())
        .map(<[_]>::to_vec)
        .collect()
}

fn draw_figure(panels: &[Panel], title: &str, out: &Path) -> Result<(), String> {
    // Drawn in memory first, so an error part-way leaves no half-drawn PNG behind (a file
    // backend saves whatever it holds when dropped).
    let mut pixels = vec![0u8; WIDTH as usize * HEIGHT as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut pixels, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(text)?;
        let body = root
            .margin(8, 4, 4, 12)
            .titled(title, (FONT, TITLE_PX))
            .map_err(text)?;
        for (panel, area) in panels.iter().zip(body.split_evenly((3, 2))) {
            draw_panel(&area, panel)?;
        }
        root.present().map_err(text)?;
    }
    let mut file = BitMapBackend::new(out, (WIDTH, HEIGHT));
    file.blit_bitmap((0, 0), (WIDTH, HEIGHT), &pixels)
        .map_err(text)?;
    file.present().map_err(text)
}

fn text(e: impl std::fmt::Display) -> String {
    e.to_string()
}

fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(), String> {
    let area = area
        .margin(6, 6, 6, 6)
        .titled(panel.caption, (FONT, CAPTION_PX))
        .map_err(text)?;
    let builder = || {
        let mut b = ChartBuilder::on(&area);
        b.margin_right(16)
            .margin_top(4)
            .x_label_area_size(50)
            .y_label_area_size(86);
        b
    };
    // A throwaway layout tells the plot's size in pixels, which the aspect and the legend
    // placement need before the real axes can be chosen.
    let plot_px = builder()
        .build_cartesian_2d(0f64..1f64, 0f64..1f64)
        .map_err(text)?
        .plotting_area()
        .dim_in_pixel();
    let legend_px = legend_size(&area, panel)?;
    let (x, y, corner) = layout(panel, plot_px, legend_px);
    let x_fmt = linear_labels(&x, X_LABELS);
    match panel.y_axis {
        YAxis::Linear => {
            let y_fmt = linear_labels(&y, Y_LABELS);
            draw_chart(builder(), panel, (x, &x_fmt), (y, &y_fmt), corner)
        }
        YAxis::Log => draw_chart(
            builder(),
            panel,
            (x, &x_fmt),
            (y.log_scale(), &log_label),
            corner,
        ),
    }
}

/// The legend box in pixels, as `configure_series_labels` will lay it out.
fn legend_size<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
) -> Result<(f64, f64), String> {
    let style: TextStyle = (FONT, LEGEND_PX).into();
    let mut w = 0u32;
    for line in &panel.lines {
        w = w.max(
            area.estimate_text_size(&line.label, &style)
                .map_err(text)?
                .0,
        );
    }
    let h = panel.lines.len() as f64 * f64::from(LEGEND_PX) * 1.25;
    Ok((
        f64::from(w + LEGEND_SAMPLE) + 2.0 * LEGEND_MARGIN,
        h + 2.0 * LEGEND_MARGIN,
    ))
}

/// The final axis ranges and the legend corner: the corner whose legend box covers the fewest
/// samples, and if every corner covers some, headroom on top for the legend.
fn layout(
    panel: &Panel,
    plot_px: (u32, u32),
    legend_px: (f64, f64),
) -> (Range<f64>, Range<f64>, SeriesLabelPosition) {
    let (w, h) = (f64::from(plot_px.0.max(1)), f64::from(plot_px.1.max(1)));
    let log = panel.y_axis == YAxis::Log;
    let to_axis = |v: f64| if log { v.log10() } else { v };
    let from_axis = |v: f64| if log { 10f64.powf(v) } else { v };
    let mut x = panel.x.clone();
    let mut y = to_axis(panel.y.start)..to_axis(panel.y.end);
    if panel.equal_aspect {
        (x, y) = equal_aspect(x, y, w, h);
    }
    // The legend box as fractions of the plot, from its corner.
    let bw = ((legend_px.0 + LEGEND_OFFSET) / w).min(1.0);
    let bh = ((legend_px.1 + LEGEND_OFFSET) / h).min(1.0);
    let corners = [
        (SeriesLabelPosition::UpperRight, true, true),
        (SeriesLabelPosition::UpperLeft, false, true),
        (SeriesLabelPosition::LowerRight, true, false),
        (SeriesLabelPosition::LowerLeft, false, false),
    ];
    let covered = |right: bool, top: bool, x: &Range<f64>, y: &Range<f64>| {
        let points = panel.lines.iter().flat_map(Line::points);
        points
            .filter(|p| {
                let u = (p.0 - x.start) / (x.end - x.start);
                let v = (to_axis(p.1) - y.start) / (y.end - y.start);
                let in_u = if right { u >= 1.0 - bw } else { u <= bw };
                let in_v = if top { v >= 1.0 - bh } else { v <= bh };
                in_u && in_v
            })
            .count()
    };
    let best = corners
        .into_iter()
        .map(|(pos, right, top)| (covered(right, top, &x, &y), pos))
        .min_by_key(|(n, _)| *n);
    let corner = match best {
        Some((0, pos)) => pos,
        _ => {
            // Raise the top so the data stays below the legend box.
            let span = (y.end - y.start) / (1.0 - bh.min(0.5));
            y = y.start..(y.start + span);
            if panel.equal_aspect {
                (x, y) = equal_aspect(x, y, w, h);
            }
            SeriesLabelPosition::UpperRight
        }
    };
    (x, from_axis(y.start)..from_axis(y.end), corner)
}

/// Widens the narrower range so one unit spans as many pixels on both axes.
fn equal_aspect(x: Range<f64>, y: Range<f64>, w: f64, h: f64) -> (Range<f64>, Range<f64>) {
    let scale = ((x.end - x.start) / w).max((y.end - y.start) / h);
    let widen = |r: Range<f64>, px: f64| {
        let mid = 0.5 * (r.start + r.end);
        (mid - 0.5 * scale * px)..(mid + 0.5 * scale * px)
    };
    (widen(x, w), widen(y, h))
}

/// Tick labels for a linear axis: as many decimals as the finest tick needs, the same for all
/// ticks (0.0, 0.5, 1.0 rather than 0.0, 0.5, 1), a true minus sign and no "-0".
fn linear_labels(range: &Range<f64>, n: usize) -> impl Fn(&f64) -> String + use<> {
    let ticks = RangedCoordf64::from(range.clone()).key_points(BoldPoints(n));
    // Large magnitudes (a diverged run) as mantissa × 10ⁿ, so the labels fit their margin.
    let max_abs = ticks.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let exp = if max_abs >= 1e5 {
        max_abs.log10().floor() as i32
    } else {
        0
    };
    let unit = 10f64.powi(exp);
    let tol = (range.end - range.start).abs() / unit * 1e-6;
    let needed = |v: f64| {
        (0..9)
            .find(|&d| {
                let scale = 10f64.powi(d);
                ((v * scale).round() / scale - v).abs() <= tol
            })
            .unwrap_or(9)
    };
    let decimals = ticks.iter().map(|v| needed(v / unit)).max().unwrap_or(0) as usize;
    move |v: &f64| {
        let s = format!("{:.decimals$}", v / unit);
        let mantissa = match s.strip_prefix('-') {
            Some(digits) if digits.chars().all(|c| c == '0' || c == '.') => digits.to_owned(),
            // The typographic minus, as wide as the digits.
            Some(digits) => format!("−{digits}"),
            None => s,
        };
        if exp == 0 || mantissa.chars().all(|c| c == '0' || c == '.') {
            mantissa
        } else {
            format!("{mantissa}×10{}", superscript(exp))
        }
    }
}

/// Tick labels for a log axis: powers of ten as 10ⁿ (10⁰ and 10¹ too, so the column reads
/// alike), other ticks to three significant digits.
fn log_label(v: &f64) -> String {
    let exp = v.log10().round();
    if (v.log10() - exp).abs() < 1e-9 {
        return format!("10{}", superscript(exp as i32));
    }
    significant(*v)
}

/// `v` to three significant digits, trailing zeros dropped.
fn significant(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let decimals = (2.0 - v.abs().log10().floor()).clamp(0.0, 15.0) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_owned()
    } else {
        s
    }
}

fn superscript(n: i32) -> String {
    const DIGITS: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let digits = n.unsigned_abs().to_string();
    let mut s = String::from(if n < 0 { "⁻" } else { "" });
    s.extend(digits.bytes().map(|b| DIGITS[usize::from(b - b'0')]));
    s
}

type Labels<'a> = &'a dyn Fn(&f64) -> String;

fn draw_chart<DB, Y>(
    builder: ChartBuilder<'_, '_, DB>,
    panel: &Panel,
    (x, x_fmt): (Range<f64>, Labels<'_>),
    (y, y_fmt): (Y, Labels<'_>),
    corner: SeriesLabelPosition,
) -> Result<(), String>
where
    DB: DrawingBackend,
    Y: AsRangedCoord<Value = f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut builder = builder;
    let mut chart = builder.build_cartesian_2d(x, y).map_err(text)?;
    chart
        .configure_mesh()
        .x_desc(panel.x_desc)
        .y_desc(panel.y_desc)
        .label_style((FONT, LABEL_PX))
        .axis_desc_style((FONT, AXIS_DESC_PX))
        .x_labels(X_LABELS)
        .y_labels(Y_LABELS)
        .x_label_formatter(x_fmt)
        .y_label_formatter(y_fmt)
        .bold_line_style(RGBColor(215, 215, 215))
        .light_line_style(RGBColor(240, 240, 240))
        .max_light_lines(4)
        .axis_style(GREY)
        .draw()
        .map_err(text)?;
    for line in &panel.lines {
        let style = line.color.stroke_width(2);
        let stroke = line.stroke;
        let empty = [Vec::new()];
        // A line with no finite point still gets its legend entry, from an empty series.
        let segments = if line.segments.is_empty() {
            &empty[..]
        } else {
            &line.segments[..]
        };
        for (k, seg) in segments.iter().enumerate() {
            let points = seg.iter().copied();
            let anno = match stroke {
                Stroke::Solid => chart.draw_series(LineSeries::new(points, style)),
                Stroke::Dashed => chart.draw_series(DashedLineSeries::new(points, 9, 6, style)),
                Stroke::Marker { filled } => chart.draw_series(
                    points.map(|p| Circle::new(p, MARKER_PX, style.filled_if(filled))),
                ),
            }
            .map_err(text)?;
            if k > 0 {
                continue;
            }
            anno.label(line.label.as_str()).legend(move |(px, py)| {
                let pts = vec![(px, py), (px + LEGEND_SAMPLE as i32 - 6, py)];
                match stroke {
                    Stroke::Solid => PathElement::new(pts, style).into_dyn(),
                    Stroke::Dashed => DashedPathElement::new(pts, 7, 4, style).into_dyn(),
                    Stroke::Marker { filled } => {
                        let at = (px + (LEGEND_SAMPLE as i32 - 6) / 2, py);
                        Circle::new(at, MARKER_PX, style.filled_if(filled)).into_dyn()
                    }
                }
            });
        }
    }
    chart
        .configure_series_labels()
        .position(corner)
        .label_font((FONT, LEGEND_PX))
        .legend_area_size(LEGEND_SAMPLE)
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(190, 190, 190))
        .draw()
        .map_err(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn synthetic(n: usize) -> Vec<RunRow> {
        (0..n)
            .map(|k| {
                let t = k as f64 * 0.01;
                let mut r = RunRow {
                    t,
                    ..Default::default()
                };
                r.reference = [0.5 * (1.0 - (0.3 * t).cos()), (0.2 * t).sin(), 1.0, 0.1];
                for i in 0..3 {
                    r.state[i] = r.reference[i] - 0.01 * (-(t - 1.0).powi(2)).exp();
                }
                r.state[6] = 0.03 * (0.5 * t).sin();
                r.state[7] = -0.02 * (0.4 * t).cos();
                r.state[8] = 0.1 * (1.0 - (-t).exp());
                r.w = [
                    220.0 + (0.3 * t).sin(),
                    221.0,
                    219.0 - (0.2 * t).cos(),
                    220.5,
                ];
                r
            })
            .collect()
    }

    fn png_size(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).expect("the PNG is written");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
        assert_eq!(&bytes[12..16], b"IHDR");
        let be =
            |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        (be(16), be(20))
    }

    #[test]
    fn a_run_plots_to_a_png_of_the_figure_size() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("run.png");
        plot_run(&synthetic(500), "test run", &out).unwrap();
        assert_eq!(png_size(&out), (WIDTH, HEIGHT));
    }

    #[test]
    fn no_rows_is_an_error_naming_the_output() {
        let out = Path::new("/nonexistent/empty.png");
        let err = plot_run(&[], "empty", out).unwrap_err();
        assert!(matches!(err, PlotError::Empty { .. }), "{err:?}");
        assert!(err.to_string().contains("empty.png"), "{err}");
    }

    #[test]
    fn constant_and_non_finite_series_still_plot() {
        let dir = tempfile::tempdir().unwrap();
        let mut rows = synthetic(300);
        for (k, r) in rows.iter_mut().enumerate() {
            r.state[8] = 0.0;
            r.reference[3] = 0.0;
            r.w = [f64::NAN; 4];
            if k % 7 == 0 {
                r.state[0] = f64::NAN;
                r.state[1] = f64::INFINITY;
            }
            if k > 250 {
                r.state[2] = 1e300;
            }
        }
        let out = dir.path().join("odd.png");
        plot_run(&rows, "constant and NaN", &out).unwrap();
        assert_eq!(png_size(&out), (WIDTH, HEIGHT));

        let mut single = synthetic(1);
        single[0].t = f64::NAN;
        single[0].state = [f64::NAN; 12];
        let out = dir.path().join("nan.png");
        plot_run(&single, "all NaN", &out).unwrap();
        assert_eq!(png_size(&out), (WIDTH, HEIGHT));
    }

    #[test]
    fn drawing_errors_name_the_output() {
        let out = Path::new("/nonexistent-dir/run.png");
        let err = plot_run(&synthetic(10), "t", out).unwrap_err();
        assert!(matches!(err, PlotError::Draw { .. }), "{err:?}");
        assert!(
            err.to_string().contains("/nonexistent-dir/run.png"),
            "{err}"
        );
    }

    #[test]
    fn decimation_bounds_points_and_keeps_extremes_and_gaps() {
        let mut pts: Vec<(f64, f64)> = (0..1_000_000).map(|i| (i as f64, 0.0)).collect();
        pts[123_457].1 = 5.0;
        pts[654_321].1 = f64::NAN;
        let d = decimate(&pts);
        assert!(d.len() <= MAX_POINTS, "{}", d.len());
        assert!(d.iter().any(|p| p.1 == 5.0));
        assert_eq!(segments(&d).len(), 2);
    }
}
