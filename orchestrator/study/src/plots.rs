//! The study's figures, drawn with plotters to PNG and SVG from plain data (no study types), so
//! any command can reuse them.
//!
//! Every figure is written twice from the same drawing code: an SVG (rendered to a string) and a
//! PNG (rendered to an RGB buffer and encoded with `png`), each written atomically. Text uses
//! DejaVu Sans embedded in the binary (`orchestrator/assets/`, its licence beside it), so figures
//! look the same on every machine and need no system font.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::{Path, PathBuf};
use thiserror::Error;

#[derive(Debug, Error)]
pub enum PlotError {
    #[error("drawing {what}: {detail}")]
    Draw { what: String, detail: String },
    #[error("writing {path}: {detail}")]
    Write { path: PathBuf, detail: String },
}

type R = Result<(), PlotError>;

fn de<E: std::fmt::Debug>(what: &str) -> impl Fn(E) -> PlotError + '_ {
    move |e| PlotError::Draw {
        what: what.to_string(),
        detail: format!("{e:?}"),
    }
}

/// A figure that can draw itself on any backend.
pub trait Figure {
    fn name(&self) -> &str;
    fn size(&self) -> (u32, u32);
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> R;
}

/// The embedded font of every figure's text (DejaVu Sans; licence in `assets/`).
static FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// Register the embedded font as "sans-serif" once per process (plotters looks fonts up by name).
fn register_font() -> Result<(), PlotError> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Draw {
            what: "the embedded font".into(),
            detail: "DejaVuSans.ttf does not parse as a font".into(),
        })
    }
}

fn write(path: &Path, bytes: &[u8]) -> Result<(), PlotError> {
    copilot_protocol::artifact::write_atomic(path, bytes).map_err(|e| PlotError::Write {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

/// An RGB8 image as PNG bytes.
fn encode_png(rgb: &[u8], (w, h): (u32, u32)) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    let mut enc = png::Encoder::new(&mut out, w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header()?;
    w.write_image_data(rgb)?;
    w.finish()?;
    Ok(out)
}

/// Write `fig` as `<base>.png` and `<base>.svg`; returns both paths.
pub fn save<F: Figure>(fig: &F, base: &Path) -> Result<Vec<PathBuf>, PlotError> {
    register_font()?;
    let svg_path = base.with_extension("svg");
    let png_path = base.with_extension("png");
    let size = fig.size();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        fig.draw(&root)?;
        root.present().map_err(de(fig.name()))?;
    }
    write(&svg_path, svg.as_bytes())?;
    let pixels = (size.0 as usize)
        .checked_mul(size.1 as usize)
        .and_then(|n| n.checked_mul(3))
        .ok_or_else(|| PlotError::Draw {
            what: fig.name().to_string(),
            detail: format!("a {}x{} image is too large", size.0, size.1),
        })?;
    let mut rgb = vec![0u8; pixels];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        fig.draw(&root)?;
        root.present().map_err(de(fig.name()))?;
    }
    let png = encode_png(&rgb, size).map_err(de(fig.name()))?;
    write(&png_path, &png)?;
    Ok(vec![png_path, svg_path])
}

/// A qualitative palette (colour-blind friendly, Okabe-Ito) and its extension.
pub fn palette(i: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(0, 114, 178),
        RGBColor(230, 159, 0),
        RGBColor(0, 158, 115),
        RGBColor(204, 121, 167),
        RGBColor(86, 180, 233),
        RGBColor(213, 94, 0),
        RGBColor(240, 228, 66),
        RGBColor(0, 0, 0),
    ];
    let base = C[i % C.len()];
    if i < C.len() {
        base
    } else {
        // Darken for the second round so 12+ series stay distinct.
        RGBColor(base.0 / 2, base.1 / 2, base.2 / 2)
    }
}

fn finite_range(vals: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = vals
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let lo = lo.min(0.0);
    let hi = if hi <= lo { lo + 1.0 } else { hi };
    let pad = 0.08 * (hi - lo);
    (if lo < 0.0 { lo - pad } else { lo }, hi + pad)
}

/// The label of the group at integer coordinate `x` (empty between groups).
fn group_label(labels: &[String], x: f64) -> String {
    let i = x.round();
    if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < labels.len() {
        labels[i as usize].clone()
    } else {
        String::new()
    }
}

/// One series of a bar panel: a name (legend), one (mean, sd) per group and the individual
/// points drawn over the bar (e.g. one per subject).
#[derive(Debug, Clone)]
pub struct BarSeries {
    pub name: String,
    pub mean_sd: Vec<(f64, f64)>,
    pub points: Vec<Vec<f64>>,
}

#[derive(Debug, Clone)]
pub struct BarPanel {
    pub title: String,
    pub y_label: String,
    pub groups: Vec<String>,
    pub series: Vec<BarSeries>,
}

/// Grouped bars (mean) with error bars (+-1 SD) and individual points, in a grid of panels.
pub struct BarGrid {
    pub name: String,
    pub title: String,
    pub cols: usize,
    pub panels: Vec<BarPanel>,
}

impl Figure for BarGrid {
    fn name(&self) -> &str {
        &self.name
    }
    fn size(&self) -> (u32, u32) {
        let rows = self.panels.len().div_ceil(self.cols.max(1)) as u32;
        (self.cols.max(1) as u32 * 420, rows * 340 + 50)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> R {
        let e = de(&self.name);
        root.fill(&WHITE).map_err(&e)?;
        let root = root.titled(&self.title, ("sans-serif", 24)).map_err(&e)?;
        let rows = self.panels.len().div_ceil(self.cols.max(1));
        let areas = root.split_evenly((rows, self.cols.max(1)));
        for (panel, area) in self.panels.iter().zip(areas.iter()) {
            draw_bar_panel(panel, area).map_err(&e)?;
        }
        Ok(())
    }
}

fn draw_bar_panel<DB: DrawingBackend>(
    p: &BarPanel,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let k = p.groups.len().max(1);
    let ns = p.series.len().max(1);
    let (lo, mut hi) = finite_range(p.series.iter().flat_map(|s| {
        s.mean_sd
            .iter()
            // The mean alone too: with one subject the SD is undefined (NaN).
            .flat_map(|(m, sd)| [*m, m + sd, m - sd])
            .chain(s.points.iter().flatten().copied())
            .collect::<Vec<_>>()
    }));
    if p.series.len() > 1 {
        // Headroom for the legend, so it never covers a bar.
        hi += 0.3 * (hi - lo);
    }
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(55)
        .build_cartesian_2d(-0.5f64..k as f64 - 0.5, lo..hi)?;
    let groups = p.groups.clone();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(k)
        .x_label_formatter(&|x| group_label(&groups, *x))
        .y_desc(&p.y_label)
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 13))
        .draw()?;
    let width = 0.8 / ns as f64;
    for (si, s) in p.series.iter().enumerate() {
        let color = palette(si);
        let off = -0.4 + width * (si as f64 + 0.5);
        let bars = s
            .mean_sd
            .iter()
            .enumerate()
            .filter(|(_, (m, _))| m.is_finite());
        chart
            .draw_series(bars.clone().map(|(g, (m, _))| {
                let x = g as f64 + off;
                Rectangle::new(
                    [(x - width * 0.45, 0.0), (x + width * 0.45, *m)],
                    color.mix(0.55).filled(),
                )
            }))?
            .label(&s.name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
        let cap = width * 0.2;
        for (g, (m, sd)) in bars.filter(|(_, (_, sd))| sd.is_finite()) {
            let x = g as f64 + off;
            let (a, b) = (m - sd, m + sd);
            for path in [
                vec![(x, a), (x, b)],
                vec![(x - cap, a), (x + cap, a)],
                vec![(x - cap, b), (x + cap, b)],
            ] {
                chart.draw_series(std::iter::once(PathElement::new(
                    path,
                    BLACK.stroke_width(1),
                )))?;
            }
        }
        for (g, pts) in s.points.iter().enumerate() {
            let x = g as f64 + off;
            chart.draw_series(
                pts.iter()
                    .filter(|v| v.is_finite())
                    .map(|v| Circle::new((x, *v), 2, BLACK.mix(0.6).filled())),
            )?;
        }
    }
    if p.series.len() > 1 {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 12))
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    Ok(())
}

/// A square matrix of p-values.
#[derive(Debug, Clone)]
pub struct Heatmap {
    pub title: String,
    pub labels: Vec<String>,
    pub values: Vec<Vec<Option<f64>>>,
}

/// p-value matrices in a grid of panels: colour by -log10(p), value printed in each cell.
pub struct HeatmapGrid {
    pub name: String,
    pub title: String,
    pub cols: usize,
    pub panels: Vec<Heatmap>,
}

/// White at p >= 0.05 ramping to dark blue at p <= 1e-4.
fn p_colour(p: Option<f64>) -> RGBColor {
    match p {
        None => RGBColor(220, 220, 220),
        Some(p) if p >= 0.05 => RGBColor(250, 250, 250),
        Some(p) => {
            let t = ((-p.max(1e-4).log10() - 1.301) / (4.0 - 1.301)).clamp(0.0, 1.0);
            let lerp = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
            RGBColor(lerp(198.0, 8.0), lerp(219.0, 48.0), lerp(239.0, 107.0))
        }
    }
}

impl Figure for HeatmapGrid {
    fn name(&self) -> &str {
        &self.name
    }
    fn size(&self) -> (u32, u32) {
        let rows = self.panels.len().div_ceil(self.cols.max(1)) as u32;
        (self.cols.max(1) as u32 * 440, rows * 420 + 80)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> R {
        let e = de(&self.name);
        root.fill(&WHITE).map_err(&e)?;
        let (body, foot) = root.split_vertically(root.dim_in_pixel().1.saturating_sub(30));
        foot.draw_text(
            "Wilcoxon signed-rank p-values across subjects (two-sided, SciPy defaults). White: p >= 0.05; blue, darker = smaller p; grey: undefined.",
            &("sans-serif", 13).into_text_style(&foot),
            (10, 8),
        )
        .map_err(&e)?;
        let body = body.titled(&self.title, ("sans-serif", 24)).map_err(&e)?;
        let rows = self.panels.len().div_ceil(self.cols.max(1));
        let areas = body.split_evenly((rows, self.cols.max(1)));
        for (h, area) in self.panels.iter().zip(areas.iter()) {
            draw_heatmap(h, area).map_err(&e)?;
        }
        Ok(())
    }
}

fn draw_heatmap<DB: DrawingBackend>(
    h: &Heatmap,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let k = h.labels.len().max(1);
    // Cells are centred on integer coordinates so the axis labels fall on them.
    let mut chart = ChartBuilder::on(area)
        .caption(&h.title, ("sans-serif", 16))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(75)
        .build_cartesian_2d(-0.5f64..k as f64 - 0.5, -0.5f64..k as f64 - 0.5)?;
    let labels = h.labels.clone();
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(k)
        .y_labels(k)
        .x_label_formatter(&|v| group_label(&labels, *v))
        // Row 0 at the top.
        .y_label_formatter(&|v| group_label(&labels, (k - 1) as f64 - *v))
        .label_style(("sans-serif", 11))
        .draw()?;
    for (i, row) in h.values.iter().enumerate() {
        for (j, p) in row.iter().enumerate() {
            let y0 = (k - 1 - i) as f64 - 0.5;
            let x0 = j as f64 - 0.5;
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x0, y0), (x0 + 1.0, y0 + 1.0)],
                p_colour(*p).filled(),
            )))?;
            chart.draw_series(std::iter::once(Rectangle::new(
                [(x0, y0), (x0 + 1.0, y0 + 1.0)],
                BLACK.mix(0.15),
            )))?;
            let text = match p {
                None if i == j => String::new(),
                None => "n/a".into(),
                Some(p) if *p < 0.001 => "<.001".into(),
                Some(p) => format!("{p:.3}"),
            };
            let colour = if p.is_some_and(|p| p < 0.005) {
                WHITE
            } else {
                BLACK
            };
            chart.draw_series(std::iter::once(Text::new(
                text,
                (x0 + 0.2, y0 + 0.6),
                ("sans-serif", 11).into_font().color(&colour),
            )))?;
        }
    }
    Ok(())
}

/// One line of a line panel.
#[derive(Debug, Clone)]
pub struct Line {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub dashed: bool,
    /// Show in the legend.
    pub legend: bool,
}

#[derive(Debug, Clone)]
pub struct LinePanel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub lines: Vec<Line>,
    /// Scatter points `(x, y, series index)` drawn as markers.
    pub markers: Vec<(f64, f64, usize)>,
    pub x_range: Option<(f64, f64)>,
    pub y_range: Option<(f64, f64)>,
}

/// Line (and scatter) panels side by side.
/// A tick label: at most two decimals, trailing zeros dropped (`10000`, `0.5`, `0.25`).
fn tick(x: f64) -> String {
    let s = format!("{x:.2}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

pub struct LineGrid {
    pub name: String,
    pub title: String,
    pub cols: usize,
    pub panels: Vec<LinePanel>,
}

impl Figure for LineGrid {
    fn name(&self) -> &str {
        &self.name
    }
    fn size(&self) -> (u32, u32) {
        let rows = self.panels.len().div_ceil(self.cols.max(1)) as u32;
        (self.cols.max(1) as u32 * 560, rows * 440 + 50)
    }
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> R {
        let e = de(&self.name);
        root.fill(&WHITE).map_err(&e)?;
        let root = root.titled(&self.title, ("sans-serif", 24)).map_err(&e)?;
        let rows = self.panels.len().div_ceil(self.cols.max(1));
        let areas = root.split_evenly((rows, self.cols.max(1)));
        for (p, area) in self.panels.iter().zip(areas.iter()) {
            draw_line_panel(p, area).map_err(&e)?;
        }
        Ok(())
    }
}

fn draw_line_panel<DB: DrawingBackend>(
    p: &LinePanel,
    area: &DrawingArea<DB, Shift>,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    let xs = p
        .lines
        .iter()
        .flat_map(|l| l.points.iter().map(|q| q.0))
        .chain(p.markers.iter().map(|m| m.0));
    let ys = p
        .lines
        .iter()
        .flat_map(|l| l.points.iter().map(|q| q.1))
        .chain(p.markers.iter().map(|m| m.1));
    let span = |it: &mut dyn Iterator<Item = f64>| {
        let (lo, hi) = it
            .filter(|v| v.is_finite())
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
                (a.min(v), b.max(v))
            });
        if !lo.is_finite() {
            (0.0, 1.0)
        } else if hi - lo < 1e-9 {
            (lo - 0.5, hi + 0.5)
        } else {
            let pad = 0.06 * (hi - lo);
            (lo - pad, hi + pad)
        }
    };
    let (x0, x1) = p.x_range.unwrap_or_else(|| span(&mut xs.into_iter()));
    let (y0, y1) = p.y_range.unwrap_or_else(|| span(&mut ys.into_iter()));
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 16))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart
        .configure_mesh()
        .x_desc(&p.x_label)
        .y_desc(&p.y_label)
        // Few ticks, no ".0" on whole numbers: update counts like 10000 fit side by side.
        .x_labels(6)
        .x_label_formatter(&|x| tick(*x))
        .label_style(("sans-serif", 12))
        .axis_desc_style(("sans-serif", 13))
        .light_line_style(BLACK.mix(0.05))
        .draw()?;
    let mut any_legend = false;
    for (i, l) in p.lines.iter().enumerate() {
        let c = palette(i);
        let style = c.stroke_width(2);
        let pts: Vec<(f64, f64)> = l
            .points
            .iter()
            .copied()
            .filter(|q| q.0.is_finite() && q.1.is_finite())
            .collect();
        let anno = if l.dashed {
            chart.draw_series(DashedLineSeries::new(pts, 6, 4, style))?
        } else {
            chart.draw_series(LineSeries::new(pts, style))?
        };
        if l.legend {
            any_legend = true;
            anno.label(&l.name).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 16, y)], c.stroke_width(2))
            });
        }
    }
    chart.draw_series(
        p.markers
            .iter()
            .filter(|m| m.0.is_finite() && m.1.is_finite())
            .map(|m| Circle::new((m.0, m.1), 4, palette(m.2).filled())),
    )?;
    if any_legend {
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.3))
            .label_font(("sans-serif", 11))
            .position(SeriesLabelPosition::UpperRight)
            .draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_have_no_trailing_zeros() {
        assert_eq!(tick(10000.0), "10000");
        assert_eq!(tick(0.5), "0.5");
        assert_eq!(tick(0.25), "0.25");
        assert_eq!(tick(0.0), "0");
        assert_eq!(tick(-0.001), "0");
        assert_eq!(tick(2.5e4), "25000");
    }

    #[test]
    fn every_figure_kind_writes_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let bars = BarGrid {
            name: "bars".into(),
            title: "Bars".into(),
            cols: 2,
            panels: vec![BarPanel {
                title: "Visible targets".into(),
                y_label: "targets".into(),
                groups: vec!["TD3".into(), "Co-FB".into()],
                series: vec![
                    BarSeries {
                        name: "visible env".into(),
                        mean_sd: vec![(90.0, 2.0), (60.0, 10.0)],
                        points: vec![vec![88.0, 92.0], vec![50.0, 70.0]],
                    },
                    BarSeries {
                        name: "invisible env".into(),
                        mean_sd: vec![(89.0, 1.0), (f64::NAN, f64::NAN)],
                        points: vec![vec![], vec![]],
                    },
                ],
            }],
        };
        let heat = HeatmapGrid {
            name: "heat".into(),
            title: "p".into(),
            cols: 1,
            panels: vec![Heatmap {
                title: "fails".into(),
                labels: vec!["A".into(), "B".into()],
                values: vec![vec![None, Some(0.002)], vec![Some(0.5), None]],
            }],
        };
        let lines = LineGrid {
            name: "lines".into(),
            title: "d".into(),
            cols: 1,
            panels: vec![LinePanel {
                title: "acc".into(),
                x_label: "d".into(),
                y_label: "accuracy".into(),
                lines: vec![Line {
                    name: "s1".into(),
                    points: vec![(0.0, 0.9), (1.0, 0.3)],
                    dashed: true,
                    legend: true,
                }],
                markers: vec![(0.5, 0.5, 0)],
                x_range: Some((0.0, 1.0)),
                y_range: None,
            }],
        };
        let mut written = Vec::new();
        written.extend(save(&bars, &dir.path().join("bars")).unwrap());
        written.extend(save(&heat, &dir.path().join("heat")).unwrap());
        written.extend(save(&lines, &dir.path().join("lines")).unwrap());
        for p in &written {
            let bytes = std::fs::read(p).unwrap();
            assert!(bytes.len() > 500, "{}", p.display());
            if p.extension().is_some_and(|e| e == "png") {
                assert_eq!(&bytes[1..4], b"PNG");
            } else {
                let s = String::from_utf8(bytes).unwrap();
                assert!(s.contains("<svg"));
                if p.ends_with("bars.svg") {
                    assert!(s.contains("Visible targets"));
                }
            }
        }
        // No temporary files left.
        let n = std::fs::read_dir(dir.path()).unwrap().count();
        assert_eq!(n, 6);
    }

    #[test]
    fn embedded_font_renders_text_in_png() {
        register_font().unwrap();
        let size = (120u32, 40u32);
        let mut rgb = vec![0u8; 120 * 40 * 3];
        {
            let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
            root.fill(&WHITE).unwrap();
            root.draw_text(
                "Fails 12",
                &("sans-serif", 20).into_text_style(&root),
                (4, 8),
            )
            .unwrap();
            root.present().unwrap();
        }
        let inked = rgb.chunks_exact(3).filter(|p| p[0] < 128).count();
        assert!(
            inked > 50,
            "only {inked} dark pixels: the text was not drawn"
        );
        let png = encode_png(&rgb, size).unwrap();
        assert_eq!(&png[1..4], b"PNG");
    }
}
