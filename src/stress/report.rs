//! The plots (one figure per sweep, SVG and PNG) and `summary.md` with each sweep's breaking points.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use super::outcome::{self, Outcome};
use super::results::{self, Row, Status};
use super::{rows_by_sweep, Param, StressError, StressOptions, Sweep, SUMMARY_FILE};
use crate::dataset;
use crate::solve::Method;
use crate::verify::Tolerances;

use crate::plot::FONT_FAMILY;
const FIGURE_SIZE: (u32, u32) = (1800, 900);
/// Panels per figure, rows × columns (one per metric, the last left empty).
const PANELS: (usize, usize) = (2, 4);
/// Errors below this are drawn on the floor of the log axis (an exact solve of noise-free data).
const LOG_FLOOR: f64 = 1e-5;

/// One quantity plotted and judged against a tolerance.
pub struct Metric {
    pub column: &'static str,
    pub title: &'static str,
    /// Short name for summary.md.
    pub name: &'static str,
    pub unit: &'static str,
    pub tolerance: fn(&Tolerances) -> f64,
    /// Measured only by some methods (a verified row without it is left out, not counted as outside).
    pub optional: bool,
}

/// The plotted and judged metrics: `rigcal verify`'s relative checks, then the absolute one.
pub const METRICS: &[Metric] = &[
    Metric {
        column: results::REL_ROT_MAX,
        title: "relative rotation error, worst sensor pair (°)",
        name: "relative rotation",
        unit: "°",
        tolerance: |t| t.relative_rotation_deg,
        optional: false,
    },
    Metric {
        column: results::REL_TRANS_MAX,
        title: "relative translation error, worst sensor pair (m)",
        name: "relative translation",
        unit: " m",
        tolerance: |t| t.relative_translation_m,
        optional: false,
    },
    Metric {
        column: results::HEIGHT_MAX,
        title: "|height error|, worst sensor (m)",
        name: "height",
        unit: " m",
        tolerance: |t| t.height_m,
        optional: false,
    },
    Metric {
        column: results::OVERLAY_MAX,
        title: "lidar returns in the image vs truth, worst lidar RMS (px)",
        name: "lidar-to-camera overlay",
        unit: " px",
        tolerance: |t| t.overlay_rms_px,
        optional: false,
    },
    Metric {
        column: results::REPROJECTION_RMS,
        title: "corner reprojection RMS, gauge removed (px)",
        name: "reprojection RMS",
        unit: " px",
        tolerance: |t| t.reprojection_rms_px,
        optional: false,
    },
    Metric {
        column: results::FOCAL_ABS,
        title: "|focal length error| (%)",
        name: "focal error",
        unit: " %",
        tolerance: |t| t.focal_pct,
        optional: false,
    },
    Metric {
        column: results::ABS_SIGMA_MAX,
        title: "absolute error / stated σ, worst (σ; methods that state σ)",
        name: "absolute error",
        unit: "σ",
        tolerance: |t| t.absolute_sigmas,
        optional: true,
    },
];

/// Whether `method` measured `metric` in any verified row of `rows` (an optional metric of a method that
/// states no σ is left out of the plot and the summary).
fn measures<'a>(rows: impl IntoIterator<Item = &'a Row>, method: Method, metric: &Metric) -> bool {
    !metric.optional
        || rows.into_iter().any(|r| {
            r.method == method && r.status == Status::Ok && r.errors.contains_key(metric.column)
        })
}

fn method_colour(m: Method) -> RGBColor {
    match results::method_name(m).as_str() {
        "paper" => RGBColor(214, 39, 40),
        "exact" => RGBColor(31, 119, 180),
        "joint" => RGBColor(44, 160, 44),
        _ => RGBColor(148, 103, 189),
    }
}

/// The bundled font ([`crate::plot::register_font`]), its failure as an output error.
fn register_font() -> Result<(), StressError> {
    crate::plot::register_font().map_err(|source| StressError::Plot {
        path: PathBuf::from("assets/fonts/DejaVuSans.ttf"),
        source,
    })
}

/// A metric's values over seeds at one grid value for one method; a row that did not get through (or did not
/// measure a metric that is not optional) counts as `+∞`, as does a value stored as `f64::MAX` (not finite).
fn seed_values(rows: &[&Row], method: Method, metric: &Metric) -> Vec<f64> {
    rows.iter()
        .filter(|r| r.method == method)
        .filter_map(|r| match (r.status, r.errors.get(metric.column)) {
            (Status::Ok, Some(v)) if v.is_finite() && *v < f64::MAX => Some(*v),
            (Status::Ok, None) if metric.optional => None,
            _ => Some(f64::INFINITY),
        })
        .collect()
}

fn fmt_value(param: Param, v: f64) -> String {
    let unit = param.unit();
    let n = if param.integer() {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.4}");
        let s = s.trim_end_matches('0').trim_end_matches('.').to_string();
        if s == "-0" {
            "0".into()
        } else {
            s
        }
    };
    match unit {
        "" => n,
        "°" => format!("{n}°"),
        u => format!("{n} {u}"),
    }
}

fn fmt_error(v: f64, unit: &str) -> String {
    if v.is_infinite() {
        "failed".into()
    } else if v.abs() >= 1.0 {
        format!("{v:.2}{unit}")
    } else {
        format!("{v:.3}{unit}")
    }
}

/// Where a pass/fail sequence over the grid changes, in words.
fn breaking_text(sweep: &Sweep, fails: &[bool], tolerance: String) -> String {
    let p = sweep.param;
    let v = |i: usize| fmt_value(p, sweep.values[i]);
    let sym = p.symbol();
    let n = fails.len();
    if n == 0 {
        return "no data".into();
    }
    if fails.iter().all(|&f| !f) {
        return format!(
            "within {tolerance} over the whole sweep ({} … {})",
            v(0),
            v(n - 1)
        );
    }
    if fails.iter().all(|&f| f) {
        return format!(
            "exceeds {tolerance} over the whole sweep ({} … {})",
            v(0),
            v(n - 1)
        );
    }
    let first_fail = fails.iter().position(|&f| f).unwrap_or(0);
    let last_fail = fails.iter().rposition(|&f| f).unwrap_or(0);
    // Passes then fails from one value on.
    if fails[first_fail..].iter().all(|&f| f) {
        return format!(
            "**exceeds {tolerance} from {sym} = {}** (within at {})",
            v(first_fail),
            v(first_fail - 1)
        );
    }
    // Fails up to one value, passes after it.
    if fails[..=last_fail].iter().all(|&f| f) {
        return format!(
            "**exceeds {tolerance} at {sym} ≤ {}** (within from {})",
            v(last_fail),
            v(last_fail + 1)
        );
    }
    let list = |want: bool| {
        (0..n)
            .filter(|&i| fails[i] == want)
            .map(v)
            .collect::<Vec<_>>()
            .join(", ")
    };
    format!(
        "**exceeds {tolerance} at {sym} = {}**; within at {}",
        list(true),
        list(false)
    )
}

/// The run's verdict on loudness: how many rows broke silently, over every sweep and method.
fn loudness_headline(
    opts: &StressOptions,
    grouped: &[(&Sweep, BTreeMap<usize, Vec<&Row>>)],
) -> String {
    let mut silent = Vec::new();
    for (sweep, by_value) in grouped {
        for &m in &opts.methods {
            let n = outcome::tally(by_value, m, &opts.tolerances).count(Outcome::Silent);
            if n > 0 {
                silent.push(format!(
                    "{} `{}` ×{n}",
                    results::method_name(m),
                    sweep.param.name()
                ));
            }
        }
    }
    if silent.is_empty() {
        format!(
            "**Every break is loud**: no row anywhere on the grid has every sensor reported calibrated while a \
             metric is beyond {}× its tolerance (a metric the method met on that seed at the sweep's first \
             value); where the solve could not calibrate, it said so (`\"calibrated\": false`, exit 3), and where \
             a break follows a field it does not estimate, it had said the nominal stands in (`from_nominal`, \
             exit 4).\n\n",
            outcome::BREAK_FACTOR
        )
    } else {
        format!(
            "**Silent failures** (every sensor reported calibrated, a metric beyond {}× its tolerance): {}.\n\n",
            outcome::BREAK_FACTOR,
            silent.join(", ")
        )
    }
}

/// One method's outcomes over a sweep, in words (module [`outcome`]).
fn loudness_line(
    sweep: &Sweep,
    by_value: &BTreeMap<usize, Vec<&Row>>,
    method: Method,
    t: &Tolerances,
) -> String {
    let tally = outcome::tally(by_value, method, t);
    let total: usize = tally.counts.values().sum();
    if total == 0 {
        return String::new();
    }
    let mut line = format!(
        "- **{}** outcomes ({total} rows): {} pass, {} miss a tolerance by < {}×, {} refused loudly (not \
         calibrated), {}{} silent",
        results::method_name(method),
        tally.count(Outcome::Pass),
        tally.count(Outcome::Miss),
        outcome::BREAK_FACTOR,
        tally.count(Outcome::Refused),
        match tally.count(Outcome::Flagged) {
            0 => String::new(),
            n => format!(
                "{n} broken where the solve said the nominal stands in (exit 4) or the result is imprecise \
                 (flagged), "
            ),
        },
        tally.count(Outcome::Silent),
    );
    if !tally.silent_at.is_empty() {
        line.push_str(&format!(
            " (**at {} = {}**)",
            sweep.param.symbol(),
            tally
                .silent_at
                .iter()
                .map(|&i| fmt_value(sweep.param, sweep.values[i]))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    if !tally.broken_at_base.is_empty() {
        line.push_str(&format!(
            "; not judged, beyond {}× already at {}: {}",
            outcome::BREAK_FACTOR,
            fmt_value(sweep.param, sweep.values[0]),
            tally.broken_at_base.join(", ")
        ));
    }
    line.push_str(".\n");
    line
}

/// Writes every sweep's plot and summary.md; returns the files written.
pub fn write(
    opts: &StressOptions,
    rows: &[Row],
    complete: bool,
) -> Result<Vec<PathBuf>, StressError> {
    register_font()?;
    let mut files = Vec::new();
    let grouped = rows_by_sweep(&opts.sweeps, rows);
    for (sweep, by_value) in &grouped {
        files.extend(plot_sweep(opts, sweep, by_value)?);
    }
    let md = summary(opts, &grouped, complete);
    let path = opts.out.join(SUMMARY_FILE);
    dataset::write_atomic(&path, md.as_bytes())?;
    files.push(path);
    Ok(files)
}

// Long: summary.md in file order — the settings, the loudness headline, then per sweep its breaking points,
// its loudness lines and its table.
fn summary(
    opts: &StressOptions,
    grouped: &[(&Sweep, BTreeMap<usize, Vec<&Row>>)],
    complete: bool,
) -> String {
    let t = &opts.tolerances;
    let mut s = String::new();
    s.push_str(&format!(
        "# rigcal stress: `{}`\n\nOne parameter changed at a time, every other at {}; {} seed{} per \
         grid point; methods {}. Breaking points are judged on the **worst seed** at each grid value (a solve that \
         failed counts as outside). Tolerances (`rigcal verify`'s): relative errors of every sensor pair {}° \
         (total angle) and {} m, every sensor's height {} m, each lidar's returns in the image {} px RMS off the \
         truth's, ground-truth corners {} px RMS with the gauge (the rig's mean x, y and heading) removed, focal \
         length {} %; absolute errors (each sensor's pose, the gauge) within {}σ of the σ the calibration states \
         (only methods that state one). Columns and parameters: docs/stress.md.\n\n",
        opts.scenario.scenario.name,
        match opts.base {
            super::Base::Scenario => format!("the scenario's value ({})", opts.scenario.origin),
            super::Base::Quiet => format!(
                "the scenario's value ({}) with every sensor's noise off (`--base quiet`)",
                opts.scenario.origin
            ),
        },
        opts.seeds,
        if opts.seeds == 1 { "" } else { "s" },
        opts.methods
            .iter()
            .map(|&m| format!("`{}`", results::method_name(m)))
            .collect::<Vec<_>>()
            .join(", "),
        t.relative_rotation_deg,
        t.relative_translation_m,
        t.height_m,
        t.overlay_rms_px,
        t.reprojection_rms_px,
        t.focal_pct,
        t.absolute_sigmas
    ));
    if !complete {
        s.push_str("**Incomplete run**: some grid points have no results yet; rerun the same command to finish.\n\n");
    }
    s.push_str(&loudness_headline(opts, grouped));
    for (sweep, by_value) in grouped {
        let p = sweep.param;
        let all_rows: Vec<&Row> = by_value.values().flatten().copied().collect();
        let shown: Vec<(Method, Vec<&Metric>)> = opts
            .methods
            .iter()
            .map(|&m| {
                let metrics = METRICS
                    .iter()
                    .filter(|metric| measures(all_rows.iter().copied(), m, metric))
                    .collect();
                (m, metrics)
            })
            .collect();
        s.push_str(&format!(
            "## {} (`{}`{})\n\n{}. Grid: {}.\n\n",
            p.symbol(),
            p.name(),
            if p.unit().is_empty() {
                String::new()
            } else {
                format!(", {}", p.unit())
            },
            p.description(),
            sweep
                .values
                .iter()
                .map(|&v| fmt_value(p, v))
                .collect::<Vec<_>>()
                .join(", ")
        ));
        for (m, metrics) in &shown {
            let m = *m;
            s.push_str(&format!("- **{}**:", results::method_name(m)));
            let mut parts = Vec::new();
            for metric in metrics {
                let tol = (metric.tolerance)(t);
                let worst: Vec<f64> = (0..sweep.values.len())
                    .map(|i| {
                        by_value
                            .get(&i)
                            .map(|r| seed_values(r, m, metric))
                            .filter(|v| !v.is_empty())
                            .map_or(f64::NAN, |v| v.iter().copied().fold(f64::MIN, f64::max))
                    })
                    .collect();
                if worst.iter().all(|v| v.is_nan()) {
                    continue;
                }
                let fails: Vec<bool> = worst.iter().map(|&v| v.is_nan() || v > tol).collect();
                parts.push(format!(
                    "{} {}",
                    metric.name,
                    breaking_text(sweep, &fails, format!("{}{}", tol, metric.unit))
                ));
            }
            s.push_str(&format!(" {}.\n", parts.join("; ")));
        }
        for &m in &opts.methods {
            s.push_str(&loudness_line(sweep, by_value, m, t));
        }
        // The medians, one row per grid value.
        s.push_str("\n| ");
        s.push_str(p.symbol());
        for (m, metrics) in &shown {
            for metric in metrics {
                s.push_str(&format!(" | {} {}", results::method_name(*m), metric.name));
            }
            s.push_str(&format!(" | {} warnings", results::method_name(*m)));
        }
        s.push_str(" |\n|---");
        let columns: usize = shown.iter().map(|(_, metrics)| metrics.len() + 1).sum();
        s.push_str(&"|---".repeat(columns));
        s.push_str("|\n");
        for (i, &v) in sweep.values.iter().enumerate() {
            let rows = by_value.get(&i).cloned().unwrap_or_default();
            s.push_str(&format!("| {}", fmt_value(p, v)));
            for (m, metrics) in &shown {
                let m = *m;
                for metric in metrics {
                    let vals = seed_values(&rows, m, metric);
                    s.push_str(&format!(
                        " | {}",
                        if vals.is_empty() {
                            "—".into()
                        } else {
                            fmt_error(crate::stats::median(vals), metric.unit)
                        }
                    ));
                }
                let mut warns: BTreeMap<&str, usize> = BTreeMap::new();
                for r in rows.iter().filter(|r| r.method == m) {
                    for (k, n) in &r.warnings {
                        *warns.entry(k.as_str()).or_default() += n;
                    }
                }
                s.push_str(&format!(
                    " | {}",
                    if warns.is_empty() {
                        "—".into()
                    } else {
                        warns
                            .iter()
                            .map(|(k, n)| format!("{k} ×{n}"))
                            .collect::<Vec<_>>()
                            .join(", ")
                    }
                ));
            }
            s.push_str(" |\n");
        }
        s.push_str(&format!(
            "\nMedians over seeds (warnings: totals over seeds). ![{0}]({0}.svg)\n\n",
            p.name()
        ));
    }
    s
}

fn draw_err<E: std::fmt::Debug>(path: &Path) -> impl Fn(E) -> StressError + '_ {
    move |e| StressError::Plot {
        path: path.to_path_buf(),
        source: crate::plot::draw_error(e),
    }
}

/// `OUT/<param>.svg` and `OUT/<param>.png`.
fn plot_sweep(
    opts: &StressOptions,
    sweep: &Sweep,
    by_value: &BTreeMap<usize, Vec<&Row>>,
) -> Result<Vec<PathBuf>, StressError> {
    let svg_path = opts.out.join(format!("{}.svg", sweep.param.name()));
    let png_path = opts.out.join(format!("{}.png", sweep.param.name()));
    {
        let mut svg = String::new();
        {
            let root = SVGBackend::with_string(&mut svg, FIGURE_SIZE).into_drawing_area();
            draw_figure(&root, opts, sweep, by_value).map_err(draw_err(&svg_path))?;
            root.present().map_err(draw_err(&svg_path))?;
        }
        dataset::write_atomic(&svg_path, svg.as_bytes())?;
    }
    let (w, h) = FIGURE_SIZE;
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, FIGURE_SIZE).into_drawing_area();
        draw_figure(&root, opts, sweep, by_value).map_err(draw_err(&png_path))?;
        root.present().map_err(draw_err(&png_path))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| StressError::Output {
        path: png_path.clone(),
        message: "plot buffer does not match the figure size",
    })?;
    let png = crate::plot::png_bytes(&img, true).map_err(|source| StressError::Plot {
        path: png_path.clone(),
        source,
    })?;
    dataset::write_atomic(&png_path, &png)?;
    Ok(vec![svg_path, png_path])
}

fn to_axis(v: f64, log: bool) -> f64 {
    if log {
        v.log10()
    } else {
        v
    }
}

/// The value at `v` on a log10 axis, to three significant digits.
fn log_label(v: f64) -> String {
    let x = 10f64.powf(v);
    if (1e-3..1e4).contains(&x) {
        let decimals = (2 - x.log10().floor() as i32).max(0) as usize;
        let s = format!("{x:.decimals$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        format!("{x:.0e}")
    }
}

/// A grid value on the plot's x axis and its seeds' log10 errors.
type SeedPoint = (f64, Vec<f64>);

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

// Long: one figure's layers (axes, bands, per-method series, break markers, legend) in drawing order.
fn draw_figure<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    opts: &StressOptions,
    sweep: &Sweep,
    by_value: &BTreeMap<usize, Vec<&Row>>,
) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let p = sweep.param;
    let title = format!(
        "{}{} — {} ({}), {} seed{}: median line, band = seed min…max",
        opts.scenario.scenario.name,
        if opts.base == super::Base::Quiet {
            " (quiet base)"
        } else {
            ""
        },
        p.symbol(),
        p.name(),
        opts.seeds,
        if opts.seeds == 1 { "" } else { "s" }
    );
    let root = root.titled(&title, (FONT_FAMILY, 22))?;
    let panels = root.split_evenly(PANELS);
    let xs: Vec<f64> = sweep
        .values
        .iter()
        .map(|&v| to_axis(v, sweep.log))
        .collect();
    let (mut x0, mut x1) = (
        xs.iter().copied().fold(f64::MAX, f64::min),
        xs.iter().copied().fold(f64::MIN, f64::max),
    );
    if x1 - x0 < 1e-12 {
        x0 -= 0.5;
        x1 += 0.5;
    }
    let pad = (x1 - x0) * 0.03;
    let x_desc = if p.unit().is_empty() {
        p.name().to_string()
    } else {
        format!("{} ({})", p.name(), p.unit())
    };
    for (panel, metric) in panels.iter().zip(METRICS) {
        let tol = (metric.tolerance)(&opts.tolerances);
        // Per method: (x, seed values) for every grid value.
        let series: Vec<(Method, Vec<SeedPoint>)> = opts
            .methods
            .iter()
            .filter(|&&m| measures(by_value.values().flatten().copied(), m, metric))
            .map(|&m| {
                let pts = (0..sweep.values.len())
                    .filter_map(|i| {
                        let vals = seed_values(by_value.get(&i)?, m, metric);
                        (!vals.is_empty()).then(|| {
                            (
                                xs[i],
                                vals.iter().map(|v| v.max(LOG_FLOOR).log10()).collect(),
                            )
                        })
                    })
                    .collect();
                (m, pts)
            })
            .collect();
        let finite = series
            .iter()
            .flat_map(|(_, pts)| pts.iter().flat_map(|(_, v)| v.iter().copied()))
            .filter(|v| v.is_finite());
        let (lo, hi) = finite.fold((tol.log10(), tol.log10()), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
        let (y0, y1) = ((lo - 0.3).floor(), (hi + 0.3).ceil());
        let mut chart = ChartBuilder::on(panel)
            .caption(metric.title, (FONT_FAMILY, 17))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d((x0 - pad)..(x1 + pad), y0..y1)?;
        let log_x = sweep.log;
        let x_fmt = move |v: &f64| {
            if log_x {
                log_label(*v)
            } else {
                let s = format!("{v:.3}");
                s.trim_end_matches('0').trim_end_matches('.').to_string()
            }
        };
        chart
            .configure_mesh()
            .x_desc(x_desc.as_str())
            .y_desc("log scale")
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&|v| {
                // Decades only (the mesh may put ticks between them).
                if (v - v.round()).abs() < 1e-6 {
                    log_label(v.round())
                } else {
                    String::new()
                }
            })
            .label_style((FONT_FAMILY, 13))
            .axis_desc_style((FONT_FAMILY, 14))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()?;
        for (m, pts) in &series {
            let c = method_colour(*m);
            let clamp = |v: f64| if v.is_finite() { v } else { y1 };
            let band: Vec<(f64, f64)> = pts
                .iter()
                .map(|(x, v)| (*x, clamp(v.iter().copied().fold(f64::MAX, f64::min))))
                .chain(
                    pts.iter()
                        .rev()
                        .map(|(x, v)| (*x, clamp(v.iter().copied().fold(f64::MIN, f64::max)))),
                )
                .collect();
            if pts.len() > 1 {
                chart.draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled())))?;
            }
            chart
                .draw_series(LineSeries::new(
                    pts.iter()
                        .map(|(x, v)| (*x, clamp(crate::stats::median(v.to_vec())))),
                    c.stroke_width(2),
                ))?
                .label(results::method_name(*m))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
            chart.draw_series(pts.iter().flat_map(|(x, v)| {
                v.iter()
                    .map(move |y| Circle::new((*x, clamp(*y)), 3, c.filled()))
            }))?;
        }
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x0 - pad, tol.log10()), (x1 + pad, tol.log10())],
                8,
                5,
                BLACK.stroke_width(1),
            ))?
            .label(format!("tolerance {tol}{}", metric.unit))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], BLACK));
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font((FONT_FAMILY, 13))
            .background_style(WHITE.mix(0.8))
            .border_style(RGBColor(200, 200, 200))
            .draw()?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sweep(values: &[f64]) -> Sweep {
        Sweep {
            param: Param::RangeNoiseM,
            values: values.to_vec(),
            log: false,
        }
    }

    #[test]
    fn breaking_points_read_the_way_the_curve_goes() {
        let s = sweep(&[0.0, 0.02, 0.04, 0.06]);
        let t = "0.05°".to_string();
        assert_eq!(
            breaking_text(&s, &[false, false, true, true], t.clone()),
            "**exceeds 0.05° from range σ = 0.04 m** (within at 0.02 m)"
        );
        assert_eq!(
            breaking_text(&s, &[true, false, false, false], t.clone()),
            "**exceeds 0.05° at range σ ≤ 0 m** (within from 0.02 m)"
        );
        assert!(
            breaking_text(&s, &[false; 4], t.clone()).starts_with("within 0.05° over the whole")
        );
        assert!(
            breaking_text(&s, &[true; 4], t.clone()).starts_with("exceeds 0.05° over the whole")
        );
        assert_eq!(
            breaking_text(&s, &[true, false, true, false], t),
            "**exceeds 0.05° at range σ = 0 m, 0.04 m**; within at 0.02 m, 0.06 m"
        );
    }

    #[test]
    fn log_axis_labels_have_three_significant_digits() {
        assert_eq!(log_label(0.2_f64.log10()), "0.2");
        assert_eq!(log_label(1.5849_f64.log10()), "1.58");
        assert_eq!(log_label(15.8489_f64.log10()), "15.8");
        assert_eq!(log_label(2.0), "100");
        assert_eq!(log_label(-3.0), "0.001");
    }

    #[test]
    fn failed_rows_count_as_infinite_error() {
        let ok = {
            let mut r = Row::failed(
                Param::RangeNoiseM,
                0.0,
                0,
                Method::Paper,
                Status::Ok,
                String::new(),
            );
            r.errors.insert(results::REL_ROT_MAX.into(), 0.01);
            r
        };
        let bad = Row::failed(
            Param::RangeNoiseM,
            0.0,
            1,
            Method::Paper,
            Status::SolveFailed,
            "x".into(),
        );
        let v = seed_values(&[&ok, &bad], Method::Paper, &METRICS[0]);
        assert_eq!(v, vec![0.01, f64::INFINITY]);
        // An optional metric (absolute error over the stated σ) a verified row lacks is left out; a failed
        // row still counts as outside; a non-finite value stored as f64::MAX too.
        let abs = METRICS
            .iter()
            .find(|m| m.column == results::ABS_SIGMA_MAX)
            .unwrap();
        assert!(abs.optional);
        assert_eq!(
            seed_values(&[&ok, &bad], Method::Paper, abs),
            vec![f64::INFINITY]
        );
        assert!(!measures([&ok, &bad], Method::Paper, abs));
        let mut huge = ok.clone();
        huge.errors.insert(results::ABS_SIGMA_MAX.into(), f64::MAX);
        assert_eq!(
            seed_values(&[&huge], Method::Paper, abs),
            vec![f64::INFINITY]
        );
        assert!(measures([&huge], Method::Paper, abs));
        assert_eq!(crate::stats::median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(crate::stats::median(vec![1.0, 2.0]), 1.5);
    }
}
