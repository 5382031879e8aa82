//! PNG plots made with plotters: the paper's Figures 3 (position errors) and 4 (control signals).

use anyhow::{anyhow, Context};
use plotters::prelude::*;
use std::path::Path;
use std::sync::OnceLock;
use torqueloop_sim::CycleSample;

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

/// One figure of two stacked panels (joint 1 over joint 2), one series per panel.
fn two_panel(
    path: &Path,
    title: &str,
    unit: &str,
    series: [Vec<(f64, f64)>; 2],
    bounds: Option<[f64; 2]>,
) -> anyhow::Result<()> {
    ensure_font()?;
    let root = BitMapBackend::new(path, (1000, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 24))?;
    let panels = root.split_evenly((2, 1));
    for (i, (area, data)) in panels.iter().zip(series.iter()).enumerate() {
        let t_max = data.last().map_or(1.0, |p| p.0).max(1e-9);
        let mut y_max = data.iter().fold(0.0_f64, |m, p| m.max(p.1.abs()));
        if let Some(b) = bounds {
            y_max = y_max.max(b[i]);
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

/// Writes `position_errors.png` (Figure 3) and `control_signals.png` (Figure 4, with ±T drawn).
pub fn tracking_figures(
    dir: &Path,
    samples: &[CycleSample],
    limits: [f64; 2],
) -> anyhow::Result<()> {
    let col = |f: fn(&CycleSample) -> f64| samples.iter().map(|s| (s.t, f(s))).collect::<Vec<_>>();
    two_panel(
        &dir.join("position_errors.png"),
        "Position errors q̄ = q − qd",
        "rad",
        [col(|s| s.error[0]), col(|s| s.error[1])],
        None,
    )
    .context("drawing position_errors.png")?;
    two_panel(
        &dir.join("control_signals.png"),
        "Control signals u (bounds ±T in red)",
        "N·m",
        [col(|s| s.u[0]), col(|s| s.u[1])],
        Some(limits),
    )
    .context("drawing control_signals.png")?;
    Ok(())
}
