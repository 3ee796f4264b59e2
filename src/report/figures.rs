//! Figures: line and marker charts as SVG strings, drawn with plotters.
//!
//! Text is written as SVG `<text>` elements (plotters' font-free layout), so no system fonts are needed
//! to draw, and any viewer renders them with its own sans-serif.

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::prelude::*;

/// How a series is drawn.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Style {
    /// Solid line with round markers.
    LineMarkers,
    /// Dashed line without markers (reference levels: uniform strain, truths).
    Dashed,
    /// Markers only (the paper's values, timed estimators).
    Markers,
    /// Large black crosses: values quoted from the paper.
    Paper,
}

/// One named series of points.
#[derive(Clone, Debug)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
    pub style: Style,
    /// Index into the palette; series sharing an index share a colour.
    pub colour: usize,
}

/// One chart: axes, labels (with units) and series.
#[derive(Clone, Debug)]
pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub x_log: bool,
    pub y_log: bool,
    pub series: Vec<Series>,
    /// Where the legend sits.
    pub legend: Legend,
    /// Extra room above the data, as a fraction of its range (of its decades on a log axis), so an
    /// upper legend covers nothing.
    pub headroom: f64,
    /// Integer tick labels on x (shell orders).
    pub x_integer: bool,
}

/// Legend placement inside the plotting area.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Legend {
    UpperRight,
    UpperLeft,
    LowerLeft,
    LowerRight,
}

/// Why a figure could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("figure `{title}`: {message}")]
pub struct FigureError {
    pub title: String,
    pub message: String,
}

const PALETTE: [RGBColor; 10] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
    RGBColor(0x17, 0xbe, 0xcf),
    RGBColor(0x7f, 0x7f, 0x7f),
    RGBColor(0xbc, 0xbd, 0x22),
    RGBColor(0xe3, 0x77, 0xc2),
];

fn range(values: impl Iterator<Item = f64>, log: bool) -> Option<(f64, f64)> {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && (!log || *v > 0.0))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return None;
    }
    Some(if log {
        // Half a decade of margin each side; a single value still gets a visible axis.
        (lo / 10f64.powf(0.25), hi * 10f64.powf(0.25))
    } else {
        let pad = if hi > lo {
            0.08 * (hi - lo)
        } else {
            0.1 * lo.abs().max(1e-12)
        };
        (lo - pad, hi + pad)
    })
}

/// Draws panels side by side into one SVG document of `width × height` pixels.
pub fn svg(panels: &[Panel], width: u32, height: u32) -> Result<String, FigureError> {
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (width, height)).into_drawing_area();
        let fail = |title: &str, e: &dyn std::fmt::Display| FigureError {
            title: title.to_string(),
            message: e.to_string(),
        };
        root.fill(&WHITE).map_err(|e| fail("", &e))?;
        let areas = root.split_evenly((1, panels.len().max(1)));
        for (panel, area) in panels.iter().zip(areas.iter()) {
            let points = || panel.series.iter().flat_map(|s| s.points.iter());
            let x = range(points().map(|p| p.0), panel.x_log);
            let y = range(points().map(|p| p.1), panel.y_log).map(|(lo, hi)| {
                if panel.y_log {
                    (lo, hi * (hi / lo).powf(panel.headroom))
                } else {
                    (lo, hi + panel.headroom * (hi - lo))
                }
            });
            let (Some(x), Some(y)) = (x, y) else {
                return Err(fail(&panel.title, &"no finite points to draw"));
            };
            let r = match (panel.x_log, panel.y_log) {
                (false, false) => draw(area, panel, x.0..x.1, y.0..y.1),
                (true, false) => draw(area, panel, (x.0..x.1).log_scale(), y.0..y.1),
                (false, true) => draw(area, panel, x.0..x.1, (y.0..y.1).log_scale()),
                (true, true) => draw(area, panel, (x.0..x.1).log_scale(), (y.0..y.1).log_scale()),
            };
            r.map_err(|e| fail(&panel.title, &e))?;
        }
        root.present().map_err(|e| fail("", &e))?;
    }
    Ok(text)
}

fn draw<X, Y>(
    area: &DrawingArea<SVGBackend<'_>, plotters::coord::Shift>,
    panel: &Panel,
    x: X,
    y: Y,
) -> Result<(), String>
where
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 18))
        .margin(12)
        .x_label_area_size(44)
        .y_label_area_size(64)
        .build_cartesian_2d(x, y)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(panel.x_label.as_str())
        .y_desc(panel.y_label.as_str())
        .label_style(("sans-serif", 13))
        .axis_desc_style(("sans-serif", 15))
        .light_line_style(RGBColor(0xee, 0xee, 0xee))
        .x_label_formatter(&|v: &f64| {
            if panel.x_integer {
                if (v - v.round()).abs() < 1e-9 {
                    format!("{v:.0}")
                } else {
                    String::new()
                }
            } else if *v != 0.0 && (v.abs() < 1e-2 || v.abs() >= 1e4) {
                format!("{v:.0e}")
            } else {
                let t = format!("{v:.4}");
                t.trim_end_matches('0').trim_end_matches('.').to_string()
            }
        })
        .draw()
        .map_err(|e| e.to_string())?;
    for s in &panel.series {
        let colour = PALETTE[s.colour % PALETTE.len()];
        let pts: Vec<(f64, f64)> = s
            .points
            .iter()
            .copied()
            .filter(|p| {
                p.0.is_finite()
                    && p.1.is_finite()
                    && (!panel.x_log || p.0 > 0.0)
                    && (!panel.y_log || p.1 > 0.0)
            })
            .collect();
        let legend = match s.style {
            Style::LineMarkers => {
                chart
                    .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                    .map_err(|e| e.to_string())?;
                chart
                    .draw_series(pts.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                    .map_err(|e| e.to_string())?
                    .label(s.name.as_str())
            }
            Style::Dashed => chart
                .draw_series(DashedLineSeries::new(
                    pts.clone(),
                    6,
                    4,
                    colour.stroke_width(2),
                ))
                .map_err(|e| e.to_string())?
                .label(s.name.as_str()),
            Style::Markers => chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 5, colour.filled())))
                .map_err(|e| e.to_string())?
                .label(s.name.as_str()),
            Style::Paper => chart
                .draw_series(pts.iter().map(|&p| Cross::new(p, 7, BLACK.stroke_width(2))))
                .map_err(|e| e.to_string())?
                .label(s.name.as_str()),
        };
        let style = s.style;
        legend.legend(move |(x, y)| match style {
            Style::Paper => Cross::new((x + 8, y), 5, BLACK.stroke_width(2)).into_dyn(),
            Style::Markers => Circle::new((x + 8, y), 4, colour.filled()).into_dyn(),
            _ => PathElement::new(vec![(x, y), (x + 16, y)], colour.stroke_width(2)).into_dyn(),
        });
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(0xbb, 0xbb, 0xbb))
        .label_font(("sans-serif", 12))
        .position(match panel.legend {
            Legend::UpperRight => SeriesLabelPosition::UpperRight,
            Legend::UpperLeft => SeriesLabelPosition::UpperLeft,
            Legend::LowerLeft => SeriesLabelPosition::LowerLeft,
            Legend::LowerRight => SeriesLabelPosition::LowerRight,
        })
        .draw()
        .map_err(|e| e.to_string())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn panel(x_log: bool, y_log: bool) -> Panel {
        Panel {
            title: "G against m".into(),
            x_label: "shell order m".into(),
            y_label: "G R/kn".into(),
            x_log,
            y_log,
            series: vec![
                Series {
                    name: "laf stress".into(),
                    points: vec![(1.0, 0.3), (2.0, 0.25), (3.0, 0.21)],
                    style: Style::LineMarkers,
                    colour: 0,
                },
                Series {
                    name: "exact".into(),
                    points: vec![(1.0, 0.2), (3.0, 0.2)],
                    style: Style::Dashed,
                    colour: 1,
                },
                Series {
                    name: "paper".into(),
                    points: vec![(3.0, 0.208)],
                    style: Style::Paper,
                    colour: 0,
                },
            ],
            legend: Legend::UpperRight,
            headroom: 0.5,
            x_integer: !x_log,
        }
    }

    #[test]
    fn draws_labelled_svg_on_every_axis_kind() {
        for (xl, yl) in [(false, false), (true, false), (false, true), (true, true)] {
            let text = svg(&[panel(xl, yl), panel(xl, yl)], 900, 400).unwrap();
            assert!(text.starts_with("<svg"), "{}", &text[..40]);
            for label in ["shell order m", "G R/kn", "laf stress", "exact", "paper"] {
                assert!(text.contains(label), "{label} missing");
            }
        }
    }

    #[test]
    fn a_panel_without_points_is_an_error_not_a_panic() {
        let mut p = panel(false, false);
        for s in &mut p.series {
            s.points = vec![(f64::NAN, 1.0)];
        }
        assert!(svg(&[p], 400, 300).is_err());
    }
}
