//! # demo-score-plot
//!
//! The few charts demo-score draws (histograms with a threshold line, line
//! charts with marked points, bar charts with intervals, trajectories over
//! time), each written as PNG and SVG beside each other. The font (DejaVu
//! Sans, see `assets/DejaVuSans-LICENSE.txt`) is compiled in, so plots render
//! the same on any machine with no system font packages.
//!
//! ```
//! use demo_score_plot::{write_histogram, Histogram};
//!
//! let dir = std::env::temp_dir().join(format!("plot-doc-{}", std::process::id()));
//! std::fs::create_dir_all(&dir).unwrap();
//! write_histogram(
//!     &dir.join("scores"),
//!     &Histogram {
//!         title: "Demo scores",
//!         x_label: "score",
//!         groups: vec![("wide".into(), vec![0.7, 0.8, 0.75]), ("narrow".into(), vec![0.2, 0.3])],
//!         bins: 10,
//!         range: (0.0, 1.0),
//!         vline: Some(("γ = 0.5".into(), 0.5)),
//!     },
//! )
//! .unwrap();
//! assert!(dir.join("scores.png").exists() && dir.join("scores.svg").exists());
//! # std::fs::remove_dir_all(&dir).unwrap();
//! ```

#![warn(missing_docs)]

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;

static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
static REGISTER: Once = Once::new();

fn register_font() {
    REGISTER.call_once(|| {
        // The bundled font is valid; a failure here would only lose text.
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// Colours for series, in order (colour-blind-friendly Okabe–Ito palette).
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(240, 228, 66),
    RGBColor(0, 0, 0),
];

pub mod html;

/// What a chart writer returns: the drawing error as text.
pub type PlotResult = Result<(), String>;

/// A histogram of several groups of values (bars side by side per bin), with an
/// optional labelled vertical line (the threshold γ).
pub struct Histogram<'a> {
    /// Chart title.
    pub title: &'a str,
    /// Label of the x axis.
    pub x_label: &'a str,
    /// One histogram per group (name, values), overlaid.
    pub groups: Vec<(String, Vec<f32>)>,
    /// Bins over `range`.
    pub bins: usize,
    /// The x range binned.
    pub range: (f32, f32),
    /// A labelled vertical line (e.g. γ), if any.
    pub vline: Option<(String, f32)>,
}

/// A line chart of named series, with an optional marked point per series.
pub struct LineChart<'a> {
    /// Chart title.
    pub title: &'a str,
    /// Label of the x axis.
    pub x_label: &'a str,
    /// Label of the y axis.
    pub y_label: &'a str,
    /// Named series of (x, y) points.
    pub series: Vec<(String, Vec<(f64, f64)>)>,
    /// One marked point per series (e.g. its best epoch).
    pub marks: Vec<(f64, f64)>,
}

/// Bars with an error interval each (success rates with confidence intervals).
pub struct BarChart<'a> {
    /// Chart title.
    pub title: &'a str,
    /// Label of the y axis.
    pub y_label: &'a str,
    /// (label, value, interval low, interval high).
    pub bars: Vec<(String, f64, f64, f64)>,
    /// The y range shown.
    pub y_range: (f64, f64),
}

/// One trajectory: (x, y) points.
pub type Trajectory = Vec<(f64, f64)>;

/// Many trajectories per class, one colour per class (e.g. successful vs
/// failed rollouts), one legend entry per class.
pub struct Trajectories<'a> {
    /// Chart title.
    pub title: &'a str,
    /// Label of the x axis.
    pub x_label: &'a str,
    /// Label of the y axis.
    pub y_label: &'a str,
    /// (class name, trajectories of (x, y) points).
    pub classes: Vec<(String, Vec<Trajectory>)>,
}

/// Write `stem.png` and `stem.svg`: bars with their intervals.
pub fn write_bar_chart(stem: &Path, c: &BarChart) -> PlotResult {
    register_font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    draw_bars(BitMapBackend::new(&png, (900, 520)).into_drawing_area(), c)?;
    draw_bars(SVGBackend::new(&svg, (900, 520)).into_drawing_area(), c)
}

/// Write `stem.png` and `stem.svg`: trajectories coloured by class.
pub fn write_trajectories(stem: &Path, c: &Trajectories) -> PlotResult {
    register_font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    draw_trajectories(BitMapBackend::new(&png, (700, 440)).into_drawing_area(), c)?;
    draw_trajectories(SVGBackend::new(&svg, (700, 440)).into_drawing_area(), c)
}

fn draw_bars<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, c: &BarChart) -> PlotResult {
    root.fill(&WHITE).map_err(err)?;
    let n = c.bars.len().max(1);
    let labels: Vec<String> = c.bars.iter().map(|b| b.0.clone()).collect();
    let mut chart = ChartBuilder::on(&root)
        .caption(c.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(60)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..n as f64, c.y_range.0..c.y_range.1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(n * 2 + 1)
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            if (x - x.floor() - 0.5).abs() < 0.01 {
                labels.get(i).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc(c.y_label)
        .label_style(("sans-serif", 13))
        // Many bars: smaller bar names, so neighbours do not overlap.
        .x_label_style(("sans-serif", (13 * 9 / n.max(9)).max(8) as u32))
        .axis_desc_style(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    for (i, (_, v, lo, hi)) in c.bars.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        let x = i as f64;
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x + 0.15, c.y_range.0), (x + 0.85, *v)],
                color.mix(0.8).filled(),
            )))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(x + 0.5, *lo), (x + 0.5, *hi)],
                BLACK.stroke_width(2),
            )))
            .map_err(err)?;
        for y in [*lo, *hi] {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x + 0.4, y), (x + 0.6, y)],
                    BLACK.stroke_width(2),
                )))
                .map_err(err)?;
        }
    }
    root.present().map_err(err)
}

fn draw_trajectories<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    c: &Trajectories,
) -> PlotResult {
    root.fill(&WHITE).map_err(err)?;
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in c.classes.iter().flat_map(|(_, t)| t.iter().flatten()) {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = ((y1 - y0) * 0.08).max(1e-6);
    let mut chart = ChartBuilder::on(&root)
        .caption(c.title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(x0..x1.max(x0 + 1.0), (y0 - pad)..(y1 + pad))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(c.x_label)
        .y_desc(c.y_label)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    for (i, (name, trajs)) in c.classes.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        for (k, t) in trajs.iter().enumerate() {
            let s = chart
                .draw_series(LineSeries::new(
                    t.iter().copied(),
                    color.mix(0.45).stroke_width(1),
                ))
                .map_err(err)?;
            if k == 0 {
                s.label(format!("{name} ({})", trajs.len()))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 14, y)], color.stroke_width(3))
                    });
            }
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

/// Write `<stem>.png` and `<stem>.svg`.
pub fn write_histogram(stem: &Path, h: &Histogram) -> PlotResult {
    register_font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    draw_histogram(BitMapBackend::new(&png, (900, 520)).into_drawing_area(), h)?;
    draw_histogram(SVGBackend::new(&svg, (900, 520)).into_drawing_area(), h)
}

/// Write `stem.png` and `stem.svg`: the series as lines, marks as points.
pub fn write_line_chart(stem: &Path, c: &LineChart) -> PlotResult {
    register_font();
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    draw_lines(BitMapBackend::new(&png, (900, 520)).into_drawing_area(), c)?;
    draw_lines(SVGBackend::new(&svg, (900, 520)).into_drawing_area(), c)
}

fn err<E: std::fmt::Display>(e: E) -> String {
    e.to_string()
}

fn draw_histogram<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, h: &Histogram) -> PlotResult {
    root.fill(&WHITE).map_err(err)?;
    let bins = h.bins.max(1);
    let (lo, hi) = (
        h.range.0,
        if h.range.1 > h.range.0 {
            h.range.1
        } else {
            h.range.0 + 1.0
        },
    );
    let width = (hi - lo) / bins as f32;
    let counts: Vec<Vec<usize>> = h
        .groups
        .iter()
        .map(|(_, v)| {
            let mut c = vec![0usize; bins];
            for &x in v {
                let b = (((x - lo) / width).floor().max(0.0) as usize).min(bins - 1);
                c[b] += 1;
            }
            c
        })
        .collect();
    let ymax = counts.iter().flatten().copied().max().unwrap_or(1).max(1) as f32 * 1.15;
    let mut chart = ChartBuilder::on(&root)
        .caption(h.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(55)
        .build_cartesian_2d(lo..hi, 0f32..ymax)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(h.x_label)
        .y_desc("count")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    let groups = h.groups.len().max(1) as f32;
    for (g, ((name, _), c)) in h.groups.iter().zip(&counts).enumerate() {
        let color = PALETTE[g % PALETTE.len()];
        let bars = c.iter().enumerate().map(move |(b, &n)| {
            let x0 = lo + b as f32 * width + width * g as f32 / groups;
            let x1 = x0 + width / groups * 0.9;
            Rectangle::new([(x0, 0.0), (x1, n as f32)], color.mix(0.85).filled())
        });
        chart
            .draw_series(bars)
            .map_err(err)?
            .label(name.as_str())
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 12, y + 6)], color.filled()));
    }
    if let Some((label, x)) = &h.vline {
        let x = *x;
        chart
            .draw_series(LineSeries::new(
                vec![(x, 0.0), (x, ymax)],
                BLACK.stroke_width(2),
            ))
            .map_err(err)?
            .label(label.as_str())
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 14, y)], BLACK.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

fn draw_lines<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, c: &LineChart) -> PlotResult {
    root.fill(&WHITE).map_err(err)?;
    let pts = c.series.iter().flat_map(|(_, s)| s.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for &(x, y) in pts {
        if y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if !x0.is_finite() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    let pad = ((y1 - y0) * 0.08).max(1e-6);
    let mut chart = ChartBuilder::on(&root)
        .caption(c.title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(x0..x1.max(x0 + 1.0), (y0 - pad)..(y1 + pad))
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc(c.x_label)
        .y_desc(c.y_label)
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    for (i, (name, s)) in c.series.iter().enumerate() {
        let color = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(LineSeries::new(s.iter().copied(), color.stroke_width(2)))
            .map_err(err)?
            .label(name.as_str())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 14, y)], color.stroke_width(2))
            });
        if let Some(&m) = c.marks.get(i) {
            chart
                .draw_series(std::iter::once(Circle::new(m, 5, color.filled())))
                .map_err(err)?;
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(err)?;
    root.present().map_err(err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_png_and_svg() {
        let dir = std::env::temp_dir().join(format!("demo-score-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let h = Histogram {
            title: "scores",
            x_label: "score",
            groups: vec![("a".into(), vec![0.1, 0.2, 0.8]), ("b".into(), vec![0.5])],
            bins: 10,
            range: (0.0, 1.0),
            vline: Some(("γ".into(), 0.4)),
        };
        write_histogram(&dir.join("hist"), &h).unwrap();
        let c = LineChart {
            title: "loss",
            x_label: "epoch",
            y_label: "BCE",
            series: vec![("c0".into(), vec![(0.0, 0.7), (1.0, 0.5)])],
            marks: vec![(1.0, 0.5)],
        };
        write_line_chart(&dir.join("loss"), &c).unwrap();
        let b = BarChart {
            title: "success",
            y_label: "rate",
            bars: vec![
                ("base".into(), 0.3, 0.2, 0.4),
                ("ours".into(), 0.9, 0.85, 0.95),
            ],
            y_range: (0.0, 1.0),
        };
        write_bar_chart(&dir.join("bars"), &b).unwrap();
        let t = Trajectories {
            title: "pc1",
            x_label: "step",
            y_label: "PC1",
            classes: vec![
                ("ok".into(), vec![vec![(0.0, 1.0), (1.0, 2.0)]]),
                ("fail".into(), vec![]),
            ],
        };
        write_trajectories(&dir.join("traj"), &t).unwrap();
        for f in [
            "hist.png", "hist.svg", "loss.png", "loss.svg", "bars.png", "bars.svg", "traj.png",
            "traj.svg",
        ] {
            assert!(
                std::fs::metadata(dir.join(f)).unwrap().len() > 1000,
                "{f} is empty"
            );
        }
        let svg = std::fs::read_to_string(dir.join("hist.svg")).unwrap();
        assert!(svg.contains("scores"), "title text in the SVG");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
