//! Figures with plotters, each written as PNG and SVG from one drawing routine.

use std::path::{Path, PathBuf};
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::combinators::BindKeyPoints;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::FontStyle;

use crate::ReportError;

/// The embedded font (DejaVu Sans, see `fonts/DejaVuSans.LICENSE`): bitmaps need glyphs, and the report
/// must not depend on the fonts a machine happens to have.
static FONT: &[u8] = include_bytes!("../fonts/DejaVuSans.ttf");

/// Pixel size of every figure.
pub const SIZE: (u32, u32) = (960, 600);

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bytes are a valid TrueType font (checked by the figure tests).
        let _ = plotters::style::register_font("sans-serif", FontStyle::Normal, FONT);
    });
}

/// A written figure.
#[derive(Clone, Debug, PartialEq)]
pub struct Figure {
    /// File stem, e.g. `clone-loss-by-model`.
    pub name: String,
    /// Caption for the report.
    pub title: String,
    /// The PNG.
    pub png: PathBuf,
    /// The SVG.
    pub svg: PathBuf,
}

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mark {
    /// A polyline through the points.
    Line,
    /// A dot per point.
    Dots,
    /// A dashed-looking thin line (reference values).
    Reference,
}

/// One labelled series.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    /// Legend text; empty keeps it out of the legend.
    pub label: String,
    /// (x, y) points.
    pub points: Vec<(f64, f64)>,
    /// How it is drawn.
    pub mark: Mark,
    /// Palette index (same index, same colour).
    pub colour: usize,
}

/// An x-y chart.
#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    /// Title above the plot.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// Logarithmic y axis (non-positive values are left out).
    pub log_y: bool,
    /// Equal length units on both axes (trajectories).
    pub equal_aspect: bool,
    /// The series.
    pub series: Vec<Series>,
}

/// One panel of a strip: polylines and arrows in world units, drawn with equal aspect.
#[derive(Clone, Debug, PartialEq)]
pub struct Panel {
    /// Caption above the panel.
    pub title: String,
    /// Closed outlines.
    pub outlines: Vec<Vec<(f64, f64)>>,
    /// Arrows from the first to the second point.
    pub arrows: Vec<((f64, f64), (f64, f64))>,
}

/// Tableau 10.
pub fn palette(index: usize) -> RGBColor {
    const COLOURS: [(u8, u8, u8); 10] = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (127, 127, 127),
        (188, 189, 34),
        (23, 190, 207),
    ];
    let (r, g, b) = COLOURS[index % COLOURS.len()];
    RGBColor(r, g, b)
}

/// What a figure shows.
#[derive(Clone, Debug, PartialEq)]
pub enum Drawing {
    /// An x-y chart.
    Chart(Chart),
    /// Panels side by side.
    Strip(Vec<Panel>),
}

/// Writes `drawing` to `dir/name.png` and `dir/name.svg`.
pub fn save(dir: &Path, name: &str, title: &str, drawing: &Drawing) -> Result<Figure, ReportError> {
    register_font();
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    let png = dir.join(format!("{name}.png"));
    let svg = dir.join(format!("{name}.svg"));
    let size = match drawing {
        Drawing::Chart(_) => SIZE,
        Drawing::Strip(panels) => (SIZE.0, (SIZE.0 / panels.len().max(1) as u32).max(200) + 40),
    };
    let failed = |path: &Path, message: String| ReportError::Figure {
        path: path.to_path_buf(),
        message,
    };
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        render(&root, drawing).map_err(|m| failed(&png, m))?;
        root.present().map_err(|e| failed(&png, e.to_string()))?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        render(&root, drawing).map_err(|m| failed(&svg, m))?;
        root.present().map_err(|e| failed(&svg, e.to_string()))?;
    }
    Ok(Figure {
        name: name.to_string(),
        title: title.to_string(),
        png,
        svg,
    })
}

fn render<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    drawing: &Drawing,
) -> Result<(), String> {
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    match drawing {
        Drawing::Chart(chart) => render_chart(root, chart),
        Drawing::Strip(panels) => render_strip(root, panels),
    }
}

/// Lower and upper bound of `values`, widened when they coincide, with a margin.
fn bounds(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return None;
    }
    let span = if hi > lo {
        hi - lo
    } else {
        lo.abs().max(1.0) * 0.1
    };
    Some((lo - 0.05 * span, hi + 0.05 * span))
}

/// Three significant digits, without trailing noise.
pub fn significant(value: f64) -> String {
    if value == 0.0 || !value.is_finite() {
        return format!("{value}");
    }
    let magnitude = value.abs().log10().floor();
    if !(-3.0..5.0).contains(&magnitude) {
        return format!("{value:.2e}");
    }
    let decimals = (2.0 - magnitude).max(0.0) as usize;
    format!("{value:.decimals$}")
}

/// Ticks of a log axis from 10^lo to 10^hi: 1, 2 and 5 per decade, or every decade when it spans more than
/// three.
fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    let mantissas: &[f64] = if hi - lo > 3.0 {
        &[1.0]
    } else {
        &[1.0, 2.0, 5.0]
    };
    let (from, to) = (lo.floor() as i32, hi.ceil() as i32);
    (from..=to)
        .flat_map(|e| mantissas.iter().map(move |m| m * 10f64.powi(e)))
        .filter(|v| v.log10() >= lo - 1e-9 && v.log10() <= hi + 1e-9)
        .collect()
}

/// A tick label with as many decimals as an axis spanning `span` needs (about ten ticks).
fn tick(value: f64, span: f64) -> String {
    if !(span > 0.0 && span.is_finite()) {
        return significant(value);
    }
    let magnitude = span.log10().floor();
    if !(-4.0..6.0).contains(&magnitude) {
        return format!("{value:.1e}");
    }
    let decimals = (1.0 - magnitude).max(0.0) as usize;
    let text = format!("{value:.decimals$}");
    // "-0" and "-0.0" read as a sign error.
    if text
        .trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        text.trim_start_matches('-').to_string()
    } else {
        text
    }
}

fn render_chart<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    chart: &Chart,
) -> Result<(), String> {
    let keep = |&(x, y): &(f64, f64)| x.is_finite() && y.is_finite() && (!chart.log_y || y > 0.0);
    let series: Vec<(&Series, Vec<(f64, f64)>)> = chart
        .series
        .iter()
        .map(|s| (s, s.points.iter().copied().filter(keep).collect()))
        .collect();
    let all = || series.iter().flat_map(|(_, p)| p.iter().copied());
    // Bounds of a log axis are taken in decades, so that its margin is the same on both ends.
    let to_axis = |y: f64| if chart.log_y { y.log10() } else { y };
    let (Some(mut xr), Some(mut yr)) = (
        bounds(all().map(|p| p.0)),
        bounds(all().map(|p| to_axis(p.1))),
    ) else {
        return Err(format!("{}: no finite points to plot", chart.title));
    };
    let (margin, label_area) = (20u32, (60u32, 80u32));
    if chart.equal_aspect && !chart.log_y {
        let (w, h) = root.dim_in_pixel();
        let plot_w = f64::from(w.saturating_sub(2 * margin + label_area.1)).max(1.0);
        let plot_h = f64::from(h.saturating_sub(2 * margin + label_area.0 + 40)).max(1.0);
        let per_pixel = ((xr.1 - xr.0) / plot_w).max((yr.1 - yr.0) / plot_h);
        let centre = ((xr.0 + xr.1) / 2.0, (yr.0 + yr.1) / 2.0);
        xr = (
            centre.0 - per_pixel * plot_w / 2.0,
            centre.0 + per_pixel * plot_w / 2.0,
        );
        yr = (
            centre.1 - per_pixel * plot_h / 2.0,
            centre.1 + per_pixel * plot_h / 2.0,
        );
    }
    let mut builder = ChartBuilder::on(root);
    builder
        .caption(&chart.title, ("sans-serif", 24))
        .margin(margin)
        .x_label_area_size(label_area.0)
        .y_label_area_size(label_area.1);
    let x_span = xr.1 - xr.0;
    let x_format = move |v: &f64| tick(*v, x_span);
    if chart.log_y {
        let y = (10f64.powf(yr.0)..10f64.powf(yr.1))
            .log_scale()
            .with_key_points(log_ticks(yr.0, yr.1));
        let ctx = builder
            .build_cartesian_2d(xr.0..xr.1, y)
            .map_err(|e| e.to_string())?;
        finish_chart(ctx, chart, &series, &x_format, &|v: &f64| significant(*v))
    } else {
        let y_span = yr.1 - yr.0;
        let ctx = builder
            .build_cartesian_2d(xr.0..xr.1, yr.0..yr.1)
            .map_err(|e| e.to_string())?;
        finish_chart(ctx, chart, &series, &x_format, &move |v: &f64| {
            tick(*v, y_span)
        })
    }
}

/// Mesh, series and legend of a chart, on a linear or a logarithmic y axis.
fn finish_chart<'a, DB, Y>(
    mut ctx: ChartContext<'a, DB, Cartesian2d<RangedCoordf64, Y>>,
    chart: &Chart,
    series: &[(&Series, Vec<(f64, f64)>)],
    x_format: &dyn Fn(&f64) -> String,
    y_format: &dyn Fn(&f64) -> String,
) -> Result<(), String>
where
    DB: DrawingBackend + 'a,
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    ctx.configure_mesh()
        .x_desc(chart.x_label.as_str())
        .y_desc(chart.y_label.as_str())
        .x_label_formatter(x_format)
        .y_label_formatter(y_format)
        .label_style(("sans-serif", 16))
        .axis_desc_style(("sans-serif", 18))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| e.to_string())?;
    let mut labelled = 0;
    for (s, points) in series {
        let colour = palette(s.colour);
        let drawn = match s.mark {
            Mark::Line => ctx.draw_series(LineSeries::new(
                points.iter().copied(),
                colour.stroke_width(2),
            )),
            Mark::Reference => ctx.draw_series(LineSeries::new(
                points.iter().copied(),
                colour.mix(0.7).stroke_width(1),
            )),
            Mark::Dots => {
                ctx.draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
            }
        }
        .map_err(|e| e.to_string())?;
        if !s.label.is_empty() && labelled < 12 {
            labelled += 1;
            let mark = s.mark;
            drawn
                .label(s.label.as_str())
                .legend(move |(x, y)| match mark {
                    Mark::Dots => Circle::new((x + 10, y), 4, colour.filled()).into_dyn(),
                    _ => PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                        .into_dyn(),
                });
        }
    }
    if labelled > 0 {
        ctx.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK.mix(0.5))
            .label_font(("sans-serif", 15))
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}

fn render_strip<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    panels: &[Panel],
) -> Result<(), String> {
    if panels.is_empty() {
        return Err("no panels to draw".into());
    }
    let areas = root.split_evenly((1, panels.len()));
    for (area, panel) in areas.iter().zip(panels) {
        let points = || panel.outlines.iter().flatten().copied();
        let (Some(xr), Some(yr)) = (bounds(points().map(|p| p.0)), bounds(points().map(|p| p.1)))
        else {
            continue;
        };
        // Square panels, equal aspect, centred on the outline.
        let half = 0.6 * (xr.1 - xr.0).max(yr.1 - yr.0);
        let centre = ((xr.0 + xr.1) / 2.0, (yr.0 + yr.1) / 2.0);
        let mut ctx = ChartBuilder::on(area)
            .caption(&panel.title, ("sans-serif", 15))
            .margin(6)
            .build_cartesian_2d(
                centre.0 - half..centre.0 + half,
                centre.1 - half..centre.1 + half,
            )
            .map_err(|e| e.to_string())?;
        for outline in &panel.outlines {
            let mut closed = outline.clone();
            if let Some(first) = closed.first().copied() {
                closed.push(first);
            }
            ctx.draw_series(std::iter::once(Polygon::new(
                closed.clone(),
                palette(0).mix(0.15),
            )))
            .map_err(|e| e.to_string())?;
            ctx.draw_series(LineSeries::new(closed, palette(0).stroke_width(2)))
                .map_err(|e| e.to_string())?;
        }
        ctx.draw_series(
            panel
                .arrows
                .iter()
                .map(|&(from, to)| PathElement::new(vec![from, to], palette(3).stroke_width(1))),
        )
        .map_err(|e| e.to_string())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_axes_tick_at_one_two_five() {
        let close = |got: Vec<f64>, want: &[f64]| {
            got.len() == want.len()
                && got
                    .iter()
                    .zip(want)
                    .all(|(g, w)| (g / w - 1.0).abs() < 1e-12)
        };
        assert!(close(log_ticks(-0.8, 0.35), &[0.2, 0.5, 1.0, 2.0]));
        assert!(close(
            log_ticks(-5.0, 0.0),
            &[1e-5, 1e-4, 1e-3, 1e-2, 0.1, 1.0]
        ));
    }

    #[test]
    fn tick_labels_have_the_decimals_their_axis_needs() {
        assert_eq!(tick(4.0, 12.0), "4");
        assert_eq!(tick(2.5, 8.0), "2.5");
        assert_eq!(tick(0.25, 0.2), "0.25");
        assert_eq!(tick(-0.0, 3.0), "0.0");
        assert_eq!(tick(1.0e-7, 1.0e-6), "1.0e-7");
    }

    #[test]
    fn significant_digits_read_naturally() {
        assert_eq!(significant(0.012345), "0.0123");
        assert_eq!(significant(12.345), "12.3");
        assert_eq!(significant(1234.6), "1235");
        assert_eq!(significant(1.5e-6), "1.50e-6");
        assert_eq!(significant(0.0), "0");
    }

    #[test]
    fn charts_are_written_as_png_and_svg() {
        let dir = tempfile::tempdir().unwrap();
        let chart = Chart {
            title: "test".into(),
            x_label: "x".into(),
            y_label: "y".into(),
            log_y: true,
            equal_aspect: false,
            series: vec![Series {
                label: "a".into(),
                points: vec![(0.0, 1.0), (1.0, 0.1), (2.0, 0.0)],
                mark: Mark::Line,
                colour: 0,
            }],
        };
        let figure = save(dir.path(), "chart", "test", &Drawing::Chart(chart)).unwrap();
        let png = std::fs::read(&figure.png).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let svg = std::fs::read_to_string(&figure.svg).unwrap();
        assert!(svg.contains("<svg") && svg.contains("<text"));
        assert!(
            svg.lines().any(|l| l.trim() == "a"),
            "legend text in the SVG"
        );
    }

    #[test]
    fn a_chart_without_finite_points_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let chart = Chart {
            title: "empty".into(),
            x_label: String::new(),
            y_label: String::new(),
            log_y: true,
            equal_aspect: false,
            series: vec![Series {
                label: String::new(),
                points: vec![(0.0, -1.0)],
                mark: Mark::Dots,
                colour: 0,
            }],
        };
        let err = save(dir.path(), "empty", "empty", &Drawing::Chart(chart)).unwrap_err();
        assert!(err.to_string().contains("empty: no finite points"), "{err}");
    }
}
