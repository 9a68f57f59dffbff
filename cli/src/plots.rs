//! The run's figures, as PNG and SVG: the 3D path (desired vs actual, first and last iteration),
//! max |e| per channel against iteration on a log scale, and the last iteration's error curves.
//! These mirror the paper's Figures 6, 7 and 8.

use crate::rundir::{read_iterations, read_trace, traces, Trace};
use plotters::coord::Shift;
use plotters::prelude::*;
use quadhil_controller::learning::{TrialMetrics, CHANNELS};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Why figures were not drawn.
#[derive(Debug)]
pub enum PlotError {
    /// A file of the run could not be read back (verified, streamed).
    Data(quadhil_sim::FileError),
    /// The run directory has no iteration traces to draw.
    NoTraces(PathBuf),
    /// The plots directory could not be made.
    Directory { path: PathBuf, reason: String },
    /// plotters failed drawing (a file not writable, a backend error).
    Draw(String),
    /// The embedded font did not load.
    Font,
}

impl std::fmt::Display for PlotError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PlotError::Data(e) => write!(f, "{e}"),
            PlotError::NoTraces(run) => write!(f, "{} has no traces/iteration-*.csv", run.display()),
            PlotError::Directory { path, reason } => write!(f, "cannot create {}: {reason}", path.display()),
            PlotError::Draw(e) => write!(f, "plotting failed: {e}"),
            PlotError::Font => f.write_str("the embedded DejaVu Sans font did not load"),
        }
    }
}

impl std::error::Error for PlotError {}

impl From<quadhil_sim::FileError> for PlotError {
    fn from(e: quadhil_sim::FileError) -> PlotError {
        PlotError::Data(e)
    }
}

/// plotters draws text with a font we register once (pure Rust, no fontconfig). DejaVu Sans is
/// compiled in (the `dejavu` crate, with its licence), so plots need no system font package.
fn font() -> Result<(), PlotError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let loaded = DONE.get_or_init(|| plotters::style::register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular()).is_ok());
    if *loaded {
        Ok(())
    } else {
        Err(PlotError::Font)
    }
}

const COLOURS: [RGBColor; 6] =
    [RGBColor(31, 119, 180), RGBColor(255, 127, 14), RGBColor(44, 160, 44), RGBColor(214, 39, 40), RGBColor(148, 103, 189), RGBColor(140, 86, 75)];

fn err<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError::Draw(format!("{e:?}"))
}

type PngArea<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type SvgArea<'a> = DrawingArea<SVGBackend<'a>, Shift>;
type Drawn = Result<(), PlotError>;

/// Draws with `draw` into name.png and name.svg.
fn both(dir: &Path, name: &str, size: (u32, u32), draw: &dyn Fn(&PngArea) -> Drawn, draw_svg: &dyn Fn(&SvgArea) -> Drawn) -> Result<Vec<PathBuf>, PlotError> {
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Directory { path: dir.to_path_buf(), reason: e.to_string() })?;
    let png = dir.join(format!("{name}.png"));
    let svg = dir.join(format!("{name}.svg"));
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw(&root)?;
        root.present().map_err(err)?;
    }
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        draw_svg(&root)?;
        root.present().map_err(err)?;
    }
    Ok(vec![png, svg])
}

/// A labelled series for the 2D charts.
struct Series {
    label: String,
    colour: RGBColor,
    dashed: bool,
    points: Vec<(f64, f64)>,
}

/// Largest magnitude drawn: beyond it a span would overflow to infinity.
const LIMIT: f64 = 1e300;
/// Most decades on a log axis: a wider one is cut at the top's 1e-40.
const MAX_DECADES: f64 = 40.0;

/// A drawable axis range for `values`: always finite with lo < hi, whatever the data (none,
/// NaN, infinities, 1e308, all zero or negative on a log axis). The note says what is not shown.
fn axis_range(values: impl Iterator<Item = f64>, log: bool) -> (f64, f64, Option<String>) {
    let finite: Vec<f64> = values.filter(|v| v.is_finite()).map(|v| v.clamp(-LIMIT, LIMIT)).collect();
    if log {
        let pos: Vec<f64> = finite.iter().copied().filter(|v| *v > 0.0).collect();
        if pos.is_empty() {
            return (1e-3, 1.0, Some("no positive finite value to show on a log scale".into()));
        }
        let hi = pos.iter().copied().fold(0.0, f64::max).max(1e-300);
        let mut lo = pos.iter().copied().fold(f64::INFINITY, f64::min).max(1e-300);
        let mut note = (pos.len() < finite.len()).then(|| "zero and negative values not shown".to_string());
        if (hi / lo).log10() > MAX_DECADES {
            lo = hi / 10f64.powf(MAX_DECADES);
            note = Some(format!("values below {lo:.0e} not shown"));
        }
        return (lo / 2.0, hi * 2.0, note);
    }
    if finite.is_empty() {
        return (-1.0, 1.0, Some("no finite value to show".into()));
    }
    let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let pad = if hi > lo { (hi - lo) * 0.08 } else { (lo.abs() * 0.1).max(1e-12) };
    (lo - pad, hi + pad, None)
}

/// The points of `points` that can be drawn in [x0, x1] x [y0, y1].
fn drawable(points: &[(f64, f64)], (x0, x1): (f64, f64), (y0, y1): (f64, f64)) -> Vec<(f64, f64)> {
    points.iter().map(|&(x, y)| (x, y.clamp(-LIMIT, LIMIT))).filter(|(x, y)| (x0..=x1).contains(x) && (y0..=y1).contains(y)).collect()
}

fn titled(title: &str, notes: &[Option<String>]) -> String {
    let notes: Vec<&str> = notes.iter().flatten().map(String::as_str).collect();
    if notes.is_empty() {
        title.to_string()
    } else {
        format!("{title} ({})", notes.join("; "))
    }
}

fn line_chart<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, x_desc: &str, y_desc: &str, log_y: bool, series: &[Series]) -> Drawn
where
    DB::ErrorType: 'static,
{
    let (x0, x1, x_note) = axis_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)), false);
    let (y0, y1, y_note) = axis_range(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)), log_y);
    let title = titled(title, &[x_note, y_note]);
    let mut chart = ChartBuilder::on(root);
    chart.caption(&title, ("sans-serif", 22)).margin(12).x_label_area_size(45).y_label_area_size(80);
    let draw_lines =
        |series: &[Series]| series.iter().map(|s| (s.label.clone(), s.colour, s.dashed, drawable(&s.points, (x0, x1), (y0, y1)))).collect::<Vec<_>>();
    if log_y {
        let mut c = chart.build_cartesian_2d(x0..x1, (y0..y1).log_scale()).map_err(err)?;
        // The log charts are per iteration: whole-number ticks.
        let ticks = (x1 - x0).round().clamp(1.0, 11.0) as usize + 1;
        c.configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .x_labels(ticks)
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| format!("{v:.0e}"))
            .draw()
            .map_err(err)?;
        for (label, colour, dashed, pts) in draw_lines(series) {
            let style = ShapeStyle::from(&colour).stroke_width(2);
            let marker = pts.clone();
            if dashed {
                c.draw_series(DashedLineSeries::new(pts, 6, 4, style)).map_err(err)?
            } else {
                c.draw_series(LineSeries::new(pts, style)).map_err(err)?
            }
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], ShapeStyle::from(&colour).stroke_width(2)));
            c.draw_series(marker.into_iter().map(|p| Circle::new(p, 2, colour.filled()))).map_err(err)?;
        }
        c.configure_series_labels().position(SeriesLabelPosition::UpperRight).background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(err)?;
    } else {
        let mut c = chart.build_cartesian_2d(x0..x1, y0..y1).map_err(err)?;
        c.configure_mesh().x_desc(x_desc).y_desc(y_desc).y_label_formatter(&|v| format!("{v:.1e}")).draw().map_err(err)?;
        for (label, colour, dashed, points) in draw_lines(series) {
            let style = ShapeStyle::from(&colour).stroke_width(2);
            if dashed {
                c.draw_series(DashedLineSeries::new(points, 6, 4, style)).map_err(err)?
            } else {
                c.draw_series(LineSeries::new(points, style)).map_err(err)?
            }
            .label(label)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], ShapeStyle::from(&colour).stroke_width(2)));
        }
        c.configure_series_labels().position(SeriesLabelPosition::UpperRight).background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(err)?;
    }
    Ok(())
}

/// A labelled path: colour, stroke width [px], points.
type Path3 = (String, RGBColor, u32, Vec<(f64, f64, f64)>);

/// At most `max` points of `points`, evenly spaced, the last one kept: plotters draws a polyline
/// of thousands of sub-pixel segments as a ragged band, a few hundred longer ones cleanly.
fn thinned<T: Copy>(points: &[T], max: usize) -> Vec<T> {
    let stride = points.len().div_ceil(max.max(1)).max(1);
    let mut out: Vec<T> = points.iter().copied().step_by(stride).collect();
    if let Some(&last) = points.last() {
        if !(points.len() - 1).is_multiple_of(stride) {
            out.push(last);
        }
    }
    out
}

fn path_chart<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, title: &str, paths: &[Path3]) -> Drawn
where
    DB::ErrorType: 'static,
{
    let axis = |i: usize| axis_range(paths.iter().flat_map(|p| p.3.iter().map(move |q| [q.0, q.1, q.2][i])), false);
    let ((x0, x1, nx), (y0, y1, ny), (z0, z1, nz)) = (axis(0), axis(1), axis(2));
    let (lo, hi) = ([x0, y0, z0], [x1, y1, z1]);
    let title = titled(title, &[nx, ny, nz]);
    let inside = |q: &(f64, f64, f64)| (0..3).all(|i| (lo[i]..=hi[i]).contains(&[q.0, q.1, q.2][i]));
    let mut c =
        ChartBuilder::on(root).caption(&title, ("sans-serif", 22)).margin(12).build_cartesian_3d(lo[0]..hi[0], lo[2]..hi[2], lo[1]..hi[1]).map_err(err)?;
    c.with_projection(|mut p| {
        p.pitch = 0.35;
        p.yaw = 0.7;
        p.scale = 0.85;
        p.into_matrix()
    });
    c.configure_axes().light_grid_style(BLACK.mix(0.1)).max_light_lines(3).draw().map_err(err)?;
    for (label, colour, width, pts) in paths {
        let style = ShapeStyle::from(colour).stroke_width(*width);
        // plotters' 3D axes are (x, vertical, depth): draw (x, z, y) so z is up.
        let pts: Vec<(f64, f64, f64)> = pts.iter().copied().filter(inside).collect();
        c.draw_series(LineSeries::new(thinned(&pts, 400).into_iter().map(|(x, y, z)| (x, z, y)), style))
            .map_err(err)?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    c.configure_series_labels().position(SeriesLabelPosition::UpperLeft).background_style(WHITE.mix(0.85)).border_style(BLACK).draw().map_err(err)?;
    Ok(())
}

fn max_error_series(ms: &[TrialMetrics], tag: &str, dashed: bool) -> Vec<Series> {
    (0..6)
        .map(|c| Series {
            label: format!("{tag}max |e_{}| [{}]", CHANNELS[c], if c < 3 { "m" } else { "rad" }),
            colour: COLOURS[c],
            dashed,
            points: ms.iter().map(|m| (f64::from(m.trial), m.max_abs[c])).collect(),
        })
        .collect()
}

fn error_series(trace: &Trace, tag: &str, dashed: bool) -> Vec<Series> {
    ["x", "y", "z"]
        .iter()
        .enumerate()
        .map(|(i, axis)| Series {
            label: format!("{tag}e_{axis}"),
            colour: COLOURS[i],
            dashed,
            points: trace.time.iter().zip(&trace.error).map(|(t, e)| (*t, e[i])).collect(),
        })
        .collect()
}

fn points(p: &[[f64; 3]]) -> Vec<(f64, f64, f64)> {
    p.iter().map(|v| (v[0], v[1], v[2])).collect()
}

/// Writes the three figures of one run into RUN/plots; returns the files.
pub fn plot_run(run: &Path) -> Result<Vec<PathBuf>, PlotError> {
    font()?;
    let ms = read_iterations(run)?;
    let traces = traces(run);
    let (Some(first), Some(last)) = (traces.first(), traces.last()) else {
        return Err(PlotError::NoTraces(run.to_path_buf()));
    };
    let first_rows = read_trace(&first.1)?;
    let last_rows = read_trace(&last.1)?;
    let out = run.join("plots");
    let mut files = Vec::new();

    // The desired path last and thin, so it stays visible on top of the actual ones.
    let paths: Vec<Path3> = vec![
        (format!("actual, iteration {}", first.0), COLOURS[3], 3, points(&first_rows.position)),
        (format!("actual, iteration {}", last.0), COLOURS[0], 2, points(&last_rows.position)),
        ("desired".into(), BLACK, 1, points(&first_rows.reference)),
    ];
    let title = "Trajectory: x, y, z [m], z up";
    files.extend(both(&out, "path_3d", (900, 750), &|r| path_chart(r, title, &paths), &|r| path_chart(r, title, &paths))?);

    let series = max_error_series(&ms, "", false);
    let title = "Max |e| per channel vs iteration";
    files.extend(both(&out, "max_error", (900, 600), &|r| line_chart(r, title, "iteration", "max |e| (log scale)", true, &series), &|r| {
        line_chart(r, title, "iteration", "max |e| (log scale)", true, &series)
    })?);

    let series = error_series(&last_rows, "", false);
    let title = format!("Tracking errors, iteration {}", last.0);
    files.extend(both(&out, "errors_last", (900, 600), &|r| line_chart(r, &title, "time [s]", "error [m]", false, &series), &|r| {
        line_chart(r, &title, "time [s]", "error [m]", false, &series)
    })?);
    Ok(files)
}

/// Run A solid, run B dashed, in the same max-error and last-iteration-error figures.
pub fn compare(a: &Path, b: &Path, out: &Path) -> Result<Vec<PathBuf>, PlotError> {
    font()?;
    let name = |p: &Path| p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned());
    let (na, nb) = (name(a), name(b));
    let (ma, mb) = (read_iterations(a)?, read_iterations(b)?);
    let last = |p: &Path| -> Result<Trace, PlotError> {
        let t = traces(p);
        let (_, path) = t.last().ok_or_else(|| PlotError::NoTraces(p.to_path_buf()))?;
        Ok(read_trace(path)?)
    };
    let (la, lb) = (last(a)?, last(b)?);
    let mut series = max_error_series(&ma, &format!("{na}: "), false);
    series.truncate(3);
    let mut sb = max_error_series(&mb, &format!("{nb}: "), true);
    sb.truncate(3);
    series.extend(sb);
    let mut files = Vec::new();
    let title = format!("Max position error: {na} (solid) vs {nb} (dashed)");
    files.extend(both(out, "compare_max_error", (1000, 650), &|r| line_chart(r, &title, "iteration", "max |e| [m] (log scale)", true, &series), &|r| {
        line_chart(r, &title, "iteration", "max |e| [m] (log scale)", true, &series)
    })?);
    let mut series = error_series(&la, &format!("{na}: "), false);
    series.extend(error_series(&lb, &format!("{nb}: "), true));
    let title = format!("Last-iteration errors: {na} (solid) vs {nb} (dashed)");
    files.extend(both(out, "compare_errors_last", (1000, 650), &|r| line_chart(r, &title, "time [s]", "error [m]", false, &series), &|r| {
        line_chart(r, &title, "time [s]", "error [m]", false, &series)
    })?);
    Ok(files)
}

/// The sweep's figure: the final max position error (log10) and the iterations to 1 mm against
/// the swept value (or the point's number).
pub fn sweep_plot(dir: &Path, x_desc: &str, errors: &[(f64, f64)], to_1mm: &[(f64, f64)]) -> Result<Vec<PathBuf>, PlotError> {
    font()?;
    let log_errors: Vec<(f64, f64)> = errors.iter().map(|&(x, e)| (x, e.log10())).collect();
    let series = |label: &str, colour: RGBColor, points: &[(f64, f64)]| vec![Series { label: label.into(), colour, dashed: false, points: points.to_vec() }];
    let draw = |top: &str, bottom: &str| {
        let (a, b) = (series(top, COLOURS[0], &log_errors), series(bottom, COLOURS[1], to_1mm));
        (a, b)
    };
    let (errs, iters) = draw("final max position error", "iterations to 1 mm");
    let png = |root: &PngArea| -> Drawn {
        let (upper, lower) = root.split_vertically(360);
        line_chart(&upper, "Final max position error", x_desc, "log10 of the error [m]", false, &errs)?;
        line_chart(&lower, "Iterations to 1 mm (missing: never)", x_desc, "iteration", false, &iters)
    };
    let svg = |root: &SvgArea| -> Drawn {
        let (upper, lower) = root.split_vertically(360);
        line_chart(&upper, "Final max position error", x_desc, "log10 of the error [m]", false, &errs)?;
        line_chart(&lower, "Iterations to 1 mm (missing: never)", x_desc, "iteration", false, &iters)
    };
    both(dir, "sweep", (900, 720), &png, &svg)
}

/// One scheme's runs in a campaign: finished runs' final errors and iterations to 1 mm.
pub struct CampaignSeries<'a> {
    pub scheme: &'a str,
    pub final_errors: Vec<f64>,
    pub iterations_to_1mm: Vec<f64>,
    /// Finished runs: each curve climbs to the share of them that has a value.
    pub finished: usize,
}

/// plots/campaign.png and .svg: per scheme, the share of finished runs whose final error is at
/// most x (log10), and whose iterations to 1 mm are at most k (a curve that stops short of 1:
/// the rest never got within 1 mm, or diverged).
pub fn campaign_plot(dir: &Path, schemes: &[CampaignSeries]) -> Result<Vec<PathBuf>, PlotError> {
    font()?;
    let cdf = |values: &[f64], n: usize, log: bool| -> Vec<(f64, f64)> {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite() && (!log || *x > 0.0)).map(|x| if log { x.log10() } else { x }).collect();
        v.sort_by(f64::total_cmp);
        v.iter().enumerate().map(|(i, &x)| (x, (i + 1) as f64 / n.max(1) as f64)).collect()
    };
    let series = |pick: &dyn Fn(&CampaignSeries) -> Vec<(f64, f64)>| -> Vec<Series> {
        schemes
            .iter()
            .enumerate()
            .map(|(i, s)| Series { label: s.scheme.to_string(), colour: COLOURS[i % COLOURS.len()], dashed: false, points: pick(s) })
            .collect()
    };
    let errors = series(&|s| cdf(&s.final_errors, s.finished, true));
    let iterations = series(&|s| cdf(&s.iterations_to_1mm, s.finished, false));
    let png = |root: &PngArea| -> Drawn {
        let (upper, lower) = root.split_vertically(360);
        line_chart(&upper, "Final max position error (share of finished runs at most x)", "log10 of the error [m]", "share", false, &errors)?;
        line_chart(&lower, "Iterations to 1 mm (share of finished runs)", "iteration", "share", false, &iterations)
    };
    let svg = |root: &SvgArea| -> Drawn {
        let (upper, lower) = root.split_vertically(360);
        line_chart(&upper, "Final max position error (share of finished runs at most x)", "log10 of the error [m]", "share", false, &errors)?;
        line_chart(&lower, "Iterations to 1 mm (share of finished runs)", "iteration", "share", false, &iterations)
    };
    both(dir, "campaign", (900, 720), &png, &svg)
}

#[cfg(test)]
mod tests {
    use super::{axis_range, thinned};

    #[test]
    fn every_axis_range_is_finite_and_bounded() {
        let cases: Vec<Vec<f64>> = vec![
            vec![],
            vec![0.0, 0.0],
            vec![-1.0, -2.0],
            vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY],
            vec![1e308, -1e308],
            vec![1e308, 1e-308],
            vec![5.0],
            vec![1e-12, 3e-3],
        ];
        for values in cases {
            for log in [false, true] {
                let (lo, hi, _) = axis_range(values.iter().copied(), log);
                assert!(lo.is_finite() && hi.is_finite() && lo < hi, "{values:?} log {log}: {lo} {hi}");
                if log {
                    assert!(lo > 0.0 && (hi / lo).log10() <= 41.0, "{values:?}: {lo} {hi}");
                }
            }
        }
        assert!(axis_range([0.0].into_iter(), true).2.is_some(), "a note says why nothing shows");
    }

    #[test]
    fn thinning_keeps_both_ends_and_bounds_the_count() {
        let points: Vec<usize> = (0..4501).collect();
        let t = thinned(&points, 1500);
        assert!(t.len() <= 1501, "{}", t.len());
        assert_eq!((t[0], t[t.len() - 1]), (0, 4500));
        assert!(t.windows(2).all(|w| w[1] > w[0]));
        assert_eq!(thinned(&points[..10], 1500), points[..10].to_vec());
        assert_eq!(thinned(&points[..0], 1500), Vec::<usize>::new());
    }
}
