//! Figures (plotters): medians with min–max error bars, one line per series, written as SVG
//! and PNG. Text uses the embedded DejaVu Sans (assets/, Bitstream Vera licence), so no system
//! fonts are needed. Log axes plot log10 of the values with ticks labelled in the values.

use std::path::Path;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use crate::render::image::Image;

static FONT: Once = Once::new();

fn register() {
    FONT.call_once(|| {
        // The bytes are a valid TrueType font (a test draws with it).
        let _ = register_font("sans-serif", FontStyle::Normal, include_bytes!("../../assets/DejaVuSans.ttf"));
    });
}

/// One series: (x, y median, y min, y max) points.
#[derive(Debug, Clone)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64, f64, f64)>,
    /// Join the points with a line (else markers only).
    pub line: bool,
}

#[derive(Debug, Clone)]
pub struct Figure {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub log_x: bool,
    pub log_y: bool,
    pub series: Vec<Series>,
}

const SIZE: (u32, u32) = (900, 560);

/// Writes `stem.svg` and `stem.png`, each whole or not at all (drawn in memory, then
/// `io::atomic`).
pub fn write(stem: &Path, figure: &Figure) -> Result<(), String> {
    register();
    let svg = stem.with_extension("svg");
    let png = stem.with_extension("png");
    let mut text = String::new();
    draw(SVGBackend::with_string(&mut text, SIZE).into_drawing_area(), figure)
        .map_err(|e| format!("{}: {e}", svg.display()))?;
    crate::io::atomic::write(&svg, text).map_err(|e| format!("{}: {e}", svg.display()))?;
    let mut rgb = vec![0; 3 * SIZE.0 as usize * SIZE.1 as usize];
    draw(BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area(), figure)
        .map_err(|e| format!("{}: {e}", png.display()))?;
    Image { width: SIZE.0, height: SIZE.1, rgb }.write_png(&png).map_err(|e| e.to_string())
}

fn axis(v: f64, log: bool) -> f64 {
    if log {
        v.log10()
    } else {
        v
    }
}

/// The plotted range of values (log10 for a log axis), padded by 5 %.
fn range(values: impl Iterator<Item = f64>, log: bool) -> std::ops::Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && (!log || *v > 0.0))
        .map(|v| axis(v, log))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 * lo.abs().max(1.0) };
    let lo = if !log && lo >= 0.0 { (lo - pad).max(0.0) } else { lo - pad };
    lo..hi + pad
}

/// A tick label: the value (on a log axis, 10^v rounded to two significant digits).
fn tick(v: f64, log: bool) -> String {
    if !log {
        return super::table::fmt_num(v);
    }
    let x = 10f64.powf(v);
    let unit = 10f64.powf(x.log10().floor() - 1.0);
    super::table::fmt_num((x / unit).round() * unit)
}

fn draw<DB: DrawingBackend>(root: DrawingArea<DB, Shift>, f: &Figure) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE)?;
    let points = || f.series.iter().flat_map(|s| s.points.iter());
    let xr = range(points().map(|p| p.0), f.log_x);
    let yr = range(points().flat_map(|p| [p.1, p.2, p.3]), f.log_y);
    let mut chart = ChartBuilder::on(&root)
        .caption(&f.title, ("sans-serif", 22))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(xr, yr)?;
    let (log_x, log_y) = (f.log_x, f.log_y);
    chart
        .configure_mesh()
        .x_desc(&f.x_label)
        .y_desc(&f.y_label)
        .x_label_formatter(&|v| tick(*v, log_x))
        .y_label_formatter(&|v| tick(*v, log_y))
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .draw()?;
    for (i, s) in f.series.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let pts: Vec<(f64, f64, f64, f64)> = s
            .points
            .iter()
            .filter(|p| (!log_x || p.0 > 0.0) && (!log_y || p.2 > 0.0))
            .map(|&(x, y, lo, hi)| (axis(x, log_x), axis(y, log_y), axis(lo, log_y), axis(hi, log_y)))
            .collect();
        let style = ShapeStyle::from(&color).stroke_width(2);
        let series = if s.line {
            chart.draw_series(LineSeries::new(pts.iter().map(|p| (p.0, p.1)), style))?
        } else {
            chart.draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 4, style.filled())))?
        };
        series.label(&s.name).legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        chart.draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 3, style.filled())))?;
        chart.draw_series(
            pts.iter().filter(|p| p.2 < p.3).map(|p| ErrorBar::new_vertical(p.0, p.2, p.1, p.3, style, 8)),
        )?;
    }
    if f.series.len() > 1 || f.series.iter().any(|s| !s.name.is_empty()) {
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 14))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()
}
