//! Fig. 6-style figures of a run (PNG and SVG, plotters) and its CSV series.
//!
//! Three panels over time: ‖e‖ with black circles where waypoints are
//! reached; mean contact intensity; distance of the closest obstacle to the
//! elbow ToF sensors with d̄ as a dashed line. Yellow spans: contact task
//! active; red spans: avoidance task active.

use anyhow::{Context, Result};
use plotters::coord::Shift;
use plotters::prelude::*;
use priostack_sim::experiment::{Record, RunResult};
use std::io::Write;
use std::path::Path;
use std::sync::Once;

const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // Embedded so figures render on machines without system fonts.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Distances above this are not drawn (as in the paper's Fig. 6).
const MAX_DISTANCE_SHOWN: f64 = 0.5;

/// Write `stem.png`, `stem.svg` and `stem.csv` into `dir`.
pub fn write_run(result: &RunResult, d_bar: Option<f64>, dir: &Path, stem: &str) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    register_font();
    let title = format!(
        "{} — start {} — seed {}: t = {:.1} s, t_c = {:.1} s, mean ‖e‖ = {:.4} m",
        result.stack_name,
        result.spec.start + 1,
        result.spec.seed,
        result.t,
        result.t_c,
        result.mean_e
    );
    let png = dir.join(format!("{stem}.png"));
    {
        let root = BitMapBackend::new(&png, (1200, 900)).into_drawing_area();
        draw(&root, &result.records, d_bar, &title)
            .with_context(|| format!("drawing {}", png.display()))?;
        root.present()
            .with_context(|| format!("writing {}", png.display()))?;
    }
    let svg = dir.join(format!("{stem}.svg"));
    {
        let root = SVGBackend::new(&svg, (1200, 900)).into_drawing_area();
        draw(&root, &result.records, d_bar, &title)
            .with_context(|| format!("drawing {}", svg.display()))?;
        root.present()
            .with_context(|| format!("writing {}", svg.display()))?;
    }
    write_csv(&result.records, &dir.join(format!("{stem}.csv")))
}

fn write_csv(records: &[Record], path: &Path) -> Result<()> {
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?,
    );
    writeln!(
        f,
        "t,e,contact_intensity,contacts,obstacle_distance,ring_distance_truth,contact_active,avoid_active,waypoint"
    )?;
    for r in records {
        writeln!(
            f,
            "{:.3},{:.6},{:.1},{},{},{:.4},{},{},{}",
            r.t,
            r.e,
            r.contact_intensity,
            r.contacts,
            if r.obstacle_distance.is_finite() {
                format!("{:.4}", r.obstacle_distance)
            } else {
                String::new()
            },
            r.ring_distance,
            u8::from(r.contact_active),
            u8::from(r.avoid_active),
            u8::from(r.waypoint)
        )?;
    }
    f.flush()?;
    Ok(())
}

/// Maximal time spans where `pred` holds.
fn spans(records: &[Record], pred: impl Fn(&Record) -> bool) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    let mut start = None;
    for (i, r) in records.iter().enumerate() {
        match (pred(r), start) {
            (true, None) => start = Some(r.t),
            (false, Some(s)) => {
                out.push((s, records[i - 1].t));
                start = None;
            }
            _ => {}
        }
    }
    if let (Some(s), Some(last)) = (start, records.last()) {
        out.push((s, last.t));
    }
    out
}

type Panel<'a, DB> = ChartContext<
    'a,
    DB,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

fn shade<DB: DrawingBackend>(
    chart: &mut Panel<'_, DB>,
    records: &[Record],
    y_max: f64,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let yellow = RGBColor(255, 215, 0).mix(0.35);
    let red = RGBColor(230, 60, 60).mix(0.25);
    for (a, b) in spans(records, |r| r.avoid_active) {
        chart.draw_series(std::iter::once(Rectangle::new(
            [(a, 0.0), (b, y_max)],
            red.filled(),
        )))?;
    }
    for (a, b) in spans(records, |r| r.contact_active) {
        chart.draw_series(std::iter::once(Rectangle::new(
            [(a, 0.0), (b, y_max)],
            yellow.filled(),
        )))?;
    }
    Ok(())
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    records: &[Record],
    d_bar: Option<f64>,
    title: &str,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 20))?;
    let panels = root.split_evenly((3, 1));
    let t_max = records.last().map_or(1.0, |r| r.t).max(1.0);

    let e_max = records.iter().map(|r| r.e).fold(0.0, f64::max).max(0.03) * 1.1;
    let mut c = ChartBuilder::on(&panels[0])
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_max, 0.0..e_max)?;
    c.configure_mesh()
        .y_desc("‖e‖ [m]")
        .x_desc("t [s]")
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    shade(&mut c, records, e_max)?;
    c.draw_series(LineSeries::new(
        records.iter().map(|r| (r.t, r.e)),
        BLUE.stroke_width(2),
    ))?;
    c.draw_series(
        records
            .iter()
            .filter(|r| r.waypoint)
            .map(|r| Circle::new((r.t, r.e), 6, BLACK.stroke_width(2))),
    )?;

    let f_max = records
        .iter()
        .map(|r| r.contact_intensity)
        .fold(0.0, f64::max)
        .max(100.0)
        * 1.1;
    let mut c = ChartBuilder::on(&panels[1])
        .margin(10)
        .x_label_area_size(30)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_max, 0.0..f_max)?;
    c.configure_mesh()
        .y_desc("contact intensity [raw]")
        .x_desc("t [s]")
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    shade(&mut c, records, f_max)?;
    c.draw_series(LineSeries::new(
        records.iter().map(|r| (r.t, r.contact_intensity)),
        RGBColor(200, 120, 0).stroke_width(2),
    ))?;

    let mut c = ChartBuilder::on(&panels[2])
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_max, 0.0..MAX_DISTANCE_SHOWN)?;
    c.configure_mesh()
        .y_desc("closest obstacle [m]")
        .x_desc("t [s]")
        .light_line_style(WHITE.mix(0.0))
        .draw()?;
    shade(&mut c, records, MAX_DISTANCE_SHOWN)?;
    // Perceived distance: gaps where nothing is in view (as in the paper).
    let mut segment: Vec<(f64, f64)> = Vec::new();
    let mut segments = Vec::new();
    for r in records {
        if r.obstacle_distance.is_finite() && r.obstacle_distance <= MAX_DISTANCE_SHOWN {
            segment.push((r.t, r.obstacle_distance));
        } else if !segment.is_empty() {
            segments.push(std::mem::take(&mut segment));
        }
    }
    if !segment.is_empty() {
        segments.push(segment);
    }
    for s in &segments {
        c.draw_series(LineSeries::new(s.iter().copied(), BLACK.stroke_width(2)))?;
        for p in [s.first(), s.last()].into_iter().flatten() {
            c.draw_series(std::iter::once(Circle::new(*p, 4, BLUE.filled())))?;
        }
    }
    // Ground truth for reference, thin grey.
    c.draw_series(LineSeries::new(
        records
            .iter()
            .filter(|r| r.ring_distance <= MAX_DISTANCE_SHOWN)
            .map(|r| (r.t, r.ring_distance)),
        RGBColor(150, 150, 150).stroke_width(1),
    ))?;
    if let Some(d) = d_bar {
        c.draw_series(DashedLineSeries::new(
            [(0.0, d), (t_max, d)],
            10,
            6,
            RED.stroke_width(2),
        ))?;
    }
    Ok(())
}
