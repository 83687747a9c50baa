//! Time-series figures as SVG: stacked panels sharing one time axis, as in the paper's
//! Figures 12, 13, 15 and 16, and a reader for the run trace CSV that feeds them.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{bail, Context, Result};
use plotters::prelude::*;

/// One line on a panel.
pub struct Series {
    /// Legend text.
    pub label: String,
    /// (x, y) points in x order.
    pub points: Vec<(f64, f64)>,
}

impl Series {
    /// A series from parallel x and y slices.
    pub fn from_xy(label: &str, x: &[f64], y: &[f64]) -> Self {
        Self {
            label: label.to_string(),
            points: x.iter().copied().zip(y.iter().copied()).collect(),
        }
    }
}

/// One panel: a y axis and its lines.
pub struct Panel {
    /// Y-axis label, with its unit.
    pub y_label: String,
    /// Lines drawn on this panel.
    pub series: Vec<Series>,
}

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(23, 190, 207),
];

/// Writes stacked panels sharing the x axis over `x_range` to an SVG file.
pub fn write_panels(
    path: &Path,
    title: &str,
    x_label: &str,
    x_range: (f64, f64),
    panels: &[Panel],
) -> Result<()> {
    if panels.is_empty() {
        bail!("figure {}: no panels to draw", path.display());
    }
    let height = 60 + 220 * panels.len() as u32;
    let root = SVGBackend::new(path, (900, height)).into_drawing_area();
    root.fill(&WHITE)?;
    let root = root.titled(title, ("sans-serif", 20))?;
    let areas = root.split_evenly((panels.len(), 1));
    for (i, (area, panel)) in areas.iter().zip(panels).enumerate() {
        let (y0, y1) = y_range(panel, x_range);
        let mut chart = ChartBuilder::on(area)
            .margin(8)
            .x_label_area_size(if i + 1 == panels.len() { 36 } else { 20 })
            .y_label_area_size(64)
            .build_cartesian_2d(x_range.0..x_range.1, y0..y1)?;
        chart
            .configure_mesh()
            .x_desc(if i + 1 == panels.len() { x_label } else { "" })
            .y_desc(panel.y_label.as_str())
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        for (k, s) in panel.series.iter().enumerate() {
            let color = PALETTE[k % PALETTE.len()];
            let pts = s
                .points
                .iter()
                .copied()
                .filter(|(x, _)| *x >= x_range.0 && *x <= x_range.1);
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))?
                .label(s.label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    root.present()
        .with_context(|| format!("writing figure {}", path.display()))?;
    Ok(())
}

fn y_range(panel: &Panel, x_range: (f64, f64)) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for s in &panel.series {
        for &(x, y) in &s.points {
            if x >= x_range.0 && x <= x_range.1 && y.is_finite() {
                lo = lo.min(y);
                hi = hi.max(y);
            }
        }
    }
    if !lo.is_finite() || !hi.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-6);
    (lo - pad, hi + pad)
}

/// A trace CSV read into numeric columns. The `mode` column (EV, HEV, REGEN) is read as
/// 0, 1, 2.
pub struct Trace {
    index: HashMap<String, usize>,
    columns: Vec<Vec<f64>>,
}

impl Trace {
    /// Reads a trace CSV written by a run.
    pub fn read_csv(path: &Path) -> Result<Self> {
        let file = path.display().to_string();
        let text =
            std::fs::read_to_string(path).with_context(|| format!("opening trace {file}"))?;
        let mut rows = hil_common::csv::rows(&text, &file);
        let header = rows
            .next()
            .with_context(|| format!("reading the header of {file}: no header row"))??;
        let headers = header.fields();
        let index: HashMap<String, usize> = headers
            .iter()
            .enumerate()
            .map(|(i, h)| (h.to_string(), i))
            .collect();
        let mut columns = vec![Vec::new(); headers.len()];
        for rec in rows {
            let rec = rec?;
            if rec.len() != headers.len() {
                bail!(
                    "{file}: row {}: {} fields, the header has {}",
                    rec.line(),
                    rec.len(),
                    headers.len()
                );
            }
            for (i, field) in rec.fields().iter().enumerate() {
                let v = match field.as_str() {
                    "EV" => 0.0,
                    "HEV" => 1.0,
                    "REGEN" => 2.0,
                    f => f.parse::<f64>().with_context(|| {
                        format!(
                            "{file}: row {}, column '{}': '{}' is not a number",
                            rec.line(),
                            &headers[i],
                            f
                        )
                    })?,
                };
                columns[i].push(v);
            }
        }
        Ok(Self { index, columns })
    }

    /// The column named `name`.
    pub fn col(&self, name: &str) -> Result<&[f64]> {
        match self.index.get(name) {
            Some(&i) => Ok(&self.columns[i]),
            None => bail!("trace has no column '{name}'"),
        }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.columns.first().map_or(0, Vec::len)
    }

    /// True when the trace has no rows.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}
