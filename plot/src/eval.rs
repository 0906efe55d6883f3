//! `eval.png`: the picture of a `firefleet eval`, drawn from its `results.csv` alone.
//!
//! One row of panels per scenario, the controllers side by side in each: a box (quartiles,
//! the median as a thick line, whiskers to the extremes) with every run as a point over it
//! (spread sideways by its seed, so the picture is the same for the same file). Suppress
//! scenarios show the affected area and the fire-out time — a run whose fire was not out is a
//! hollow point at the duration (what the statistics count it as); track scenarios show the
//! mean distance to the front and the largest gap ratio.

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use plotters::prelude::*;

use firefleet_common::rundir::{self, EvalRow, read_rows};

use crate::{draw_into, font, init_font};

const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];

const WIDTH: u32 = 1400;
const ROW_HEIGHT: u32 = 460;
const HEAD_HEIGHT: u32 = 70;
/// Rows drawn at most (a bigger eval draws its first scenarios; the table has them all).
const MAX_ROWS: usize = 24;

/// One point of a panel: the controller's column, the value, hollow or not, the seed.
struct Point {
    column: usize,
    value: f64,
    hollow: bool,
    seed: u64,
}

/// Draws `eval.png` into `dir` from `dir/results.csv`; returns its path.
pub fn render_eval(dir: &Path) -> Result<PathBuf> {
    init_font();
    let rows: Vec<EvalRow> = read_rows(&dir.join(rundir::EVAL_RESULTS_CSV))?;
    let rows: Vec<&EvalRow> = rows.iter().filter(|r| r.completed).collect();
    // One band per scenario (and fault plan, with `--faults`).
    let labels: Vec<String> = rows.iter().map(|r| r.label()).collect();
    let mut scenarios: Vec<&str> = Vec::new();
    let mut controllers: Vec<&str> = Vec::new();
    for (r, l) in rows.iter().zip(&labels) {
        if !scenarios.contains(&l.as_str()) {
            scenarios.push(l);
        }
        if !controllers.contains(&r.controller.as_str()) {
            controllers.push(&r.controller);
        }
    }
    if scenarios.is_empty() {
        bail!("results.csv has no completed run to draw");
    }
    scenarios.truncate(MAX_ROWS);
    let height = HEAD_HEIGHT + ROW_HEIGHT * scenarios.len() as u32;
    draw_into(&dir.join(rundir::EVAL_PNG), (WIDTH, height), |root| {
        root.fill(&WHITE)?;
        let (head, body) = root.split_vertically(HEAD_HEIGHT);
        let seeds = rows
            .iter()
            .zip(&labels)
            .filter(|(r, l)| l.as_str() == scenarios[0] && r.controller == controllers[0])
            .count();
        head.draw_text(
            &format!(
                "firefleet eval: {} {} x {} controllers, {seeds} seeds each",
                scenarios.len(),
                if rows.iter().any(|r| !r.faults.is_empty()) {
                    "scenario / fault plan pairs"
                } else {
                    "scenarios"
                },
                controllers.len()
            ),
            &font(32.0),
            (30, 18),
        )?;
        let bands = body.split_evenly((scenarios.len(), 1));
        for (band, name) in bands.iter().zip(&scenarios) {
            let of: Vec<&EvalRow> = rows
                .iter()
                .zip(&labels)
                .filter(|(_, l)| l.as_str() == *name)
                .map(|(r, _)| *r)
                .collect();
            let track = of.first().is_some_and(|r| r.task == "track");
            let column = |r: &EvalRow| {
                controllers
                    .iter()
                    .position(|c| *c == r.controller)
                    .unwrap_or(0)
            };
            let points = |f: &dyn Fn(&EvalRow) -> Option<(f64, bool)>| -> Vec<Point> {
                of.iter()
                    .filter_map(|r| {
                        f(r).map(|(value, hollow)| Point {
                            column: column(r),
                            value,
                            hollow,
                            seed: r.seed,
                        })
                    })
                    .filter(|p| p.value.is_finite())
                    .collect()
            };
            let panels = band.split_evenly((1, 2));
            if track {
                strip_panel(
                    &panels[0],
                    &format!("{name}: mean distance to the front (m)"),
                    &controllers,
                    &points(&|r| r.front_distance_mean_m.map(|v| (v, false))),
                    None,
                )?;
                strip_panel(
                    &panels[1],
                    &format!("{name}: largest gap / even gap"),
                    &controllers,
                    &points(&|r| r.front_gap_ratio_max.map(|v| (v, false))),
                    None,
                )?;
            } else {
                let duration = of.iter().map(|r| r.duration_s).fold(0.0, f64::max);
                strip_panel(
                    &panels[0],
                    &format!("{name}: affected area (m²)"),
                    &controllers,
                    &points(&|r| Some((r.burnt_area_m2, false))),
                    None,
                )?;
                strip_panel(
                    &panels[1],
                    &format!("{name}: fire-out time (s; hollow: not out)"),
                    &controllers,
                    &points(&|r| {
                        Some((
                            r.fire_out_time_s.unwrap_or(r.duration_s),
                            r.fire_out_time_s.is_none(),
                        ))
                    }),
                    Some(duration),
                )?;
            }
        }
        Ok(())
    })
}

/// With two fault plans or more, `eval-faults.png` beside `eval.png`: the plans along x (in
/// the order of `results.csv`), and per scenario × controller a line through the medians of
/// the affected area (left) and of the fire-out time (right; not out = the duration), with
/// a bar over the quartiles. Colour: the controller; marker: the scenario. Suppress runs
/// only. `Ok(None)`: nothing to draw (fewer than two plans).
pub fn render_eval_faults(dir: &Path) -> Result<Option<PathBuf>> {
    init_font();
    let rows: Vec<EvalRow> = read_rows(&dir.join(rundir::EVAL_RESULTS_CSV))?;
    let rows: Vec<&EvalRow> = rows
        .iter()
        .filter(|r| r.completed && r.task == "suppress")
        .collect();
    let mut plans: Vec<&str> = Vec::new();
    let mut scenarios: Vec<&str> = Vec::new();
    let mut controllers: Vec<&str> = Vec::new();
    for r in &rows {
        for (list, v) in [
            (&mut plans, r.faults.as_str()),
            (&mut scenarios, r.scenario.as_str()),
            (&mut controllers, r.controller.as_str()),
        ] {
            if !list.contains(&v) {
                list.push(v);
            }
        }
    }
    if plans.len() < 2 {
        return Ok(None);
    }
    scenarios.truncate(MARKERS);
    let path = dir.join(rundir::EVAL_FAULTS_PNG);
    // Per (scenario, controller, plan): the sorted values of a metric.
    let values = |s: &str, c: &str, p: &str, f: &dyn Fn(&EvalRow) -> f64| -> Vec<f64> {
        let mut v: Vec<f64> = rows
            .iter()
            .filter(|r| r.scenario == s && r.controller == c && r.faults == p)
            .map(|r| f(r))
            .filter(|v| v.is_finite())
            .collect();
        v.sort_by(f64::total_cmp);
        v
    };
    draw_into(&path, (WIDTH, FAULTS_HEIGHT), |root| {
        root.fill(&WHITE)?;
        let (head, body) = root.split_vertically(HEAD_HEIGHT + 40);
        head.draw_text(
            "firefleet eval: medians over the fault plans (bars: quartiles)",
            &font(32.0),
            (30, 14),
        )?;
        // The legend: a colour per controller, a marker per scenario.
        let mut x = 30;
        for (k, c) in controllers.iter().enumerate() {
            let color = PALETTE[k % PALETTE.len()];
            head.draw(&Rectangle::new([(x, 64), (x + 30, 74)], color.filled()))?;
            head.draw_text(c, &font(20.0), (x + 38, 58))?;
            x += 60 + 12 * c.len() as i32;
        }
        x += 30;
        for (k, s) in scenarios.iter().enumerate() {
            marker(&head, k, (x + 8, 69), &BLACK)?;
            head.draw_text(s, &font(20.0), (x + 24, 58))?;
            x += 50 + 12 * s.len() as i32;
        }
        let panels = body.split_evenly((1, 2));
        let metrics: [(&str, &Metric); 2] = [
            ("affected area (m²)", &|r: &EvalRow| r.burnt_area_m2),
            (
                "fire-out time (s; not out = the duration)",
                &|r: &EvalRow| r.fire_out_time_s.unwrap_or(r.duration_s),
            ),
        ];
        for (area, (title, f)) in panels.iter().zip(metrics) {
            let all: Vec<f64> = rows
                .iter()
                .map(|r| f(r))
                .filter(|v| v.is_finite())
                .collect();
            let lo = all.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = all.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
            let names: Vec<String> = plans.iter().map(|p| p.to_string()).collect();
            let mut chart = category_chart(area, title, &names, y_range(lo, hi))?;
            let series = scenarios.len() * controllers.len();
            for (si, s) in scenarios.iter().enumerate() {
                for (ci, c) in controllers.iter().enumerate() {
                    let color = PALETTE[ci % PALETTE.len()];
                    // Side by side around each plan, so the bars do not hide each other.
                    let k = si * controllers.len() + ci;
                    let off = (k as f64 + 0.5) / series as f64 * 0.6 - 0.3;
                    let mut line = Vec::new();
                    for (pi, p) in plans.iter().enumerate() {
                        let v = values(s, c, p, f);
                        if v.is_empty() {
                            continue;
                        }
                        let x = pi as f64 + off;
                        let (q1, med, q3) = (q(&v, 0.25), q(&v, 0.5), q(&v, 0.75));
                        chart.draw_series(LineSeries::new(
                            vec![(x, q1), (x, q3)],
                            color.mix(0.6).stroke_width(2),
                        ))?;
                        line.push((x, med));
                    }
                    chart.draw_series(LineSeries::new(line.clone(), color.stroke_width(2)))?;
                    for at in line {
                        let r = 7;
                        let st = color.filled();
                        match si % MARKERS {
                            0 => chart.draw_series(std::iter::once(Circle::new(at, r, st)))?,
                            1 => chart.draw_series(std::iter::once(TriangleMarker::new(
                                at,
                                r + 1,
                                st,
                            )))?,
                            2 => chart.draw_series(std::iter::once(
                                EmptyElement::at(at)
                                    + Rectangle::new([(-r + 1, -r + 1), (r - 1, r - 1)], st),
                            ))?,
                            _ => chart.draw_series(std::iter::once(Cross::new(
                                at,
                                r,
                                color.stroke_width(3),
                            )))?,
                        };
                    }
                }
            }
        }
        Ok(())
    })?;
    Ok(Some(path))
}

/// A number of a run, to draw.
type Metric = dyn Fn(&EvalRow) -> f64;

/// Scenarios told apart by their marker (more are left out of the faults picture).
const MARKERS: usize = 4;
const FAULTS_HEIGHT: u32 = 640;

/// Marker `k` (circle, triangle, square, cross) centred at pixel `at`.
fn marker<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    k: usize,
    at: (i32, i32),
    color: &RGBColor,
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (x, y) = at;
    let r = 7;
    match k % MARKERS {
        0 => area.draw(&Circle::new(at, r, color.filled()))?,
        1 => area.draw(&Polygon::new(
            vec![(x, y - r), (x - r, y + r - 1), (x + r, y + r - 1)],
            color.filled(),
        ))?,
        2 => area.draw(&Rectangle::new(
            [(x - r + 1, y - r + 1), (x + r - 1, y + r - 1)],
            color.filled(),
        ))?,
        _ => {
            area.draw(&PathElement::new(
                vec![(x - r, y - r), (x + r, y + r)],
                color.stroke_width(3),
            ))?;
            area.draw(&PathElement::new(
                vec![(x - r, y + r), (x + r, y - r)],
                color.stroke_width(3),
            ))?;
        }
    }
    Ok(())
}

/// The y range of a chart of values in `[lo, hi]`: from 0 when none is negative (a count or
/// an area read against its zero, not against its smallest value), with room above.
fn y_range(lo: f64, hi: f64) -> std::ops::Range<f64> {
    let pad = y_pad(lo, hi);
    if lo >= 0.0 {
        0.0..(hi + pad).max(1e-9)
    } else {
        (lo - pad)..(hi + pad)
    }
}

/// A tick label: whole numbers without a fraction ("1620", not "1620.0"), others to three
/// significant digits.
fn tidy_number(v: f64) -> String {
    if !v.is_finite() {
        return String::new();
    }
    if (v - v.round()).abs() <= 1e-9 * v.abs().max(1.0) {
        return format!("{:.0}", v.round() + 0.0);
    }
    let digits = (2 - v.abs().log10().floor() as i32).clamp(0, 9) as usize;
    let s = format!("{v:.digits$}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    s.to_string()
}

/// An eval chart's caption size: 22 px, smaller for a title too long for its panel of
/// `width_px` (a long scenario file name), never below 14 px.
fn caption_px(title: &str, width_px: u32) -> f64 {
    crate::caption_fit_px(title, width_px, 14.0, 22.0)
}

/// The room both eval charts leave above and below their values.
fn y_pad(lo: f64, hi: f64) -> f64 {
    ((hi - lo) * 0.08).max(hi.abs() * 0.02).max(1e-9)
}

type CategoryChart<'a, 'b> = ChartContext<
    'a,
    BitMapBackend<'b>,
    Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
>;

/// A chart (both eval charts) whose x axis is the categories `names` at 0, 1, …, over `y`,
/// with its mesh drawn ([`category_mesh`]).
fn category_chart<'a, 'b>(
    area: &'a DrawingArea<BitMapBackend<'b>, plotters::coord::Shift>,
    title: &str,
    names: &[String],
    y: std::ops::Range<f64>,
) -> Result<CategoryChart<'a, 'b>> {
    let mut chart = ChartBuilder::on(area)
        .caption(title, font(caption_px(title, area.dim_in_pixel().0)))
        .margin(14)
        .margin_right(30)
        .x_label_area_size(46)
        .y_label_area_size(90)
        .build_cartesian_2d(-0.5f64..(names.len() as f64 - 0.5), y)?;
    category_mesh(&mut chart, names)?;
    Ok(chart)
}

/// The mesh of a chart whose x axis is categories at 0, 1, …: each named under its integer,
/// no vertical grid lines.
fn category_mesh(chart: &mut CategoryChart<'_, '_>, names: &[String]) -> Result<()> {
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(names.len() + 2)
        .x_label_formatter(&|x| {
            let k = x.round();
            if (x - k).abs() < 1e-6 && k >= 0.0 && (k as usize) < names.len() {
                names[k as usize].clone()
            } else {
                String::new()
            }
        })
        .y_label_formatter(&|v| tidy_number(*v))
        .label_style(font(18.0))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;
    Ok(())
}

/// Linear-interpolation quantile of sorted values.
fn q(sorted: &[f64], p: f64) -> f64 {
    let h = (sorted.len() - 1) as f64 * p;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
}

/// A seed's sideways offset in [−0.22, 0.22] (golden-ratio spacing: neighbours differ).
fn jitter(seed: u64) -> f64 {
    let f = (seed as f64 * 0.618_033_988_749_895).fract();
    (f - 0.5) * 0.44
}

fn strip_panel(
    area: &DrawingArea<BitMapBackend, plotters::coord::Shift>,
    title: &str,
    controllers: &[&str],
    points: &[Point],
    limit: Option<f64>,
) -> Result<()> {
    let n = controllers.len();
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.value), b.max(p.value))
        });
    let (lo, hi) = if lo.is_finite() {
        (lo, hi.max(limit.unwrap_or(hi)))
    } else {
        (0.0, 1.0)
    };
    let names: Vec<String> = controllers.iter().map(|c| c.to_string()).collect();
    let mut chart = category_chart(area, title, &names, y_range(lo, hi))?;
    if let Some(t) = limit {
        chart.draw_series(DashedLineSeries::new(
            vec![(-0.5, t), (n as f64 - 0.5, t)],
            10,
            6,
            BLACK.mix(0.5).stroke_width(1),
        ))?;
        let above = font(16.0).pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Left,
            plotters::style::text_anchor::VPos::Bottom,
        ));
        chart.draw_series(std::iter::once(Text::new(
            format!("the run's duration, {} s", tidy_number(t)),
            (-0.45, t),
            above,
        )))?;
    }
    for c in 0..n {
        let color = PALETTE[c % PALETTE.len()];
        let mut v: Vec<f64> = points
            .iter()
            .filter(|p| p.column == c)
            .map(|p| p.value)
            .collect();
        if v.is_empty() {
            continue;
        }
        v.sort_by(f64::total_cmp);
        let x = c as f64;
        let (q1, med, q3) = (q(&v, 0.25), q(&v, 0.5), q(&v, 0.75));
        let w = 0.3;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(x - w, q1), (x + w, q3)],
            color.mix(0.15).filled(),
        )))?;
        chart.draw_series(std::iter::once(Rectangle::new(
            [(x - w, q1), (x + w, q3)],
            color.stroke_width(2),
        )))?;
        for (a, b) in [(v[0], q1), (q3, v[v.len() - 1])] {
            chart.draw_series(LineSeries::new(vec![(x, a), (x, b)], color.stroke_width(2)))?;
        }
        chart.draw_series(LineSeries::new(
            vec![(x - w, med), (x + w, med)],
            color.stroke_width(5),
        ))?;
        for p in points.iter().filter(|p| p.column == c) {
            let at = (x + jitter(p.seed), p.value);
            if p.hollow {
                chart.draw_series(std::iter::once(Circle::new(at, 6, color.stroke_width(2))))?;
            } else {
                chart.draw_series(std::iter::once(Circle::new(at, 5, color.filled())))?;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_drop_a_whole_number_s_fraction_and_keep_three_digits() {
        assert_eq!(tidy_number(1620.0), "1620");
        assert_eq!(tidy_number(0.0), "0");
        assert_eq!(tidy_number(-0.0), "0");
        assert_eq!(tidy_number(50000.0), "50000");
        assert_eq!(tidy_number(2.5), "2.5");
        assert_eq!(tidy_number(0.125), "0.125");
        assert_eq!(tidy_number(0.0333333), "0.0333");
        assert_eq!(tidy_number(-12.25), "-12.2");
    }

    #[test]
    fn non_negative_values_are_drawn_from_zero() {
        // Areas of 200 000-240 000 m² against their zero, not against 200 000.
        let r = y_range(200_000.0, 240_000.0);
        assert_eq!(r.start, 0.0);
        assert!(r.end > 240_000.0);
        let r = y_range(-3.0, 5.0);
        assert!(r.start < -3.0 && r.end > 5.0);
        assert!(y_range(0.0, 0.0).end > 0.0);
    }

    #[test]
    fn a_long_title_gets_a_smaller_caption_and_a_short_one_keeps_its_size() {
        assert_eq!(caption_px("lattice-10: affected area (m²)", 700), 22.0);
        let long =
            "a-scenario-file-with-a-very-long-name-indeed: fire-out time (s; hollow: not out)";
        let px = caption_px(long, 700);
        assert!((14.0..22.0).contains(&px), "{px}");
        assert!(0.6 * px * long.chars().count() as f64 <= 700.0 || px == 14.0);
    }

    #[test]
    fn jitter_stays_inside_the_column() {
        for seed in 0..1000 {
            let j = jitter(seed);
            assert!((-0.22..=0.22).contains(&j), "{seed}: {j}");
        }
        assert_ne!(jitter(1), jitter(2));
    }
}
