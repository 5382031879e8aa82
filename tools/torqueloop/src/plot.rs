//! PNG plots made with plotters: the paper's Figures 3 (position errors) and 4 (control signals).

use anyhow::{anyhow, Context};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;
use torqueloop_cycle::CycleSample;

const FONT_CANDIDATES: &[&str] = &[
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
];

/// Registers a system TrueType font as "sans-serif" once (plotters' ab_glyph backend needs the
/// bytes for the life of the process).
fn ensure_font() -> anyhow::Result<()> {
    static FONT: OnceLock<Result<(), String>> = OnceLock::new();
    FONT.get_or_init(|| {
        for path in FONT_CANDIDATES {
            if let Ok(bytes) = std::fs::read(path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return Ok(());
                }
            }
        }
        Err(format!(
            "no TrueType font found for plot labels (looked for {}); install one, e.g. `apt-get install fonts-dejavu-core`",
            FONT_CANDIDATES.join(", ")
        ))
    })
    .clone()
    .map_err(|e| anyhow!(e))
}

/// The largest magnitude drawn: values past it are clamped to it (plotters' axis code loops
/// for ever on ranges near f64::MAX).
const PLOT_LIMIT: f64 = 1e12;

/// `data` made drawable: points with a non-finite coordinate skipped, magnitudes past
/// [`PLOT_LIMIT`] clamped; says on stderr what it did to the figure `what`.
fn drawable(what: &str, data: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let (mut skipped, mut clamped) = (0usize, 0usize);
    let out: Vec<(f64, f64)> = data
        .iter()
        .filter(|(x, y)| {
            let ok = x.is_finite() && y.is_finite();
            skipped += usize::from(!ok);
            ok
        })
        .map(|&(x, y)| {
            let c = (
                x.clamp(-PLOT_LIMIT, PLOT_LIMIT),
                y.clamp(-PLOT_LIMIT, PLOT_LIMIT),
            );
            clamped += usize::from(c != (x, y));
            c
        })
        .collect();
    if skipped + clamped > 0 {
        eprintln!(
            "torqueloop: {what}: {skipped} points skipped (not finite), {clamped} clamped to ±{PLOT_LIMIT:e}"
        );
    }
    out
}

/// One figure of stacked panels, one per joint (joint 1 on top), one series per panel.
fn joint_panels(
    path: &Path,
    title: &str,
    unit: &str,
    series: Vec<Vec<(f64, f64)>>,
    bounds: Option<&[f64]>,
) -> anyhow::Result<()> {
    ensure_font()?;
    let height = 350 * series.len().max(2) as u32;
    let root = BitMapBackend::new(path, (1000, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 24))?;
    let panels = root.split_evenly((series.len().max(1), 1));
    let name = path
        .file_name()
        .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    for (i, (area, data)) in panels.iter().zip(series.iter()).enumerate() {
        let data = drawable(&format!("{name} joint {}", i + 1), data);
        let t_max = data.iter().fold(1e-9_f64, |m, p| m.max(p.0));
        let mut y_max = data.iter().fold(0.0_f64, |m, p| m.max(p.1.abs()));
        if let Some(b) = bounds.filter(|b| b[i].is_finite()) {
            y_max = y_max.max(b[i].min(PLOT_LIMIT));
        }
        let y_max = if y_max > 0.0 { y_max * 1.1 } else { 1.0 };
        let mut chart = ChartBuilder::on(area)
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t_max, -y_max..y_max)?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc(format!("joint {} [{unit}]", i + 1))
            .draw()?;
        chart.draw_series(LineSeries::new(data.iter().copied(), &BLUE))?;
        if let Some(b) = bounds {
            for sign in [-1.0, 1.0] {
                chart.draw_series(LineSeries::new(
                    [(0.0, sign * b[i]), (t_max, sign * b[i])],
                    RED.stroke_width(2),
                ))?;
            }
        }
    }
    root.present()?;
    Ok(())
}

/// Writes `position_errors.png` (Figure 3) and `control_signals.png` (Figure 4, with ±T drawn):
/// a panel per joint of the arm (`limits` holds its torque limits).
pub fn tracking_figures(dir: &Path, samples: &[CycleSample], limits: &[f64]) -> anyhow::Result<()> {
    let joints = limits.len();
    let col =
        |f: &dyn Fn(&CycleSample) -> f64| samples.iter().map(|s| (s.t, f(s))).collect::<Vec<_>>();
    joint_panels(
        &dir.join("position_errors.png"),
        "Position errors q̄ = q − qd",
        "rad",
        (0..joints).map(|i| col(&|s| s.error[i])).collect(),
        None,
    )
    .context("drawing position_errors.png")?;
    joint_panels(
        &dir.join("control_signals.png"),
        "Control signals u (bounds ±T in red)",
        "N·m",
        (0..joints).map(|i| col(&|s| s.u[i])).collect(),
        Some(limits),
    )
    .context("drawing control_signals.png")?;
    Ok(())
}

/// (1/(1−p), value in µs) points of a histogram's percentile distribution, the usual
/// HdrHistogram plot axis (the last point, p = 1, is placed one decade past the one before).
fn percentile_curve(h: &hdrhistogram::Histogram<u64>) -> Vec<(f64, f64)> {
    let mut points = Vec::new();
    for v in h.iter_quantiles(5) {
        let q = v.quantile_iterated_to();
        let x = if q < 1.0 { 1.0 / (1.0 - q) } else { f64::NAN };
        points.push((x, h.highest_equivalent(v.value_iterated_to()) as f64 / 1e3));
    }
    let last_finite = points
        .iter()
        .rev()
        .find(|p| p.0.is_finite())
        .map_or(1.0, |p| p.0);
    for p in points.iter_mut() {
        if !p.0.is_finite() {
            p.0 = last_finite * 10.0;
        }
    }
    points
}

/// One curve of a percentile chart.
pub struct Curve {
    /// Legend.
    pub label: String,
    /// The histogram (ns).
    pub histogram: hdrhistogram::Histogram<u64>,
    /// Drawn in this colour.
    pub color: RGBColor,
}

/// A curve's legend, colour and (1/(1−p), µs) points.
type CurvePoints = (String, RGBColor, Vec<(f64, f64)>);

/// `percentiles.png`: per stage, latency against 1/(1−p) on a log axis, the loop and (where
/// there is one) the OS baseline together.
pub fn percentile_figure(path: &Path, panels: &[(String, Vec<Curve>)]) -> anyhow::Result<()> {
    ensure_font()?;
    let rows = panels.len().div_ceil(2).max(1);
    let root = BitMapBackend::new(path, (1200, 380 * rows as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(
        "Latency by percentile (x: 1/(1−p), log)",
        ("sans-serif", 24),
    )?;
    let areas = root.split_evenly((rows, 2));
    for (area, (title, curves)) in areas.iter().zip(panels) {
        let data: Vec<CurvePoints> = curves
            .iter()
            .filter(|c| !c.histogram.is_empty())
            .map(|c| (c.label.clone(), c.color, percentile_curve(&c.histogram)))
            .collect();
        let x_max = data
            .iter()
            .flat_map(|d| d.2.iter().map(|p| p.0))
            .fold(10.0_f64, f64::max);
        let y_max = data
            .iter()
            .flat_map(|d| d.2.iter().map(|p| p.1))
            .fold(1.0_f64, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(area)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d((1.0..x_max).log_scale(), 0.0..y_max)?;
        chart
            .configure_mesh()
            .x_desc("1/(1−p)")
            .y_desc("µs")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .draw()?;
        for (label, color, points) in data {
            chart
                .draw_series(LineSeries::new(points, color.stroke_width(2)))?
                .label(label)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperLeft)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// `latency_over_time.png`: tick lateness and round trip per cycle (µs), deadline misses as
/// red marks.
pub fn latency_over_time(
    path: &Path,
    period_s: f64,
    records: &[torqueloop_proto::CycleRecord],
) -> anyhow::Result<()> {
    use torqueloop_report::Stage;
    ensure_font()?;
    let root = BitMapBackend::new(path, (1200, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(
        "Latency over time (one point per cycle; red: deadline miss)",
        ("sans-serif", 22),
    )?;
    let panels = root.split_evenly((2, 1));
    let t = |r: &torqueloop_proto::CycleRecord| (r.seq as f64 * period_s).min(PLOT_LIMIT);
    let t_max = records.iter().map(t).fold(period_s, f64::max);
    for (area, stage) in panels.iter().zip([Stage::TickLateness, Stage::RoundTrip]) {
        let mut previous = None;
        let mut points = Vec::new();
        let mut misses = Vec::new();
        for r in records {
            if let Some(v) = stage.value(r, previous) {
                points.push((t(r), v as f64 / 1e3));
            }
            if r.flags & torqueloop_proto::cycle_flags::DEADLINE_MISSED != 0 {
                misses.push(t(r));
            }
            previous = Some(r);
        }
        let y_max = points.iter().map(|p| p.1).fold(1.0_f64, f64::max) * 1.2;
        let mut chart = ChartBuilder::on(area)
            .caption(stage.name(), ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_max, (0.1..y_max).log_scale())?;
        chart
            .configure_mesh()
            .x_desc("t [s]")
            .y_desc("µs (log)")
            .draw()?;
        chart.draw_series(
            points
                .iter()
                .map(|&(x, y)| Circle::new((x, y.max(0.1)), 1, BLUE.filled())),
        )?;
        chart.draw_series(
            misses
                .iter()
                .map(|&x| Cross::new((x, y_max / 1.5), 4, RED.stroke_width(2))),
        )?;
    }
    root.present()?;
    Ok(())
}
