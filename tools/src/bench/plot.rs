//! SVG percentile plot: latency against percentile on a "number of nines" axis.
//!
//! The horizontal coordinate of quantile q is n = -log10(1 - q): 0 is the minimum side, 1 is
//! p90, 2 is p99, 3 is p99.9 and so on, so the tail gets as much room as the body. Each curve
//! stops at the quantile its sample count can still resolve, n_max = log10(count). The vertical
//! axis is latency in microseconds on a log scale.

use std::path::Path;

use anyhow::{anyhow, Context, Result};
use hdrhistogram::Histogram;
use plotters::prelude::*;

/// One curve of the plot.
pub struct Curve<'a> {
    /// Legend label.
    pub label: String,
    /// Values in ns.
    pub hist: &'a Histogram<u64>,
}

/// (nines, microseconds) points of a histogram's percentile curve.
pub fn percentile_points(h: &Histogram<u64>) -> Vec<(f64, f64)> {
    if h.is_empty() {
        return Vec::new();
    }
    let n_max = (h.len() as f64).log10().max(0.0);
    let step = 0.02;
    let mut pts = Vec::new();
    let mut n = 0.0;
    while n <= n_max + 1e-9 {
        let q = 1.0 - 10f64.powf(-n);
        pts.push((n, h.value_at_quantile(q) as f64 / 1e3));
        n += step;
    }
    pts.push((n_max, h.max() as f64 / 1e3));
    pts
}

fn nines_label(n: &f64) -> String {
    let k = n.round() as i32;
    if (n - k as f64).abs() > 1e-6 {
        return String::new();
    }
    match k {
        0 => "0%".into(),
        1 => "90%".into(),
        k => format!("99.{}%", "9".repeat((k - 2) as usize)).replace("99.%", "99%"),
    }
}

/// Writes the plot of `curves` to `path` with `title`.
pub fn write_svg(path: &Path, title: &str, curves: &[Curve]) -> Result<()> {
    let series: Vec<(String, Vec<(f64, f64)>)> = curves
        .iter()
        .map(|c| (c.label.clone(), percentile_points(c.hist)))
        .filter(|(_, p)| !p.is_empty())
        .collect();
    let x_max = series
        .iter()
        .flat_map(|(_, p)| p.iter().map(|(x, _)| *x))
        .fold(1.0f64, f64::max)
        .ceil();
    let (y_lo, y_hi) = series
        .iter()
        .flat_map(|(_, p)| p.iter().map(|(_, y)| *y))
        .fold((f64::MAX, 0.0f64), |(lo, hi), y| (lo.min(y), hi.max(y)));
    let (y_lo, y_hi) = if series.is_empty() {
        (0.1, 10.0)
    } else {
        (
            10f64.powf(y_lo.max(1e-3).log10().floor()),
            10f64
                .powf(y_hi.max(1e-3).log10().ceil())
                .max(10f64.powf(y_lo.max(1e-3).log10().floor() + 1.0)),
        )
    };

    let root = SVGBackend::new(path, (1000, 640)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| anyhow!("{e}"))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(16)
        .margin_right(40)
        .x_label_area_size(44)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..x_max, (y_lo..y_hi).log_scale())
        .map_err(|e| anyhow!("{e}"))?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("latency (us)")
        .x_labels((x_max as usize) + 1)
        .x_label_formatter(&nines_label)
        .y_label_formatter(&|v| format!("{v}"))
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    for (i, (label, pts)) in series.into_iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(2)))
            .map_err(|e| anyhow!("{e}"))?
            .label(label)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| anyhow!("{e}"))?;
    root.present()
        .map_err(|e| anyhow!("{e}"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::hist;

    #[test]
    fn nines_axis_labels_name_the_percentiles() {
        assert_eq!(nines_label(&0.0), "0%");
        assert_eq!(nines_label(&1.0), "90%");
        assert_eq!(nines_label(&2.0), "99%");
        assert_eq!(nines_label(&4.0), "99.99%");
        assert_eq!(nines_label(&1.5), "");
    }

    #[test]
    fn curve_ends_where_the_sample_count_stops_resolving() {
        let mut h = hist::new_ns();
        for v in 1..=1000u64 {
            hist::record(&mut h, v * 1000);
        }
        let pts = percentile_points(&h);
        let last = pts.last().unwrap();
        assert!((last.0 - 3.0).abs() < 1e-9);
        assert!((last.1 - 1000.0).abs() < 1.0);
        assert!(pts.windows(2).all(|w| w[1].1 >= w[0].1), "monotone");
    }
}
