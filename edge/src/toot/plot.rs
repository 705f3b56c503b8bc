//! The paper's figures of a comparison, drawn from the same mean timelines
//! and summaries as the table: CTB over frames with a dot per user
//! interaction (Figs 7 and 10), ITB per interaction on a log axis (Figs 8
//! and 11) and `P_max` per strategy (Figs 5 and 6).
//!
//! Text uses a subset of DejaVu Sans embedded in the binary
//! (`edge/assets/`), so plotting needs no system font.

use super::compare::Comparison;
use super::rounds::{self, Timeline};
use super::{Strategy, TootError};
use image::RgbImage;
use plotters::coord::ranged1d::AsRangedCoord;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::ops::Range;
use std::sync::OnceLock;

/// The radius of an interaction's dot, in pixels: wider than the lines.
const DOT: i32 = 5;

/// Width and height of every figure, in pixels.
pub const SIZE: (u32, u32) = (960, 600);

/// The embedded font, registered with plotters under [`FAMILY`].
const FONT: &[u8] = include_bytes!("../../assets/DejaVuSans-subset.ttf");
const FAMILY: &str = "sans-serif";
/// Whether [`FONT`] registered (once per process: plotters keeps fonts globally).
static FONT_REGISTERED: OnceLock<bool> = OnceLock::new();

/// A strategy's mean timeline, as one series of a figure.
pub type Series<'a> = (Strategy, &'a Timeline);

/// CTB (`P_i - P_0`) over the train frames of `scenario`, one line per
/// strategy and a dot on every frame the user annotated.
pub fn ctb_over_frames(scenario: &str, series: &[Series]) -> Result<RgbImage, TootError> {
    let figure = format!("{scenario} CTB");
    no_series(&figure, series)?;
    let mut lines = Vec::new();
    for &(strategy, mean) in series {
        let curve = rounds::curve(mean)?;
        let p0 = curve.performance(0).expect("a curve has P_0");
        let points: Vec<(f64, f64, bool)> = mean
            .iter()
            .map(|row| {
                let p = curve
                    .performance(row.round)
                    .expect("a row's round is on its curve");
                (row.frame as f64, p - p0, row.u)
            })
            .collect();
        lines.push((strategy, points));
    }
    let all = lines.iter().flat_map(|(_, points)| points);
    let x = padded(all.clone().map(|p| p.0), 0.0);
    let y = padded(all.map(|p| p.1).chain([0.0]), 0.1);
    draw(&figure, |area| {
        let mut chart = chart(
            area,
            &format!("{scenario}: cumulative training benefit"),
            x.clone(),
            y,
        )?;
        chart
            .configure_mesh()
            .x_labels(integer_ticks(&x))
            .x_label_formatter(&|v| format!("{v:.0}"))
            .x_desc("train frame (dots: user interactions)")
            .y_desc("CTB = P_i - P_0 (AP)")
            .label_style(text(16))
            .axis_desc_style(text(18))
            .draw()?;
        for (strategy, points) in &lines {
            let color = colour(*strategy);
            chart
                .draw_series(LineSeries::new(
                    points.iter().map(|p| (p.0, p.1)),
                    color.stroke_width(2),
                ))?
                .label(strategy.name())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], color.stroke_width(2)));
            let clicks = points.iter().filter(|p| p.2);
            chart.draw_series(clicks.map(|p| Circle::new((p.0, p.1), DOT, color.filled())))?;
        }
        legend(&mut chart)
    })
}

/// `ITB_{u_x}` of every interaction of the run (in order) for each strategy
/// of `scenario`, on a log axis. A log axis cannot show gains of zero or
/// less; the title counts those left out.
pub fn itb_per_interaction(scenario: &str, series: &[Series]) -> Result<RgbImage, TootError> {
    let figure = format!("{scenario} ITB");
    no_series(&figure, series)?;
    let mut lines = Vec::new();
    let mut left_out = 0;
    // The x axis spans every interaction, also those the log axis leaves out.
    let mut interactions = 1;
    for &(strategy, mean) in series {
        let curve = rounds::curve(mean)?;
        let itbs = curve.itbs(1, curve.rounds());
        let positive: Vec<(f64, f64)> = itbs
            .iter()
            .enumerate()
            .filter(|(_, &(_, itb))| itb > 0.0)
            .map(|(k, &(_, itb))| ((k + 1) as f64, itb))
            .collect();
        left_out += itbs.len() - positive.len();
        interactions = interactions.max(itbs.len());
        lines.push((strategy, positive));
    }
    let points = lines.iter().flat_map(|(_, points)| points);
    let x = padded([1.0, interactions as f64].into_iter(), 0.05);
    let y = decades(points.map(|p| p.1));
    let title = match left_out {
        0 => format!("{scenario}: interaction training benefit"),
        n => format!("{scenario}: interaction training benefit ({n} with ITB <= 0 not shown)"),
    };
    draw(&figure, |area| {
        let mut chart = chart(area, &title, x.clone(), y.log_scale())?;
        chart
            .configure_mesh()
            .x_labels(integer_ticks(&x))
            .x_label_formatter(&|v| format!("{v:.0}"))
            .x_desc("user interaction")
            .y_desc("ITB (AP gained, log scale)")
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .label_style(text(16))
            .axis_desc_style(text(18))
            .draw()?;
        for (strategy, points) in &lines {
            let color = colour(*strategy);
            chart
                .draw_series(LineSeries::new(points.iter().copied(), color.stroke_width(2)))?
                .label(strategy.name())
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], color.stroke_width(2)));
            chart.draw_series(points.iter().map(|&p| Circle::new(p, DOT, color.filled())))?;
        }
        legend(&mut chart)
    })
}

/// `P_max` of every strategy as bars, grouped by scenario.
pub fn p_max_bars(comparisons: &[Comparison]) -> Result<RgbImage, TootError> {
    if comparisons.is_empty() {
        return Err(TootError::Invalid("P_max plot: no scenario".into()));
    }
    let highest = comparisons
        .iter()
        .flat_map(|c| &c.strategies)
        .map(|s| s.p_max)
        .fold(0.0, f64::max);
    let x = -0.5..comparisons.len() as f64 - 0.5;
    // Headroom above the tallest bar keeps the legend and values clear.
    let y = 0.0..(highest * 1.4).max(0.05);
    let names: Vec<&str> = comparisons.iter().map(|c| c.scenario.as_str()).collect();
    let scenario_at = |v: &f64| {
        let k = v.round();
        let on_group = (v - k).abs() < 1e-6 && k >= 0.0;
        on_group
            .then(|| names.get(k as usize).map(|s| s.to_string()))
            .flatten()
            .unwrap_or_default()
    };
    draw("P_max", |area| {
        let mut chart = chart(area, "highest AP on the test phase (P_max) per strategy", x, y)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(comparisons.len())
            .x_label_formatter(&scenario_at)
            .x_desc("scenario")
            .y_desc("P_max (AP)")
            .label_style(text(16))
            .axis_desc_style(text(18))
            .draw()?;
        let width = 0.8 / Strategy::ALL.len() as f64;
        for (k, strategy) in Strategy::ALL.into_iter().enumerate() {
            let color = colour(strategy);
            let offset = (k as f64 - (Strategy::ALL.len() - 1) as f64 / 2.0) * width;
            let bars: Vec<(f64, f64)> = comparisons
                .iter()
                .enumerate()
                .flat_map(|(g, c)| {
                    let s = c.strategies.iter().find(|s| s.strategy == strategy);
                    s.map(|s| (g as f64 + offset, s.p_max))
                })
                .collect();
            if bars.is_empty() {
                continue; // not compared: no legend entry either
            }
            let half = width * 0.45;
            chart
                .draw_series(
                    bars.iter()
                        .map(|&(x, p)| Rectangle::new([(x - half, 0.0), (x + half, p)], color.filled())),
                )?
                .label(strategy.name())
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 16, y + 6)], color.filled()));
            let value_style = text(14).pos(Pos::new(HPos::Center, VPos::Bottom));
            chart.draw_series(
                bars.iter()
                    .map(|&(x, p)| Text::new(format!("{p:.3}"), (x, p), value_style.clone())),
            )?;
        }
        legend(&mut chart)
    })
}

fn no_series(figure: &str, series: &[Series]) -> Result<(), TootError> {
    match series {
        [] => Err(TootError::Invalid(format!("{figure} plot: no strategy"))),
        _ => Ok(()),
    }
}

/// The paper's colours are not given; these (Okabe and Ito's) tell apart in
/// print and for the common colour blindnesses.
fn colour(strategy: Strategy) -> RGBColor {
    match strategy {
        Strategy::Bbox => RGBColor(0, 114, 178),
        Strategy::Click => RGBColor(230, 159, 0),
        Strategy::Track => RGBColor(0, 158, 115),
        Strategy::TrackReacquire => RGBColor(213, 94, 0),
        Strategy::TrackSelect => RGBColor(204, 121, 167),
    }
}

fn text(size: u32) -> TextStyle<'static> {
    (FAMILY, size).into_font().color(&BLACK)
}

/// `values`' range widened by `fraction` of its span on each side, and to a
/// unit span around a single value so that a lone point still has an axis.
fn padded(values: impl Iterator<Item = f64>, fraction: f64) -> Range<f64> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if lo >= hi {
        let centre = if lo.is_finite() { lo } else { 0.0 };
        return centre - 0.5..centre + 0.5;
    }
    let pad = (hi - lo) * fraction;
    lo - pad..hi + pad
}

/// At most 10 ticks on an axis of whole numbers, so that plotters' steps
/// (1, 2, 5 times a power of ten) stay whole.
fn integer_ticks(axis: &Range<f64>) -> usize {
    ((axis.end - axis.start).floor() as usize + 1).clamp(2, 10)
}

/// Whole decades around the positive `values` (at least one decade; 1e-3
/// to 1 of AP when there are none).
fn decades(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (lo, hi) = values.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    if !lo.is_finite() {
        return 1e-3..1.0;
    }
    let (lo, hi) = (lo.log10().floor(), hi.log10().ceil());
    10f64.powf(lo)..10f64.powf(hi.max(lo + 1.0))
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type Drawn = Result<(), Box<dyn std::error::Error>>;

/// A chart with `title` over the ranges, margins sized for the labels.
fn chart<'a, 'b, X: Ranged, Y: Ranged>(
    area: &'a Area<'b>,
    title: &str,
    x: impl AsRangedCoord<CoordDescType = X>,
    y: impl AsRangedCoord<CoordDescType = Y>,
) -> Result<ChartContext<'a, BitMapBackend<'b>, Cartesian2d<X, Y>>, Box<dyn std::error::Error>> {
    Ok(ChartBuilder::on(area)
        .caption(title, text(24))
        .margin(16)
        .x_label_area_size(56)
        .y_label_area_size(80)
        .build_cartesian_2d(x, y)?)
}

/// The strategies' legend, top left where the curves start low.
fn legend<'a, 'b: 'a, CT: CoordTranslate>(chart: &mut ChartContext<'a, BitMapBackend<'b>, CT>) -> Drawn {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(text(16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// Renders `body` on a white [`SIZE`] canvas; `figure` names it in errors.
fn draw(figure: &str, body: impl FnOnce(&Area) -> Drawn) -> Result<RgbImage, TootError> {
    let failed = |message: String| TootError::Plot {
        figure: figure.to_string(),
        message,
    };
    let registered = *FONT_REGISTERED
        .get_or_init(|| plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    if !registered {
        return Err(failed("the embedded font is not a valid TrueType font".into()));
    }
    let (width, height) = SIZE;
    let mut pixels = vec![0; (width * height * 3) as usize];
    {
        let area = BitMapBackend::with_buffer(&mut pixels, SIZE).into_drawing_area();
        area.fill(&WHITE).map_err(|e| failed(e.to_string()))?;
        body(&area).map_err(|e| failed(e.to_string()))?;
        area.present().map_err(|e| failed(e.to_string()))?;
    }
    Ok(RgbImage::from_raw(width, height, pixels).expect("the buffer is SIZE"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toot::compare::compare;
    use crate::toot::Row;

    /// `p` after each of `p.len() - 1` frames, every frame trained, clicks
    /// where `u` is true.
    fn timeline(u: &[bool], p: &[f64]) -> Timeline {
        p.iter()
            .enumerate()
            .map(|(t, &p)| Row {
                round: t,
                frame: t,
                u: t > 0 && u[t - 1],
                trained: t > 0,
                p: Some(p),
            })
            .collect()
    }

    fn pixels_of(image: &RgbImage, strategy: Strategy) -> Vec<(u32, u32)> {
        let RGBColor(r, g, b) = colour(strategy);
        image
            .enumerate_pixels()
            .filter(|(_, _, px)| px.0 == [r, g, b])
            .map(|(x, y, _)| (x, y))
            .collect()
    }

    #[test]
    fn ctb_draws_every_strategy_in_its_colour() {
        let bbox = timeline(&[true; 4], &[0.1, 0.2, 0.3, 0.35, 0.4]);
        let track = timeline(&[true, false, false, false], &[0.1, 0.15, 0.3, 0.3, 0.38]);
        let image = ctb_over_frames("toy", &[(Strategy::Bbox, &bbox), (Strategy::Track, &track)]).unwrap();
        assert_eq!(image.dimensions(), SIZE);
        for strategy in [Strategy::Bbox, Strategy::Track] {
            assert!(pixels_of(&image, strategy).len() > 200, "{strategy:?} not drawn");
        }
        assert!(pixels_of(&image, Strategy::Click).is_empty());
    }

    #[test]
    fn the_itb_axis_spans_every_decade_of_the_gains() {
        assert_eq!(decades([2e-4, 0.05, 0.5].into_iter()), 1e-4..1.0);
        assert_eq!(decades([0.02].into_iter()), 0.01..0.1);
        assert_eq!(decades(std::iter::empty()), 1e-3..1.0);
        // Gains of 1e-3, 1e-1 and 0.5 (and one loss, left out): on a log
        // axis the dots span most of the plot's height.
        let track = timeline(&[true, true, true, true], &[0.0, 0.001, 0.101, 0.601, 0.5]);
        let image = itb_per_interaction("toy", &[(Strategy::Track, &track)]).unwrap();
        let rows: Vec<u32> = pixels_of(&image, Strategy::Track).iter().map(|p| p.1).collect();
        let (top, bottom) = (rows.iter().min().unwrap(), rows.iter().max().unwrap());
        assert!(
            bottom - top > SIZE.1 / 2,
            "ITBs across decades span {top}..{bottom}"
        );
    }

    #[test]
    fn no_series_is_an_error_and_a_lone_point_still_plots() {
        assert!(matches!(ctb_over_frames("toy", &[]), Err(TootError::Invalid(_))));
        assert!(matches!(
            itb_per_interaction("toy", &[]),
            Err(TootError::Invalid(_))
        ));
        assert!(matches!(p_max_bars(&[]), Err(TootError::Invalid(_))));
        let untrained = timeline(&[], &[0.2]);
        let series = [(Strategy::Bbox, &untrained)];
        assert_eq!(ctb_over_frames("toy", &series).unwrap().dimensions(), SIZE);
        assert_eq!(itb_per_interaction("toy", &series).unwrap().dimensions(), SIZE);
        // Only losses: nothing to draw on a log axis, yet a readable empty plot.
        let losing = timeline(&[true, true], &[0.3, 0.2, 0.1]);
        let image = itb_per_interaction("toy", &[(Strategy::Click, &losing)]).unwrap();
        assert_eq!(image.dimensions(), SIZE);
    }

    #[test]
    fn p_max_bars_are_as_tall_as_their_values() {
        let bbox = timeline(&[true; 2], &[0.1, 0.3, 0.6]);
        let click = timeline(&[true; 2], &[0.1, 0.2, 0.3]);
        let results = [(Strategy::Bbox, 1, &bbox), (Strategy::Click, 1, &click)];
        let comparisons = [
            compare("a", None, &results).unwrap(),
            compare("b", None, &results).unwrap(),
        ];
        let image = p_max_bars(&comparisons).unwrap();
        // A bar's height is the most pixels of its colour in one column
        // (the legend's swatch is shorter).
        let height = |strategy| {
            let mut columns = vec![0u32; SIZE.0 as usize];
            for (x, _) in pixels_of(&image, strategy) {
                columns[x as usize] += 1;
            }
            columns.into_iter().max().unwrap()
        };
        let ratio = f64::from(height(Strategy::Bbox)) / f64::from(height(Strategy::Click));
        assert!(
            (ratio - 2.0).abs() < 0.1,
            "bar heights 0.6 : 0.3 drawn as {ratio}"
        );
    }
}
