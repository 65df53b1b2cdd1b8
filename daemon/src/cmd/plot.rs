//! `wifiloc plot`: floor plans with walls, doors, APs and fixes, or an error CDF, as SVG
//! (plotters' SVG backend).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use plotters::prelude::*;
use serde::Deserialize;

use super::eval::{load_map, write_atomic};

/// `wifiloc plot` arguments.
#[derive(Debug, clap::Args)]
pub struct PlotArgs {
    /// osmAG map to draw (walls, doors, and its AP nodes).
    #[arg(long)]
    pub map: PathBuf,
    /// Second map whose AP nodes are drawn too (e.g. estimated APs vs the map's known ones);
    /// APs sharing a BSSID are joined by a line.
    #[arg(long)]
    pub aps: Option<PathBuf>,
    /// Fixes as written by `wifiloc eval --fixes` (true vs estimated, joined by error lines).
    #[arg(long)]
    pub fixes: Option<PathBuf>,
    /// Output SVG file.
    #[arg(long)]
    pub out: PathBuf,
    /// Level to draw (default: the lowest).
    #[arg(long)]
    pub level: Option<i32>,
    /// Draw the CDF of the fixes' errors instead of a floor plan.
    #[arg(long)]
    pub cdf: bool,
}

#[derive(Debug, Deserialize)]
struct FixLine {
    id: i64,
    err_m: Option<f64>,
    true_level: i32,
    true_xy: [f64; 2],
    xy: Option<[f64; 2]>,
}

fn read_fixes(path: &Path) -> anyhow::Result<Vec<FixLine>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read fixes file {}", path.display()))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        out.push(serde_json::from_str(line).with_context(|| {
            format!(
                "{}: line {}: expected a JSON object as `wifiloc eval --fixes` writes",
                path.display(),
                i + 1
            )
        })?);
    }
    Ok(out)
}

fn plot_err(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::anyhow!("plotting failed: {e}")
}

fn draw_cdf(fixes: &[FixLine], svg: &mut String) -> anyhow::Result<()> {
    let mut e: Vec<f64> = fixes.iter().filter_map(|f| f.err_m).collect();
    if e.is_empty() {
        anyhow::bail!("no fixes with an error to plot");
    }
    e.sort_by(f64::total_cmp);
    let max = e[e.len() - 1].max(1.0) * 1.05;
    let root = SVGBackend::with_string(svg, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(plot_err)?;
    let mut chart = ChartBuilder::on(&root)
        .caption("Localization error CDF", ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(0.0..max, 0.0..1.0)
        .map_err(plot_err)?;
    chart
        .configure_mesh()
        .x_desc("error (m)")
        .y_desc("fraction of points")
        .draw()
        .map_err(plot_err)?;
    let n = e.len() as f64;
    let pts: Vec<(f64, f64)> = e
        .iter()
        .enumerate()
        .flat_map(|(i, &v)| [(v, i as f64 / n), (v, (i + 1) as f64 / n)])
        .collect();
    chart
        .draw_series(LineSeries::new(pts, BLUE.stroke_width(2)))
        .map_err(plot_err)?
        .label(format!("{} fixes", e.len()))
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE));
    chart
        .configure_series_labels()
        .border_style(BLACK)
        .draw()
        .map_err(plot_err)?;
    root.present().map_err(plot_err)?;
    Ok(())
}

/// Runs `wifiloc plot`.
pub fn run(a: PlotArgs) -> anyhow::Result<ExitCode> {
    let fixes = match &a.fixes {
        Some(p) => read_fixes(p)?,
        None => Vec::new(),
    };
    let mut svg = String::new();
    if a.cdf {
        if a.fixes.is_none() {
            anyhow::bail!("--cdf needs --fixes FILE");
        }
        draw_cdf(&fixes, &mut svg)?;
        write_atomic(&a.out, svg.as_bytes())?;
        return Ok(ExitCode::SUCCESS);
    }
    let map = load_map(&a.map)?;
    let level = match a.level {
        Some(l) => l,
        None => *map
            .levels()
            .first()
            .with_context(|| format!("{}: the map has no levels", a.map.display()))?,
    };
    let (lo, hi) = map.bounds(level).with_context(|| {
        format!(
            "{}: no areas on level {level} (levels: {:?})",
            a.map.display(),
            map.levels()
        )
    })?;
    let other = match &a.aps {
        Some(p) => Some(load_map(p)?),
        None => None,
    };
    let pad = 3.0;
    let (w, h) = (hi[0] - lo[0] + 2.0 * pad, hi[1] - lo[1] + 2.0 * pad);
    let px = 1200u32;
    let py = ((f64::from(px) * h / w).round() as u32).clamp(200, 2400);
    {
        let root = SVGBackend::with_string(&mut svg, (px, py + 40)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("{} — level {level}", a.map.display()),
                ("sans-serif", 18),
            )
            .margin(10)
            .build_cartesian_2d((lo[0] - pad)..(hi[0] + pad), (lo[1] - pad)..(hi[1] + pad))
            .map_err(plot_err)?;
        let walls = map.walls_on(level);
        chart
            .draw_series(walls.iter().map(|wl| {
                let c = if wl.exterior {
                    BLACK
                } else {
                    RGBColor(90, 90, 90)
                };
                PathElement::new(
                    vec![(wl.a[0], wl.a[1]), (wl.b[0], wl.b[1])],
                    c.stroke_width(1),
                )
            }))
            .map_err(plot_err)?;
        chart
            .draw_series(map.passages().iter().filter(|p| p.level == level).map(|p| {
                PathElement::new(
                    vec![(p.a[0], p.a[1]), (p.b[0], p.b[1])],
                    GREEN.stroke_width(3),
                )
            }))
            .map_err(plot_err)?;
        let aps: Vec<_> = map
            .access_points()
            .iter()
            .filter(|ap| ap.level == level)
            .collect();
        chart
            .draw_series(
                aps.iter()
                    .map(|ap| TriangleMarker::new((ap.xy[0], ap.xy[1]), 7, BLUE.filled())),
            )
            .map_err(plot_err)?;
        if let Some(o) = &other {
            for ap2 in o.access_points().iter().filter(|ap| ap.level == level) {
                let xy = map.frame().to_local(ap2.lat, ap2.lon);
                chart
                    .draw_series(std::iter::once(TriangleMarker::new(
                        (xy[0], xy[1]),
                        7,
                        MAGENTA.filled(),
                    )))
                    .map_err(plot_err)?;
                if let Some(m) = aps.iter().find(|ap| {
                    ap.bssids
                        .iter()
                        .any(|b| ap2.bssids.iter().any(|c| c.0 == b.0))
                }) {
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            vec![(xy[0], xy[1]), (m.xy[0], m.xy[1])],
                            MAGENTA.stroke_width(1),
                        )))
                        .map_err(plot_err)?;
                }
            }
        }
        for f in fixes.iter().filter(|f| f.true_level == level) {
            let t = (f.true_xy[0], f.true_xy[1]);
            chart
                .draw_series(std::iter::once(Circle::new(t, 4, GREEN.filled())))
                .map_err(plot_err)?;
            if let Some(xy) = f.xy {
                let e = (xy[0], xy[1]);
                chart
                    .draw_series([
                        PathElement::new(vec![t, e], RED.stroke_width(1)),
                        PathElement::new(
                            vec![(e.0 - 0.6, e.1 - 0.6), (e.0 + 0.6, e.1 + 0.6)],
                            RED.stroke_width(2),
                        ),
                        PathElement::new(
                            vec![(e.0 - 0.6, e.1 + 0.6), (e.0 + 0.6, e.1 - 0.6)],
                            RED.stroke_width(2),
                        ),
                    ])
                    .map_err(plot_err)?;
            }
            tracing::trace!(id = f.id, "plotted fix");
        }
        root.present().map_err(plot_err)?;
    }
    write_atomic(&a.out, svg.as_bytes())?;
    Ok(ExitCode::SUCCESS)
}
