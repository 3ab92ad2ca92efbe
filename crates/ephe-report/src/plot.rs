//! Figures, each written as SVG and PNG (plotters; the PNG's text uses the bundled
//! DejaVu Sans, so no system font is needed): line charts with bands, stacked panels, bars
//! with intervals, strip plots, and the palette they share.

use crate::{Error, Result};
use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::path::{Path, PathBuf};

/// DejaVu Sans (Bitstream Vera licence, `assets/DejaVuSans-LICENSE.txt`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Registers the bundled font under "sans-serif". [`save`] calls it (once per process), so
/// callers need not; calling it again is harmless.
pub fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    // A second registration of the same bytes is harmless, so the result is ignored.
    ONCE.call_once(|| {
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// The Okabe-Ito palette, distinguishable with every common colour-vision deficiency.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(0, 114, 178),
    RGBColor(213, 94, 0),
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 180, 233),
    RGBColor(0, 0, 0),
    RGBColor(240, 228, 66),
];

/// The second eight colours (Paul Tol's "muted" scheme), drawn dashed (see [`dashed`]).
pub const PALETTE_2: [RGBColor; 8] = [
    RGBColor(136, 34, 85),
    RGBColor(51, 34, 136),
    RGBColor(153, 153, 51),
    RGBColor(204, 102, 119),
    RGBColor(68, 170, 153),
    RGBColor(17, 119, 51),
    RGBColor(221, 204, 119),
    RGBColor(136, 204, 238),
];

/// Colour of series `i`: no two series of a figure share one. The first 16 come from the
/// two palettes; past them, hues step by the golden angle at two lightness levels, so they
/// never repeat either.
pub fn colour(i: usize) -> RGBColor {
    match i {
        0..8 => PALETTE[i],
        8..16 => PALETTE_2[i - 8],
        _ => {
            let hue = ((i - 16) as f64 * 137.507_764_050_037_85) % 360.0;
            let value = if (i - 16).is_multiple_of(2) {
                0.55
            } else {
                0.8
            };
            let c = HSLColor(hue / 360.0, 0.85, value * 0.6).to_rgba();
            RGBColor(c.0, c.1, c.2)
        }
    }
}

/// True for series drawn dashed: those past the first palette's eight, so that a reader
/// tells them apart by line style as well as colour.
pub fn dashed(i: usize) -> bool {
    i >= PALETTE.len()
}

/// Something that draws itself on any plotters backend.
pub trait Figure {
    /// Pixel size (width, height).
    fn size(&self) -> (u32, u32) {
        (1100, 600)
    }
    /// Draws on `root`.
    ///
    /// # Errors
    /// What the backend reports while drawing (a font, a file it writes).
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static;
}

/// Writes `dir/stem.svg` and `dir/stem.png`, each atomically; returns their paths.
///
/// `note` (the config hash, say) is printed small in the bottom-left corner. The SVG goes
/// through [`ephe::files::write_atomically`]; the PNG, which the bitmap backend encodes to a
/// path, is drawn to a temporary file beside it and renamed.
///
/// # Errors
/// [`Error::Draw`] when plotters fails, [`Error::File`] or [`Error::Io`] when a file cannot be
/// written.
pub fn save(figure: &impl Figure, dir: &Path, stem: &str, note: &str) -> Result<Vec<PathBuf>> {
    register_font();
    let size = figure.size();
    let svg = render_svg(figure, note)?;
    let svg_path = dir.join(format!("{stem}.svg"));
    ephe::files::write_atomically(&svg_path, svg.as_bytes(), true)?;
    let png_path = dir.join(format!("{stem}.png"));
    let tmp = dir.join(format!(".{stem}.tmp.png"));
    {
        let root = BitMapBackend::new(&tmp, size).into_drawing_area();
        figure.draw(&root)?;
        draw_note(&root, note)?;
        root.present().map_err(pe)?;
    }
    std::fs::rename(&tmp, &png_path).map_err(|source| Error::Io {
        what: format!("writing {}", png_path.display()),
        source,
    })?;
    Ok(vec![svg_path, png_path])
}

/// Draws `figure` as SVG text in memory, exactly as [`save`] writes its `.svg` file (the
/// same size, styles and corner `note`): what the live page of `ephe serve` shows.
///
/// # Errors
/// [`Error::Draw`] when plotters fails.
pub fn render_svg(figure: &impl Figure, note: &str) -> Result<String> {
    register_font();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, figure.size()).into_drawing_area();
        figure.draw(&root)?;
        draw_note(&root, note)?;
        root.present().map_err(pe)?;
    }
    Ok(svg)
}

fn draw_note<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, note: &str) -> Result<()>
where
    DB::ErrorType: 'static,
{
    if !note.is_empty() {
        let h = root.dim_in_pixel().1 as i32;
        let style = ("sans-serif", 12)
            .into_font()
            .color(&RGBColor(110, 110, 110));
        root.draw(&Text::new(note.to_string(), (6, h - 16), style))
            .map_err(pe)?;
    }
    Ok(())
}

/// Converts a plotters error.
fn pe<E: std::fmt::Display>(e: E) -> Error {
    Error::Draw(e.to_string())
}

/// A line with an optional band (mean +- standard error).
#[derive(Debug, Clone)]
pub struct Series {
    /// Legend label.
    pub label: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// (lower, upper) at each point, drawn as a translucent band.
    pub band: Option<Vec<(f64, f64)>>,
}

/// A line chart of several series, with bands.
#[derive(Debug, Clone)]
pub struct LineChart {
    /// Title.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// The series.
    pub series: Vec<Series>,
}

/// The range of `values` padded by 5 % (a unit range when empty or flat).
fn padded_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.5f64.max(lo.abs() * 0.05)
    };
    (lo - pad, hi + pad)
}

/// Tick label: no decimals on wide ranges, more on narrow ones.
fn tick(v: f64, span: f64) -> String {
    if span >= 20.0 {
        format!("{v:.0}")
    } else if span >= 1.0 {
        format!("{v:.1}")
    } else if span >= 0.02 {
        format!("{v:.3}")
    } else {
        format!("{v:.1e}")
    }
}

/// Width of the legend column beside a chart, at least: it widens for long labels.
const LEGEND_WIDTH: u32 = 200;

/// The legend column's width for these labels (about 8 pixels a character at the
/// legend's font, after the 42-pixel line sample), between 200 and 360 pixels.
fn legend_width<'a>(labels: impl Iterator<Item = &'a str>) -> u32 {
    let longest = labels.map(|l| l.chars().count()).max().unwrap_or(0) as u32;
    (50 + 8 * longest).clamp(LEGEND_WIDTH, 360)
}

/// A dashed horizontal line across a [`LineChart`] (a success threshold), with its legend
/// label; see [`WithThreshold`].
#[derive(Debug, Clone)]
pub struct Threshold {
    /// Legend label.
    pub label: String,
    /// Its y value.
    pub value: f64,
}

/// A line chart with a dashed [`Threshold`] line: the y range includes it.
#[derive(Debug, Clone)]
pub struct WithThreshold<'a> {
    /// The chart.
    pub chart: &'a LineChart,
    /// The line (None: the chart as it is).
    pub threshold: Option<Threshold>,
}

impl Figure for WithThreshold<'_> {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        self.chart.draw_lines(root, self.threshold.as_ref())
    }
}

/// The grey of reference marks and thresholds.
const REFERENCE_GREY: RGBColor = RGBColor(120, 120, 120);

impl Figure for LineChart {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        self.draw_lines(root, None)
    }
}

impl LineChart {
    fn draw_lines<DB: DrawingBackend>(
        &self,
        root: &DrawingArea<DB, Shift>,
        threshold: Option<&Threshold>,
    ) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(pe)?;
        // The legend goes in a column of its own, so it never hides a curve.
        let with_legend = self.series.iter().any(|s| !s.label.is_empty()) || threshold.is_some();
        let (plot_area, legend_area) = if with_legend {
            let w = root.dim_in_pixel().0;
            let labels = self.series.iter().map(|s| s.label.as_str());
            let width = legend_width(labels.chain(threshold.map(|t| t.label.as_str())));
            let (a, b) = root.split_horizontally(w.saturating_sub(width));
            (a, Some(b))
        } else {
            (root.clone(), None)
        };
        let xs = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0));
        let (x0, x1) = padded_range(xs);
        let ys = self.series.iter().flat_map(|s| {
            let band = s.band.iter().flatten().flat_map(|b| [b.0, b.1]);
            s.points.iter().map(|p| p.1).chain(band)
        });
        let ys = ys.chain(threshold.map(|t| t.value));
        let (y0, y1) = padded_range(ys);
        let mut chart = ChartBuilder::on(&plot_area)
            .caption(&self.title, ("sans-serif", 20))
            .margin(14)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(pe)?;
        let (xspan, yspan) = (x1 - x0, y1 - y0);
        chart
            .configure_mesh()
            .x_desc(&self.x_label)
            .y_desc(&self.y_label)
            .x_label_formatter(&|v| tick(*v, xspan))
            .y_label_formatter(&|v| tick(*v, yspan))
            .label_style(("sans-serif", 14))
            .light_line_style(RGBColor(238, 238, 238))
            .draw()
            .map_err(pe)?;
        if let Some(t) = threshold {
            chart
                .draw_series(DashedLineSeries::new(
                    [(x0, t.value), (x1, t.value)],
                    10,
                    6,
                    REFERENCE_GREY.stroke_width(2),
                ))
                .map_err(pe)?;
        }
        for (i, s) in self.series.iter().enumerate() {
            let c = colour(i);
            if let Some(band) = &s.band {
                let mut poly: Vec<(f64, f64)> =
                    s.points.iter().zip(band).map(|(p, b)| (p.0, b.1)).collect();
                poly.extend(s.points.iter().zip(band).rev().map(|(p, b)| (p.0, b.0)));
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.18).filled())))
                    .map_err(pe)?;
            }
        }
        for (i, s) in self.series.iter().enumerate() {
            let c = colour(i);
            // Thick polylines get long miter spikes at sharp turns in the bitmap backend,
            // so dense (noisy) series are drawn one pixel wide.
            let width = if s.points.len() > 300 { 1 } else { 2 };
            if dashed(i) {
                chart
                    .draw_series(DashedLineSeries::new(
                        s.points.iter().copied(),
                        8,
                        5,
                        c.stroke_width(width),
                    ))
                    .map_err(pe)?;
            } else {
                chart
                    .draw_series(LineSeries::new(
                        s.points.iter().copied(),
                        c.stroke_width(width),
                    ))
                    .map_err(pe)?;
            }
            if s.points.len() <= 12 {
                chart
                    .draw_series(s.points.iter().map(|&p| Circle::new(p, 4, c.filled())))
                    .map_err(pe)?;
            }
        }
        if let Some(area) = legend_area {
            let style = ("sans-serif", 15).into_font().color(&BLACK);
            for (i, s) in self
                .series
                .iter()
                .enumerate()
                .filter(|(_, s)| !s.label.is_empty())
            {
                let y = 60 + 26 * i as i32;
                let c = colour(i);
                let sample = vec![(6, y), (34, y)];
                if dashed(i) {
                    area.draw(&DashedPathElement::new(sample, 6, 4, c.stroke_width(3)))
                        .map_err(pe)?;
                } else {
                    area.draw(&PathElement::new(sample, c.stroke_width(3)))
                        .map_err(pe)?;
                }
                area.draw(&Text::new(s.label.clone(), (42, y - 8), style.clone()))
                    .map_err(pe)?;
            }
            if let Some(t) = threshold {
                let y = 60 + 26 * self.series.len() as i32;
                let sample = vec![(6, y), (34, y)];
                area.draw(&DashedPathElement::new(
                    sample,
                    6,
                    4,
                    REFERENCE_GREY.stroke_width(3),
                ))
                .map_err(pe)?;
                area.draw(&Text::new(t.label.clone(), (42, y - 8), style.clone()))
                    .map_err(pe)?;
            }
        }
        Ok(())
    }
}

/// Several line charts stacked vertically, sharing the x axis (trajectories).
#[derive(Debug, Clone)]
pub struct Panels {
    /// Title above the panels.
    pub title: String,
    /// The panels, top to bottom.
    pub panels: Vec<LineChart>,
}

impl Figure for Panels {
    fn size(&self) -> (u32, u32) {
        (1000, 230 * self.panels.len() as u32 + 40)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(pe)?;
        let root = root.titled(&self.title, ("sans-serif", 22)).map_err(pe)?;
        for (area, panel) in root
            .split_evenly((self.panels.len(), 1))
            .iter()
            .zip(&self.panels)
        {
            panel.draw(area)?;
        }
        Ok(())
    }
}

/// The label of category `x` on an axis whose categories sit at 0, 1, 2, ...; empty between.
fn category_label(labels: &[String], x: f64) -> String {
    let i = x.round();
    if (x - i).abs() < 1e-6 && i >= 0.0 {
        labels.get(i as usize).cloned().unwrap_or_default()
    } else {
        String::new()
    }
}

/// Bars with 95 % intervals (success rates).
#[derive(Debug, Clone)]
pub struct BarChart {
    /// Title.
    pub title: String,
    /// Y axis label.
    pub y_label: String,
    /// (label, value, lower, upper) per bar.
    pub bars: Vec<(String, f64, f64, f64)>,
    /// Reference marks (label, value) drawn as dashes beside the bars (the paper's values).
    pub references: Vec<Option<f64>>,
}

impl Figure for BarChart {
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(pe)?;
        let n = self.bars.len() as f64;
        let labels: Vec<String> = self.bars.iter().map(|b| b.0.clone()).collect();
        let mut chart = ChartBuilder::on(root)
            .caption(&self.title, ("sans-serif", 22))
            .margin(16)
            .x_label_area_size(44)
            .y_label_area_size(64)
            .build_cartesian_2d(-0.5..n - 0.5, 0.0..1.05)
            .map_err(pe)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .y_desc(&self.y_label)
            .x_labels(self.bars.len().max(1))
            .x_label_formatter(&|x| category_label(&labels, *x))
            .label_style(("sans-serif", 15))
            .draw()
            .map_err(pe)?;
        for (i, (_, v, lo, hi)) in self.bars.iter().enumerate() {
            let x = i as f64;
            let c = colour(i);
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x - 0.3, 0.0), (x + 0.3, *v)],
                    c.mix(0.75).filled(),
                )))
                .map_err(pe)?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(x, *lo), (x, *hi)],
                    BLACK.stroke_width(2),
                )))
                .map_err(pe)?;
            for y in [*lo, *hi] {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(x - 0.08, y), (x + 0.08, y)],
                        BLACK.stroke_width(2),
                    )))
                    .map_err(pe)?;
            }
            if let Some(Some(r)) = self.references.get(i) {
                let first = self.references[..i].iter().all(Option::is_none);
                let drawn = chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(x - 0.38, *r), (x + 0.38, *r)],
                        RGBColor(120, 120, 120).stroke_width(3),
                    )))
                    .map_err(pe)?;
                if first {
                    drawn.label("the paper").legend(|(x, y)| {
                        PathElement::new(
                            vec![(x, y), (x + 22, y)],
                            RGBColor(120, 120, 120).stroke_width(3),
                        )
                    });
                }
            }
        }
        if self.references.iter().any(Option::is_some) {
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .label_font(("sans-serif", 15))
                .draw()
                .map_err(pe)?;
        }
        Ok(())
    }
}

/// One panel per parameter, the values of each group as a column of points (Fig. 5).
#[derive(Debug, Clone)]
pub struct StripPanels {
    /// Title.
    pub title: String,
    /// Group labels (methods).
    pub groups: Vec<String>,
    /// Per parameter: its name and, per group, its values.
    pub panels: Vec<(String, Vec<Vec<f64>>)>,
}

impl Figure for StripPanels {
    fn size(&self) -> (u32, u32) {
        let cols = 4.min(self.panels.len().max(1)) as u32;
        let rows = self.panels.len().div_ceil(4).max(1) as u32;
        (300 * cols, 270 * rows + 40)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<()>
    where
        DB::ErrorType: 'static,
    {
        root.fill(&WHITE).map_err(pe)?;
        let root = root.titled(&self.title, ("sans-serif", 22)).map_err(pe)?;
        let cols = 4.min(self.panels.len().max(1));
        let rows = self.panels.len().div_ceil(4).max(1);
        let g = self.groups.len() as f64;
        for (area, (name, groups)) in root.split_evenly((rows, cols)).iter().zip(&self.panels) {
            let (y0, y1) = padded_range(groups.iter().flatten().copied());
            let labels = self.groups.clone();
            let mut chart = ChartBuilder::on(area)
                .caption(name, ("sans-serif", 16))
                .margin(8)
                .x_label_area_size(28)
                .y_label_area_size(56)
                .build_cartesian_2d(-0.5..g - 0.5, y0..y1)
                .map_err(pe)?;
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(self.groups.len().max(1))
                .x_label_formatter(&|x| category_label(&labels, *x))
                .label_style(("sans-serif", 12))
                .draw()
                .map_err(pe)?;
            for (gi, values) in groups.iter().enumerate() {
                let c = colour(gi);
                let n = values.len().max(1) as f64;
                // Deterministic horizontal spread so that equal values stay visible.
                let pts = values
                    .iter()
                    .enumerate()
                    .map(move |(k, v)| (gi as f64 - 0.25 + 0.5 * (k as f64 + 0.5) / n, *v));
                chart
                    .draw_series(pts.map(|p| Circle::new(p, 4, c.mix(0.8).filled())))
                    .map_err(pe)?;
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_colour_repeats_within_forty_series() {
        let colours: Vec<(u8, u8, u8)> = (0..40)
            .map(|i| {
                let c = colour(i);
                (c.0, c.1, c.2)
            })
            .collect();
        let distinct: std::collections::BTreeSet<_> = colours.iter().collect();
        assert_eq!(distinct.len(), colours.len(), "{colours:?}");
        // The first eight solid, the rest dashed.
        assert!((0..8).all(|i| !dashed(i)) && (8..40).all(dashed));
    }
}
