//! Latency-by-percentile figure: one line per benchmark case, latency (µs, log scale) against
//! percentile on the usual HdrHistogram `1/(1−p)` axis (0%, 90%, 99%, 99.9%, … one decade
//! each), with a legend beside the plot.
//!
//! The figure is drawn into memory and written only once complete, through a temporary file
//! renamed into place, so a failure never leaves a partial PNG at the output path.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use hdrhistogram::Histogram;
use plotters::coord::Shift;
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::coord::types::RangedCoordf64;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use thiserror::Error;

/// One line of the figure: a histogram of nanosecond latencies and its legend label.
#[derive(Debug, Clone)]
pub struct Series<'a> {
    pub label: String,
    pub hist: &'a Histogram<u64>,
}

#[derive(Debug, Error)]
pub enum PlotError {
    /// No series had any recorded value, so there is nothing to scale the axes to.
    #[error("nothing to plot: every histogram is empty")]
    Empty,
    /// Drawing or writing the PNG at `path` failed; `message` is the reason.
    #[error("cannot draw the percentile plot {path}: {message}")]
    Draw { path: PathBuf, message: String },
}

const WIDTH: u32 = 1400;
const HEIGHT: u32 = 900;
const FONT: &str = "sans-serif";
const TITLE_PX: u32 = 26;
const TITLE_MIN_PX: u32 = 16;
const AXIS_DESC_PX: u32 = 18;
const LABEL_PX: u32 = 15;
const LEGEND_PX: u32 = 14;
/// Legend row pitch: font plus a little air, so 40-odd rows fit beside the plot.
const LEGEND_ROW_PX: i32 = 19;
const LEGEND_SAMPLE_PX: i32 = 34;
/// The legend takes at most this share of the width; longer labels are shortened with "…".
const LEGEND_MAX_SHARE: f64 = 0.34;
const LEGEND_MAX_COLUMNS: usize = 3;
const LINE_PX: u32 = 2;
/// Percentile ticks per half distance to 100%: enough points for smooth tails.
const TICKS_PER_HALF: u32 = 10;
/// The x axis never goes past 99.9999% (six decades of 1/(1−p)).
const MAX_DECADES: u32 = 6;
/// Sub-100 ns values are floored here so they stay on the log axis.
const FLOOR_US: f64 = 0.05;

/// Tableau-10: distinct and reasonably colour-blind tolerant.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Line styles cycled once per round of the palette, so 30 series stay distinguishable.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Dash {
    Solid,
    Dashed,
    Dotted,
}

const DASHES: [Dash; 3] = [Dash::Solid, Dash::Dashed, Dash::Dotted];

/// Plots `series` (empty histograms skipped) with `title` on top into the PNG `out` (its
/// extension picks the image format). Fails with [`PlotError::Empty`] if no series has data.
pub fn plot_percentiles(series: &[Series<'_>], title: &str, out: &Path) -> Result<(), PlotError> {
    let lines: Vec<Line> = series
        .iter()
        // Colour by input position, so a case keeps its colour across figures even when
        // another case is empty in one of them.
        .enumerate()
        .filter(|(_, s)| !s.hist.is_empty())
        .map(|(i, s)| Line::new(i, s))
        .filter(|l| !l.points.is_empty())
        .collect();
    if lines.is_empty() {
        return Err(PlotError::Empty);
    }
    let draw_err = |message: String| PlotError::Draw {
        path: out.to_owned(),
        message,
    };
    if !register_font() {
        return Err(draw_err(
            "the embedded DejaVu Sans font does not load".into(),
        ));
    }
    let pixels = render(&lines, title).map_err(draw_err)?;
    save(&pixels, out).map_err(draw_err)
}

/// Registers DejaVu Sans as "sans-serif" once per process: without fontconfig (the `ttf`
/// feature) the `ab_glyph` text path knows only fonts registered by hand.
fn register_font() -> bool {
    static REGISTERED: OnceLock<bool> = OnceLock::new();
    *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
    })
}

/// A series in plot coordinates: x = log10(1/(1−p)), y = log10(latency in µs).
struct Line {
    label: String,
    color: RGBColor,
    dash: Dash,
    points: Vec<(f64, f64)>,
    /// log10 of the sample count: where the maximum sits on the x axis.
    decades: f64,
}

impl Line {
    fn new(index: usize, s: &Series<'_>) -> Self {
        let h = s.hist;
        let decades = (h.len() as f64).log10();
        let y = |v: u64| (v as f64 / 1000.0).max(FLOOR_US).log10();
        let mut points: Vec<(f64, f64)> = Vec::new();
        for v in h.iter_quantiles(TICKS_PER_HALF) {
            let q = v.quantile_iterated_to();
            // The last tick (p = 1, the maximum) has no finite 1/(1−p): put it at 1/(1−p) =
            // count, where the maximum of `count` samples statistically belongs.
            let x = if q < 1.0 {
                -(1.0 - q).log10()
            } else {
                points.last().map_or(decades, |p| p.0.max(decades))
            };
            let p = (x, y(v.value_iterated_to()));
            if p.0.is_finite() && p.1.is_finite() {
                points.push(p);
            }
        }
        Line {
            label: s.label.clone(),
            color: PALETTE[index % PALETTE.len()],
            dash: DASHES[(index / PALETTE.len()) % DASHES.len()],
            points,
            decades,
        }
    }

    /// The points up to `x_max`, the maximum pulled in to the edge if it lies beyond.
    fn clipped(&self, x_max: f64) -> Vec<(f64, f64)> {
        let mut pts: Vec<(f64, f64)> = self
            .points
            .iter()
            .copied()
            .filter(|p| p.0 < x_max)
            .collect();
        if let Some(&(x, y)) = self.points.last()
            && x >= x_max
        {
            pts.push((x_max, y));
        }
        pts
    }
}

/// Axis extents and ticks, all in log10 units.
struct Axes {
    x_max: f64,
    y: std::ops::Range<f64>,
    y_bold: Vec<f64>,
    y_light: Vec<f64>,
}

fn axes(lines: &[Line]) -> Axes {
    let most = lines.iter().map(|l| l.decades).fold(0.0, f64::max);
    // Whole decades, so the axis ends on a labelled percentile; at least 90%. A count just
    // past a power of ten (1100 samples) does not buy a nearly empty extra decade: its last
    // sliver is pulled in to the edge instead.
    let x_max = (most - 0.15).ceil().clamp(1.0, f64::from(MAX_DECADES));

    let ys = lines.iter().flat_map(|l| l.clipped(x_max)).map(|p| p.1);
    let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
        (lo.min(y), hi.max(y))
    });
    // A flat line still gets about a decade of height.
    let (lo, hi) = if hi - lo < 0.5 {
        let mid = (lo + hi) / 2.0;
        (mid - 0.25, mid + 0.25)
    } else {
        (lo, hi)
    };
    let pad = 0.04 * (hi - lo) + 0.03;
    let y = (lo - pad)..(hi + pad);

    // Label decades; on a short span also 2× and 5× so there are enough labels to read.
    let span = y.end - y.start;
    let mantissas: &[f64] = if span < 3.0 { &[1.0, 2.0, 5.0] } else { &[1.0] };
    let mut y_bold = Vec::new();
    let mut y_light = Vec::new();
    let first = y.start.floor() as i32;
    let last = y.end.ceil() as i32;
    for e in first..=last {
        for m in 1..10 {
            let v = f64::from(e) + f64::from(m).log10();
            if !y.contains(&v) {
                continue;
            }
            if mantissas.contains(&f64::from(m)) {
                y_bold.push(v);
            } else {
                y_light.push(v);
            }
        }
    }
    Axes {
        x_max,
        y,
        y_bold,
        y_light,
    }
}

/// A linear f64 axis with fixed labelled (bold) and grid-only (light) ticks. plotters'
/// `WithKeyPoints` over f64 has no default formatter, which `configure_mesh` insists on even
/// when a label formatter is given.
struct Ticked {
    inner: RangedCoordf64,
    bold: Vec<f64>,
    light: Vec<f64>,
}

impl Ticked {
    fn new(range: std::ops::Range<f64>, bold: Vec<f64>, light: Vec<f64>) -> Self {
        Ticked {
            inner: range.into(),
            bold,
            light,
        }
    }
}

impl Ranged for Ticked {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }

    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            self.light.clone()
        } else {
            self.bold.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }
}

/// "0%", "90%", "99%", "99.9%", … for x = 0, 1, 2, 3, …
fn percentile_label(x: &f64) -> String {
    let decades = x.round().max(0.0) as usize;
    match decades {
        0 => "0%".to_owned(),
        1 => "90%".to_owned(),
        d => format!("99.{}%", "9".repeat(d - 2)).replace(".%", "%"),
    }
}

/// A latency tick (log10 µs) as a plain number: 0.05, 0.1, 2, 50, 1000, 20000.
fn latency_label(y: &f64) -> String {
    let v = 10f64.powf(*y);
    let decimals = (-y.floor()).max(0.0) as usize;
    format!("{v:.decimals$}")
}

fn render(lines: &[Line], title: &str) -> Result<Vec<u8>, String> {
    let mut pixels = vec![0u8; (WIDTH * HEIGHT * 3) as usize];
    {
        let backend =
            BitMapBackend::with_buffer_and_format(&mut pixels, (WIDTH, HEIGHT)).map_err(text)?;
        let root = backend.into_drawing_area();
        root.fill(&WHITE).map_err(text)?;
        let (title, title_px) = fit_title(&root, title)?;
        // Air above the title, which `titled` would put flush against the top edge.
        let body = root
            .margin(12, 0, 0, 0)
            .titled(&title, (FONT, title_px).into_font().color(&BLACK))
            .map_err(text)?;
        let legend = legend_layout(&body, lines)?;
        let (plot_area, legend_area) = body.split_horizontally(WIDTH.saturating_sub(legend.width));
        draw_chart(&plot_area, lines)?;
        draw_legend(&legend_area, lines, &legend)?;
        root.present().map_err(text)?;
    }
    Ok(pixels)
}

/// The title and a font size at which it fits the width: long titles (machine details) are
/// set smaller, down to a floor, and only then shortened with "…".
fn fit_title(
    area: &DrawingArea<BitMapBackend, Shift>,
    title: &str,
) -> Result<(String, u32), String> {
    let max_px = WIDTH - 40;
    for px in (TITLE_MIN_PX..=TITLE_PX).rev().step_by(2) {
        let font = (FONT, px).into_font().color(&BLACK);
        let (w, _) = area.estimate_text_size(title, &font).map_err(text)?;
        if w <= max_px {
            return Ok((title.to_owned(), px));
        }
    }
    let font = (FONT, TITLE_MIN_PX).into_font().color(&BLACK);
    Ok((shorten(area, title, &font, max_px)?, TITLE_MIN_PX))
}

/// Where the legend entries go: column count, column width, and the (shortened) labels of the
/// entries shown, plus how many entries did not fit.
struct LegendLayout {
    width: u32,
    rows: usize,
    column_px: u32,
    labels: Vec<String>,
    hidden: usize,
}

fn legend_font() -> TextStyle<'static> {
    (FONT, LEGEND_PX).into_font().color(&BLACK)
}

fn legend_layout(
    area: &DrawingArea<BitMapBackend, Shift>,
    lines: &[Line],
) -> Result<LegendLayout, String> {
    let font = legend_font();
    let (_, height) = area.dim_in_pixel();
    // Leave room above and below like the chart's own margins.
    let usable = (height as i32 - 40).max(LEGEND_ROW_PX);
    let rows_fit = (usable / LEGEND_ROW_PX).max(1) as usize;
    // Beyond this many entries the last row says how many were left out: a figure with
    // hundreds of lines is unreadable anyway, but it must not fail.
    let capacity = rows_fit * LEGEND_MAX_COLUMNS;
    let (shown, hidden) = if lines.len() > capacity {
        (capacity - 1, lines.len() - (capacity - 1))
    } else {
        (lines.len(), 0)
    };
    let entries = shown + usize::from(hidden > 0);
    let columns = entries.div_ceil(rows_fit).max(1);
    let rows = entries.div_ceil(columns);

    let budget = (f64::from(WIDTH) * LEGEND_MAX_SHARE) as u32 / columns as u32;
    let extra = LEGEND_SAMPLE_PX as u32 + 24;
    let max_text = budget.saturating_sub(extra).max(40);
    let mut labels = Vec::with_capacity(shown);
    let mut widest = 0;
    for l in &lines[..shown] {
        let label = shorten(area, &l.label, &font, max_text)?;
        let (w, _) = area.estimate_text_size(&label, &font).map_err(text)?;
        widest = widest.max(w);
        labels.push(label);
    }
    let column_px = (widest + extra).clamp(120, budget.max(120));
    Ok(LegendLayout {
        width: column_px * columns as u32 + 10,
        rows,
        column_px,
        labels,
        hidden,
    })
}

/// `label` cut with a trailing "…" to at most `max_px` wide.
fn shorten(
    area: &DrawingArea<BitMapBackend, Shift>,
    label: &str,
    font: &TextStyle,
    max_px: u32,
) -> Result<String, String> {
    let width = |s: &str| area.estimate_text_size(s, font).map(|d| d.0).map_err(text);
    if width(label)? <= max_px {
        return Ok(label.to_owned());
    }
    // Nothing drawn is wider than ~250 characters; cut before measuring repeatedly.
    let mut chars: Vec<char> = label.chars().take(250).collect();
    while !chars.is_empty() {
        chars.pop();
        let candidate: String = chars.iter().collect::<String>() + "…";
        if width(&candidate)? <= max_px {
            return Ok(candidate);
        }
    }
    Ok("…".to_owned())
}

fn draw_chart(area: &DrawingArea<BitMapBackend, Shift>, lines: &[Line]) -> Result<(), String> {
    let ax = axes(lines);
    let x_bold: Vec<f64> = (0..=ax.x_max as u32).map(f64::from).collect();
    // Unlabelled grid at 1/(1−p) = 2 and 5 per decade (50%, 80%, 95%, 98%, …).
    let x_light: Vec<f64> = (0..ax.x_max as u32)
        .flat_map(|d| [2f64, 5.0].map(|m| f64::from(d) + m.log10()))
        .collect();
    let x_range = Ticked::new(0.0..ax.x_max, x_bold, x_light);
    let y_range = Ticked::new(ax.y.clone(), ax.y_bold.clone(), ax.y_light.clone());

    let mut chart = ChartBuilder::on(area)
        .margin_top(10)
        .margin_left(10)
        .margin_right(36)
        .margin_bottom(10)
        .x_label_area_size(55)
        .y_label_area_size(80)
        .build_cartesian_2d(x_range, y_range)
        .map_err(text)?;
    chart
        .configure_mesh()
        .x_label_formatter(&percentile_label)
        .y_label_formatter(&latency_label)
        .x_desc("percentile")
        .y_desc("latency (µs)")
        .label_style((FONT, LABEL_PX).into_font().color(&BLACK))
        .axis_desc_style((FONT, AXIS_DESC_PX).into_font().color(&BLACK))
        .bold_line_style(RGBColor(200, 200, 200).stroke_width(1))
        .light_line_style(RGBColor(235, 235, 235).stroke_width(1))
        .draw()
        .map_err(text)?;

    for l in lines {
        let pts = l.clipped(ax.x_max);
        let style = l.color.stroke_width(LINE_PX);
        match l.dash {
            Dash::Solid => chart.draw_series(LineSeries::new(pts.iter().copied(), style)),
            Dash::Dashed => {
                chart.draw_series(DashedLineSeries::new(pts.iter().copied(), 9, 5, style))
            }
            Dash::Dotted => {
                chart.draw_series(DashedLineSeries::new(pts.iter().copied(), 2, 4, style))
            }
        }
        .map_err(text)?;
        // Mark the maximum: it is the number readers look for first.
        if let Some(&last) = pts.last() {
            chart
                .draw_series(std::iter::once(Circle::new(last, 3, l.color.filled())))
                .map_err(text)?;
        }
    }
    Ok(())
}

fn draw_legend(
    area: &DrawingArea<BitMapBackend, Shift>,
    lines: &[Line],
    layout: &LegendLayout,
) -> Result<(), String> {
    let font = legend_font();
    // Align the first row with the top of the plotting area (chart margin + a little).
    let top = 18;
    let rows = layout.rows.max(1);
    let at = |i: usize| {
        let x0 = (i / rows) as i32 * layout.column_px as i32 + 4;
        (
            x0,
            top + (i % rows) as i32 * LEGEND_ROW_PX + LEGEND_ROW_PX / 2,
        )
    };
    let left = Pos::new(HPos::Left, VPos::Center);
    for (i, (l, label)) in lines.iter().zip(&layout.labels).enumerate() {
        let (x0, y) = at(i);
        let sample = [(x0, y), (x0 + LEGEND_SAMPLE_PX, y)];
        let style = l.color.stroke_width(LINE_PX);
        match l.dash {
            Dash::Solid => area.draw(&PathElement::new(sample, style)),
            Dash::Dashed => area.draw(&DashedPathElement::new(sample, 9, 5, style)),
            Dash::Dotted => area.draw(&DashedPathElement::new(sample, 2, 4, style)),
        }
        .map_err(text)?;
        let pos = (x0 + LEGEND_SAMPLE_PX + 8, y);
        area.draw(&Text::new(label.as_str(), pos, font.pos(left)))
            .map_err(text)?;
    }
    if layout.hidden > 0 {
        let (x0, y) = at(layout.labels.len());
        let note = format!("… and {} more", layout.hidden);
        area.draw(&Text::new(
            note,
            (x0 + LEGEND_SAMPLE_PX + 8, y),
            font.pos(left),
        ))
        .map_err(text)?;
    }
    Ok(())
}

/// Writes the finished pixels to `out` via a sibling temporary file, so a failed encode or
/// write never leaves a partial image at `out`.
fn save(pixels: &[u8], out: &Path) -> Result<(), String> {
    let name = out
        .file_name()
        .ok_or_else(|| "the output path has no file name".to_owned())?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".{}.tmp", std::process::id()));
    // Keep the real extension last: the encoder picks the format from it.
    if let Some(ext) = out.extension() {
        tmp_name.push(".");
        tmp_name.push(ext);
    }
    let tmp = out.with_file_name(tmp_name);
    let written = (|| {
        let mut file = BitMapBackend::new(&tmp, (WIDTH, HEIGHT));
        file.blit_bitmap((0, 0), (WIDTH, HEIGHT), pixels)
            .map_err(text)?;
        file.present().map_err(text)?;
        drop(file);
        std::fs::rename(&tmp, out).map_err(text)
    })();
    if written.is_err() {
        // Best effort: the temporary may not even exist if the encoder failed early.
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

fn text(e: impl std::fmt::Display) -> String {
    e.to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn png_size(path: &Path) -> (u32, u32) {
        let bytes = std::fs::read(path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
        (be(16), be(20))
    }

    /// A deterministic latency histogram: a lognormal body around `p50_us` plus a rare
    /// heavy tail (one sample in a thousand up to ~100× slower), like a loaded RT host.
    fn synthetic(p50_us: f64, n: u64, seed: u64) -> Histogram<u64> {
        let mut h = Histogram::<u64>::new(3).unwrap();
        let mut state = seed.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut uniform = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        for _ in 0..n {
            let (u1, u2) = (uniform(), uniform());
            let z = (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos();
            let mut v = p50_us * (0.35 * z).exp();
            if uniform() < 1e-3 {
                v *= 1.0 + 100.0 * uniform().powi(3);
            }
            h.record((v * 1000.0) as u64).unwrap();
        }
        h
    }

    #[test]
    fn three_series_plot_to_a_png() {
        let hs = [
            synthetic(2.0, 100_000, 1),
            synthetic(15.0, 50_000, 2),
            synthetic(80.0, 10_000, 3),
        ];
        let series: Vec<Series> = hs
            .iter()
            .enumerate()
            .map(|(i, h)| Series {
                label: format!("case {i}"),
                hist: h,
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("percentiles.png");
        plot_percentiles(&series, "three cases", &out).unwrap();
        assert_eq!(png_size(&out), (WIDTH, HEIGHT));
        // Only the PNG is left behind: the temporary was renamed.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn nothing_to_plot_is_empty() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("none.png");
        assert!(matches!(
            plot_percentiles(&[], "t", &out),
            Err(PlotError::Empty)
        ));
        let empty = Histogram::<u64>::new(3).unwrap();
        let series = [Series {
            label: "empty".into(),
            hist: &empty,
        }];
        assert!(matches!(
            plot_percentiles(&series, "t", &out),
            Err(PlotError::Empty)
        ));
        assert!(!out.exists());
    }

    #[test]
    fn odd_data_still_plots() {
        let empty = Histogram::<u64>::new(3).unwrap();
        let mut zero = Histogram::<u64>::new(3).unwrap();
        zero.record(0).unwrap();
        let mut flat = Histogram::<u64>::new(3).unwrap();
        flat.record_n(5_000, 1000).unwrap();
        let mut huge = Histogram::<u64>::new(3).unwrap();
        huge.record(u64::MAX / 4).unwrap();
        let series = [
            Series {
                label: "empty".into(),
                hist: &empty,
            },
            Series {
                label: "zero".into(),
                hist: &zero,
            },
            Series {
                label: "flat ".repeat(100),
                hist: &flat,
            },
            Series {
                label: String::new(),
                hist: &huge,
            },
        ];
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("odd.png");
        plot_percentiles(&series, "", &out).unwrap();
        assert_eq!(png_size(&out), (WIDTH, HEIGHT));
    }

    #[test]
    fn hundreds_of_series_still_plot() {
        let h = synthetic(5.0, 1000, 4);
        let series: Vec<Series> = (0..300)
            .map(|i| Series {
                label: format!("case {i} with a label long enough to need shortening"),
                hist: &h,
            })
            .collect();
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("many.png");
        plot_percentiles(&series, &"a very long title ".repeat(40), &out).unwrap();
        assert_eq!(png_size(&out), (WIDTH, HEIGHT));
    }

    #[test]
    fn errors_name_the_output() {
        let h = synthetic(5.0, 1000, 9);
        let series = [Series {
            label: "x".into(),
            hist: &h,
        }];
        let out = Path::new("/nonexistent-dir/for/sure/plot.png");
        match plot_percentiles(&series, "t", out) {
            Err(PlotError::Draw { path, .. }) => assert_eq!(path, out),
            other => panic!("expected a Draw error, got {other:?}"),
        }
    }

    #[test]
    fn tick_labels() {
        let labels: Vec<String> = (0..=6).map(|d| percentile_label(&f64::from(d))).collect();
        assert_eq!(
            labels,
            ["0%", "90%", "99%", "99.9%", "99.99%", "99.999%", "99.9999%"]
        );
        assert_eq!(latency_label(&-1.0), "0.1");
        assert_eq!(latency_label(&(0.05f64).log10()), "0.05");
        assert_eq!(latency_label(&3.0), "1000");
        assert_eq!(latency_label(&(20f64).log10()), "20");
    }

    /// Renders ~20 realistic cases to `target/percentile_sample.png` for a visual check.
    #[test]
    #[ignore = "writes a sample figure for eyeballing"]
    fn sample_figure() {
        let p50s = [
            1.2, 1.8, 2.5, 3.1, 4.0, 5.5, 7.0, 9.0, 12.0, 15.0, 20.0, 26.0, 33.0, 40.0, 50.0, 60.0,
            70.0, 85.0, 100.0, 3.3, 0.08, 45.0, 1.0, 2.0,
        ];
        let hs: Vec<Histogram<u64>> = p50s
            .iter()
            .enumerate()
            .map(|(i, &p)| synthetic(p, 10u64.pow(4 + (i as u32 % 3)), i as u64))
            .collect();
        let series: Vec<Series> = hs
            .iter()
            .enumerate()
            .map(|(i, h)| Series {
                label: format!("pubsub/{}B/{} subscribers/rt", 64 << (i % 6), i % 4 + 1),
                hist: h,
            })
            .collect();
        let out = Path::new(env!("CARGO_MANIFEST_DIR")).join("target/percentile_sample.png");
        let title = "State → command latency, 1000 Hz, plant on CPU 2, controller on CPU 3 \
                     (AMD Ryzen 9 7950X 16-Core Processor, 32 cores)";
        plot_percentiles(&series, title, &out).unwrap();
    }
}
