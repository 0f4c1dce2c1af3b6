//! Parameter sweeps: one scenario run over a grid of two parameters, in parallel
//! (rayon), with a progress bar (indicatif), written as a CSV grid and a heatmap.
//!
//! An axis is `NAME=START:END:COUNT` (COUNT values from START to END inclusive, evenly
//! spaced). A run that the controller refuses (`invalid`), that faults (`fault`), whose
//! error grew past [`DIVERGED_MM`] (`diverged`), or that simply did not reach the end of
//! the path in the scenario's duration (`unfinished`) keeps its cell, marked, in the CSV
//! and on the heatmap: nothing is dropped.

use std::path::{Path, PathBuf};
use std::time::Instant;

use controller_core::controller::followed_shape;
use indicatif::{ProgressBar, ProgressStyle};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use rayon::prelude::*;

use crate::analysis::error::WriteError;
use crate::analysis::plots::{Figure, render, viridis};
use crate::closed_loop::metrics::PathShapes;
use crate::closed_loop::sim::{Measures, RunReport, SimError, path_shapes, simulate_measuring};
use crate::scenarios::paths::PathSpecError;
use crate::scenarios::scenario::Scenario;

/// A parameter a sweep can vary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Param {
    /// β, 1/s.
    Beta,
    /// Tissue speed, m/s.
    VTissue,
    /// λ, 1/s.
    Lambda,
    /// γ.
    Gamma,
    /// Control period, s.
    Ts,
    /// The pose estimator's gain (the scenario must have an estimator).
    EstimatorGain,
    /// The tracker's position noise (RMS), m.
    PositionNoise,
    /// The incision point's motion amplitude (the length of its amplitude vector, in
    /// the same direction; peak-to-peak is twice it), m. The scenario must have an
    /// `[incision_motion]`.
    IncisionAmplitude,
    /// The incision point's motion frequency (every axis), Hz.
    IncisionFrequency,
}

impl Param {
    const ALL: [(&'static str, Self); 9] = [
        ("beta", Self::Beta),
        ("v_tissue", Self::VTissue),
        ("lambda", Self::Lambda),
        ("gamma", Self::Gamma),
        ("ts", Self::Ts),
        ("estimator_gain", Self::EstimatorGain),
        ("position_noise", Self::PositionNoise),
        ("incision_amplitude", Self::IncisionAmplitude),
        ("incision_frequency", Self::IncisionFrequency),
    ];

    /// The name used on the command line and in files.
    #[must_use]
    pub fn name(self) -> &'static str {
        Self::ALL.iter().find(|(_, p)| *p == self).map_or("?", |(n, _)| n)
    }

    /// Its unit.
    #[must_use]
    pub fn unit(self) -> &'static str {
        match self {
            Self::Beta | Self::Lambda => "1/s",
            Self::VTissue => "m/s",
            Self::Gamma | Self::EstimatorGain => "-",
            Self::Ts => "s",
            Self::PositionNoise | Self::IncisionAmplitude => "m",
            Self::IncisionFrequency => "Hz",
        }
    }

    fn apply(self, s: &mut Scenario, v: f64) -> Result<(), ParamError> {
        let c = &mut s.config;
        match self {
            Self::Beta => c.beta_per_s = v as f32,
            Self::VTissue => c.v_tissue_m_s = v as f32,
            Self::Lambda => c.lambda_per_s = v as f32,
            Self::Gamma => c.gamma = v as f32,
            Self::Ts => c.period_s = v as f32,
            Self::EstimatorGain => match &mut c.estimator {
                Some(e) => e.gain = v as f32,
                None => return Err(ParamError::NoEstimator),
            },
            Self::PositionNoise if !(v.is_finite() && v >= 0.0) => {
                return Err(ParamError::NegativeNoise(v));
            }
            Self::PositionNoise => s.tracker.position_noise_rms_m = v,
            Self::IncisionAmplitude | Self::IncisionFrequency => {
                let Some(m) = &mut s.incision_motion else {
                    return Err(ParamError::NoIncisionMotion);
                };
                if self == Self::IncisionFrequency {
                    m.frequency_hz = [v; 3];
                } else {
                    let a = nalgebra::Vector3::from(m.amplitude_m);
                    let dir =
                        if a.norm() > 0.0 { a / a.norm() } else { nalgebra::Vector3::new(0.0, 1.0, 1.0) / 2f64.sqrt() };
                    m.amplitude_m = (dir * v).into();
                }
                let latency = s.tracker.latency_s;
                m.validate(latency).map_err(|(field, what)| ParamError::IncisionMotion { field, what })?;
            }
        }
        Ok(())
    }
}

/// Why a value cannot be given to a parameter of the scenario.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// `estimator_gain` of a scenario without an estimator.
    #[error("the scenario has no [controller.estimator]")]
    NoEstimator,
    /// A negative (or not finite) noise RMS.
    #[error("position_noise {0} m: a noise RMS is at least 0")]
    NegativeNoise(f64),
    /// An incision motion parameter of a scenario whose R does not move.
    #[error("the scenario has no [incision_motion]")]
    NoIncisionMotion,
    /// The incision motion refuses the value.
    #[error("incision_motion.{field}: {what}")]
    IncisionMotion {
        /// The field.
        field: &'static str,
        /// What is wrong.
        what: String,
    },
}

/// Why `NAME=START:END:COUNT` is not an axis.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AxisError {
    /// No `=`.
    #[error("`{0}`: expected NAME=START:END:COUNT")]
    NotAnAxis(String),
    /// No such parameter.
    #[error("unknown parameter `{name}`: one of {names}")]
    UnknownParameter {
        /// The name given.
        name: String,
        /// The parameters there are.
        names: String,
    },
    /// Not three numbers separated by `:`.
    #[error("`{0}`: expected START:END:COUNT")]
    NotARange(String),
    /// START or END is not a number.
    #[error("{what} `{text}` is not a number")]
    NotANumber {
        /// `START` or `END`.
        what: &'static str,
        /// What was given.
        text: String,
    },
    /// COUNT is not a whole number.
    #[error("COUNT `{0}` is not a whole number")]
    NotACount(String),
    /// START or END not finite, or COUNT not in 1..=1000.
    #[error("START and END must be finite and COUNT in 1..=1000")]
    OutOfRange,
}

/// Why a sweep's grid is refused before it runs.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SweepError {
    /// Both axes sweep the same parameter.
    #[error("--x and --y both sweep `{0}`: choose two parameters")]
    SameParameter(&'static str),
    /// A value of an axis the scenario cannot take.
    #[error("{flag} {param}={value}: {error}")]
    Value {
        /// `--x` or `--y`.
        flag: &'static str,
        /// The parameter.
        param: &'static str,
        /// The value.
        value: f64,
        /// Why not.
        error: ParamError,
    },
}

/// One axis of a sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct Axis {
    /// The parameter.
    pub param: Param,
    /// Its values.
    pub values: Vec<f64>,
}

impl std::str::FromStr for Axis {
    type Err = AxisError;

    fn from_str(s: &str) -> Result<Self, AxisError> {
        let (name, range) = s.split_once('=').ok_or_else(|| AxisError::NotAnAxis(s.to_owned()))?;
        let param = Param::ALL.iter().find(|(n, _)| *n == name).map(|(_, p)| *p).ok_or_else(|| {
            let names: Vec<&str> = Param::ALL.iter().map(|(n, _)| *n).collect();
            AxisError::UnknownParameter { name: name.to_owned(), names: names.join(", ") }
        })?;
        let parts: Vec<&str> = range.split(':').collect();
        let [a, b, n] = parts.as_slice() else {
            return Err(AxisError::NotARange(range.to_owned()));
        };
        let a: f64 = a.parse().map_err(|_| AxisError::NotANumber { what: "START", text: (*a).to_owned() })?;
        let b: f64 = b.parse().map_err(|_| AxisError::NotANumber { what: "END", text: (*b).to_owned() })?;
        let n: usize = n.parse().map_err(|_| AxisError::NotACount((*n).to_owned()))?;
        if !(a.is_finite() && b.is_finite()) || n == 0 || n > 1000 {
            return Err(AxisError::OutOfRange);
        }
        let values = if n == 1 { vec![a] } else { (0..n).map(|i| a + (b - a) * i as f64 / (n - 1) as f64).collect() };
        Ok(Self { param, values })
    }
}

/// What a heatmap shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Metric {
    /// Path error RMS (sampled path), mm.
    #[value(alias = "path_rms")]
    PathRms,
    /// Path error max, mm.
    #[value(alias = "path_max")]
    PathMax,
    /// Path error RMS against the continuous curve, mm.
    #[value(alias = "path_true_rms")]
    PathTrueRms,
    /// RCM error RMS, mm.
    #[value(alias = "rcm_rms")]
    RcmRms,
    /// RCM error max, mm.
    #[value(alias = "rcm_max")]
    RcmMax,
    /// Time to the end of the path (approach and insertion), s.
    Duration,
    /// Command smoothness: the largest change of the commanded angular velocity between
    /// consecutive insertion periods, rad/s.
    #[value(alias = "twist_change")]
    TwistChange,
}

impl Metric {
    /// Its value in a report.
    #[must_use]
    pub fn of(self, r: &RunReport) -> f64 {
        match self {
            Self::PathRms => r.path_error_mm.rms,
            Self::PathMax => r.path_error_mm.max,
            Self::PathTrueRms => r.path_error_true_mm.rms,
            Self::RcmRms => r.rcm_error_mm.rms,
            Self::RcmMax => r.rcm_error_mm.max,
            Self::Duration => (r.approach_steps + r.insertion_steps) as f64 * r.ts,
            Self::TwistChange => r.twist_change_max.angular_rad_s,
        }
    }

    /// The command-line name (`path-rms`, …).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::PathRms => "path-rms",
            Self::PathMax => "path-max",
            Self::PathTrueRms => "path-true-rms",
            Self::RcmRms => "rcm-rms",
            Self::RcmMax => "rcm-max",
            Self::Duration => "duration",
            Self::TwistChange => "twist-change",
        }
    }

    /// Name and unit.
    #[must_use]
    pub fn label(self) -> &'static str {
        match self {
            Self::PathRms => "path error RMS, mm",
            Self::PathMax => "path error max, mm",
            Self::PathTrueRms => "path error RMS (continuous curve), mm",
            Self::RcmRms => "RCM error RMS, mm",
            Self::RcmMax => "RCM error max, mm",
            Self::Duration => "time to the end of the path, s",
            Self::TwistChange => "largest change of the commanded angular velocity per period, rad/s",
        }
    }
}

/// An RCM or path error above this (mm, in insertion) marks a run that did not reach
/// the end as diverged rather than unfinished: the firmware's default RCM fault limit.
pub const DIVERGED_MM: f64 = 1.0;

/// How a run of the grid ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Status {
    /// Reached the end of the path.
    Ok,
    /// The controller refused the configuration (e.g. β outside (−2/Ts, 0)).
    Invalid(String),
    /// The run stopped on an error.
    Fault(String),
    /// It did not reach the end, and its error grew past [`DIVERGED_MM`].
    Diverged,
    /// It did not reach the end of the path within the scenario's duration.
    Unfinished,
}

impl Status {
    /// The CSV word.
    #[must_use]
    pub fn word(&self) -> &'static str {
        match self {
            Self::Ok => "ok",
            Self::Invalid(_) => "invalid",
            Self::Fault(_) => "fault",
            Self::Diverged => "diverged",
            Self::Unfinished => "unfinished",
        }
    }
}

/// One cell of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Cell {
    /// x value.
    pub x: f64,
    /// y value.
    pub y: f64,
    /// The metric (NaN unless `Ok`).
    pub value: f64,
    /// How it ended.
    pub status: Status,
    /// Control periods run.
    pub steps: u64,
}

/// A finished sweep.
#[derive(Debug, Clone)]
pub struct SweepResult {
    /// x axis.
    pub x: Axis,
    /// y axis.
    pub y: Axis,
    /// The metric.
    pub metric: Metric,
    /// Cells, row by row (y outer, x inner).
    pub cells: Vec<Cell>,
    /// Wall time of the whole grid, s.
    pub wall_s: f64,
    /// Control periods run in all.
    pub steps: u64,
}

impl SweepResult {
    /// Closed-loop control periods per second of wall time.
    #[must_use]
    pub fn steps_per_s(&self) -> f64 {
        if self.wall_s > 0.0 { self.steps as f64 / self.wall_s } else { 0.0 }
    }
}

/// Whether the grid means something for `base`, before any run: two different
/// parameters, each one the scenario has (an estimator gain needs an estimator, an
/// incision amplitude a moving R), and values it can take (a noise is not negative).
/// A value the controller's configuration refuses stays a cell marked invalid.
///
/// # Errors
/// What is wrong, with the parameter and the value.
pub fn check_grid(base: &Scenario, x: &Axis, y: &Axis) -> Result<(), SweepError> {
    if x.param == y.param {
        return Err(SweepError::SameParameter(x.param.name()));
    }
    for (flag, axis) in [("--x", x), ("--y", y)] {
        for &v in &axis.values {
            axis.param.apply(&mut base.clone(), v).map_err(|error| SweepError::Value {
                flag,
                param: axis.param.name(),
                value: v,
                error,
            })?;
        }
    }
    Ok(())
}

/// Runs the grid (in parallel). `progress` shows a bar on stderr.
#[must_use]
pub fn sweep(base: &Scenario, x: &Axis, y: &Axis, metric: Metric, progress: bool) -> SweepResult {
    let jobs: Vec<(f64, f64)> = y.values.iter().flat_map(|&yv| x.values.iter().map(move |&xv| (xv, yv))).collect();
    let bar = if progress { ProgressBar::new(jobs.len() as u64) } else { ProgressBar::hidden() };
    bar.set_style(
        ProgressStyle::with_template("{elapsed_precise} [{bar:40}] {pos}/{len} runs ({eta} left)")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    let started = Instant::now();
    // No parameter moves the path: it is made (built and checked) once for every run,
    // and so is what the metrics measure against (for the shape the base follows).
    let points = base.path.points();
    let shapes = points.as_deref().ok().map(|p| (followed_shape(&base.config), path_shapes(base, p)));
    let cells: Vec<Cell> = jobs
        .par_iter()
        .map(|&(xv, yv)| {
            let cell = run_cell(base, points.as_deref(), shapes.as_ref(), x.param, xv, y.param, yv, metric);
            bar.inc(1);
            cell
        })
        .collect();
    bar.finish();
    let wall_s = started.elapsed().as_secs_f64();
    let steps = cells.iter().map(|c| c.steps).sum();
    SweepResult { x: x.clone(), y: y.clone(), metric, cells, wall_s, steps }
}

/// The metrics' path prepared for runs that follow `PathShape`.
type Prepared = (controller_core::PathShape, PathShapes);

#[allow(clippy::too_many_arguments)]
fn run_cell(
    base: &Scenario,
    points: Result<&[nalgebra::Vector3<f32>], &PathSpecError>,
    prepared: Option<&Prepared>,
    px: Param,
    xv: f64,
    py: Param,
    yv: f64,
    metric: Metric,
) -> Cell {
    let mut s = base.clone();
    let cell = |value, status, steps| Cell { x: xv, y: yv, value, status, steps };
    if let Err(e) = px.apply(&mut s, xv).and_then(|()| py.apply(&mut s, yv)) {
        return cell(f64::NAN, Status::Invalid(e.to_string()), 0);
    }
    // A cell reads only its metric and what its status needs (below): the run computes
    // those only. The prepared path serves if the run follows the shape it was made for.
    let measures =
        Measures { all: false, continuous: metric == Metric::PathTrueRms, twist_change: metric == Metric::TwistChange };
    let shapes = prepared.filter(|(shape, _)| *shape == followed_shape(&s.config)).map(|(_, p)| p);
    let run = match points {
        Ok(points) => simulate_measuring(&s, s.link, false, points, shapes, measures).map(|o| o.report),
        Err(e) => Err(SimError::Path(e.clone())),
    };
    match run {
        Err(e) => cell(f64::NAN, Status::Invalid(e.to_string()), 0),
        Ok(r) => {
            // Only these fields of the report are read (see `measures`).
            let steps = r.approach_steps + r.insertion_steps;
            let grew = r.rcm_error_mm.max.max(r.path_error_mm.max);
            let status = match (&r.fault, r.reached_end) {
                (Some(f), _) => Status::Fault(f.clone()),
                (None, false) if !(grew <= DIVERGED_MM) => Status::Diverged,
                (None, false) => Status::Unfinished,
                (None, true) => Status::Ok,
            };
            let value = if status == Status::Ok { metric.of(&r) } else { f64::NAN };
            cell(value, status, steps)
        }
    }
}

/// Writes `sweep.csv` and the heatmap (`heatmap_<x>_<y>.svg/.png`) into `dir`.
///
/// # Errors
/// I/O or drawing errors.
pub fn write(dir: &Path, r: &SweepResult) -> Result<Vec<PathBuf>, WriteError> {
    std::fs::create_dir_all(dir).map_err(|source| WriteError::Directory { path: dir.to_path_buf(), source })?;
    let csv_path = dir.join("sweep.csv");
    let mut w = csv::Writer::from_path(&csv_path).map_err(|e| WriteError::file(&csv_path, e))?;
    let metric_name = r.metric.name();
    let write = |w: &mut csv::Writer<std::fs::File>| -> Result<(), csv::Error> {
        w.write_record([r.x.param.name(), r.y.param.name(), metric_name, "status", "steps", "detail"])?;
        for c in &r.cells {
            let detail = match &c.status {
                Status::Invalid(d) | Status::Fault(d) => d.clone(),
                _ => String::new(),
            };
            let value = if c.value.is_finite() { format!("{:e}", c.value) } else { String::new() };
            w.write_record([
                format!("{:e}", c.x),
                format!("{:e}", c.y),
                value,
                c.status.word().into(),
                c.steps.to_string(),
                detail,
            ])?;
        }
        w.flush()?;
        Ok(())
    };
    write(&mut w).map_err(|e| WriteError::file(&csv_path, e))?;
    let mut files = vec![csv_path];
    files.extend(render(&Heatmap { result: r }, dir)?);
    Ok(files)
}

/// The heatmap of a sweep (log colour scale, the colour bar labelled; marked cells grey with
/// a letter, explained in a key under the plot: [`mark`]).
#[derive(Debug)]
pub struct Heatmap<'a> {
    /// The sweep.
    pub result: &'a SweepResult,
}

impl Figure for Heatmap<'_> {
    fn stem(&self) -> String {
        format!("heatmap_{}_{}", self.result.x.param.name(), self.result.y.param.name())
    }

    fn size(&self) -> (u32, u32) {
        (1000, 800)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), WriteError> {
        let e = |x: DrawingAreaErrorKind<DB::ErrorType>| WriteError::draw(x);
        let r = self.result;
        root.fill(&WHITE).map_err(e)?;
        let span = |v: &[f64]| {
            let step = if v.len() > 1 { (v[v.len() - 1] - v[0]) / (v.len() - 1) as f64 } else { 1.0 };
            let step = if step == 0.0 { 1.0 } else { step };
            (
                step,
                (v[0] - step / 2.0).min(v[v.len() - 1] + step / 2.0),
                (v[0] - step / 2.0).max(v[v.len() - 1] + step / 2.0),
            )
        };
        let (dx, x0, x1) = span(&r.x.values);
        let (dy, y0, y1) = span(&r.y.values);
        let ok: Vec<f64> = r.cells.iter().map(|c| c.value).filter(|v| v.is_finite() && *v > 0.0).collect();
        let lo = ok.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = ok.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let (llo, lhi) = if ok.is_empty() { (0.0, 1.0) } else { (lo.log10(), hi.log10().max(lo.log10() + 1e-12)) };
        let (plot, key) = root.split_vertically(h_of(root) - KEY_HEIGHT);
        let (main, bar) = plot.split_horizontally(860);
        let caption = if ok.is_empty() {
            format!("{} — no run reached the end", r.metric.label())
        } else {
            format!("{} (log colour: {lo:.2e} to {hi:.2e})", r.metric.label())
        };
        let mut chart = ChartBuilder::on(&main)
            .caption(caption, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(90)
            .build_cartesian_2d(x0..x1, y0..y1)
            .map_err(e)?;
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(format!("{} ({})", r.x.param.name(), r.x.param.unit()))
            .y_desc(format!("{} ({})", r.y.param.name(), r.y.param.unit()))
            .label_style(("sans-serif", 14))
            .draw()
            .map_err(e)?;
        let (hx, hy) = (dx.abs() / 2.0, dy.abs() / 2.0);
        chart
            .draw_series(r.cells.iter().map(|c| {
                let color = if c.value.is_finite() && c.value > 0.0 {
                    viridis((c.value.log10() - llo) / (lhi - llo)).filled()
                } else {
                    NO_VALUE.filled()
                };
                Rectangle::new([(c.x - hx, c.y - hy), (c.x + hx, c.y + hy)], color)
            }))
            .map_err(e)?;
        let centred = Pos::new(HPos::Center, VPos::Center);
        chart
            .draw_series(r.cells.iter().filter_map(|c| {
                let (letter, _) = mark(&c.status)?;
                Some(Text::new(letter, (c.x, c.y), ("sans-serif", 18).into_font().color(&BLACK).pos(centred)))
            }))
            .map_err(e)?;
        // Colour bar, labelled with the metric and its unit.
        let mut cb = ChartBuilder::on(&bar)
            .margin_top(50)
            .margin_bottom(45)
            .margin_left(25)
            .margin_right(10)
            // Labels right of the bar: text that runs long spills into the margin, not
            // over the colours.
            .right_y_label_area_size(95)
            .build_cartesian_2d(0.0..1.0, llo..lhi)
            .map_err(e)?;
        cb.configure_mesh()
            .disable_mesh()
            .disable_x_axis()
            .y_desc(colour_bar_label(r.metric))
            .y_label_formatter(&|v| format!("{:.2e}", 10f64.powf(*v)))
            .label_style(("sans-serif", 12))
            .axis_desc_style(("sans-serif", 14))
            .draw()
            .map_err(e)?;
        let n = 64;
        cb.draw_series((0..n).map(|i| {
            let a = llo + (lhi - llo) * i as f64 / n as f64;
            let b = llo + (lhi - llo) * (i + 1) as f64 / n as f64;
            Rectangle::new([(0.0, a), (1.0, b)], viridis(i as f64 / (n - 1) as f64).filled())
        }))
        .map_err(e)?;
        // The key to the cell marks, two by two, under the plot.
        let text = ("sans-serif", 14).into_font().color(&BLACK);
        let letter = ("sans-serif", 16).into_font().color(&BLACK).pos(centred);
        for (i, (mark, meaning)) in marks().iter().enumerate() {
            let (x, y) = (110 + 440 * (i as i32 % 2), 8 + 26 * (i as i32 / 2));
            key.draw(&Rectangle::new([(x, y), (x + 20, y + 20)], NO_VALUE.filled())).map_err(e)?;
            key.draw(&Text::new(*mark, (x + 10, y + 10), letter.clone())).map_err(e)?;
            key.draw(&Text::new(meaning.clone(), (x + 28, y + 3), text.clone())).map_err(e)?;
        }
        Ok(())
    }
}

/// The height of the key under the heatmap, px.
const KEY_HEIGHT: i32 = 62;

/// The colour of a cell without a value (every marked cell).
const NO_VALUE: RGBColor = RGBColor(190, 190, 190);

fn h_of<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>) -> i32 {
    i32::try_from(area.dim_in_pixel().1).unwrap_or(i32::MAX)
}

/// The letter a cell of this status is marked with on the heatmap, and what it means
/// (`None` for `Ok`: its colour is its value).
#[must_use]
pub fn mark(status: &Status) -> Option<(&'static str, String)> {
    match status {
        Status::Ok => None,
        Status::Invalid(_) => Some(("I", "invalid: the controller refused the configuration".into())),
        Status::Fault(_) => Some(("F", "fault: the run stopped on an error".into())),
        Status::Diverged => Some(("D", format!("diverged: error above {DIVERGED_MM} mm, end not reached"))),
        Status::Unfinished => Some(("U", "unfinished: end not reached in max_duration_s".into())),
    }
}

/// Every mark of the heatmap's key, in the key's order.
#[must_use]
pub fn marks() -> Vec<(&'static str, String)> {
    [Status::Invalid(String::new()), Status::Fault(String::new()), Status::Diverged, Status::Unfinished]
        .iter()
        .filter_map(mark)
        .collect()
}

/// The colour bar's label: the metric, its unit, the scale.
#[must_use]
pub fn colour_bar_label(metric: Metric) -> String {
    format!("{} (log scale)", metric.label())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axes_parse_and_errors_say_what() {
        let a: Axis = "beta=-19:-1:19".parse().unwrap();
        assert_eq!(a.param, Param::Beta);
        assert_eq!(a.values.len(), 19);
        assert_eq!((a.values[0], a.values[18]), (-19.0, -1.0));
        assert!("beta=1:2".parse::<Axis>().unwrap_err().to_string().contains("START:END:COUNT"));
        assert!("speed=1:2:3".parse::<Axis>().unwrap_err().to_string().contains("unknown parameter `speed`"));
        assert!("beta=1:x:3".parse::<Axis>().unwrap_err().to_string().contains("END `x`"));
    }

    /// A run out of time in the approach is unfinished; β outside (−2/Ts, 0) is invalid.
    #[test]
    fn a_grid_keeps_invalid_and_unfinished_runs() {
        let mut base = Scenario::paper();
        base.max_duration_s = 75.0; // ends in the approach: every valid run is unfinished
        let x: Axis = "beta=-30:-10:2".parse().unwrap(); // −30 is outside (−20, 0)
        let y: Axis = "v_tissue=0.001:0.001:1".parse().unwrap();
        let r = sweep(&base, &x, &y, Metric::PathRms, false);
        assert_eq!(r.cells.len(), 2);
        assert_eq!(r.cells[0].status.word(), "invalid");
        assert_eq!(r.cells[1].status, Status::Unfinished);
        assert!(r.cells.iter().all(|c| c.value.is_nan()));
    }

    /// A robot that executes each twist three periods late (0.3 s at Ts = 0.1 s) makes
    /// the loop at β = −19 /s unstable: the error grows past [`DIVERGED_MM`], the run
    /// stalls before the end, and the cell is `diverged`; at β = −1 /s the same robot
    /// reaches the end.
    #[test]
    fn a_grid_keeps_diverged_runs() {
        let mut base = Scenario::paper();
        base.robot.command_latency_s = 0.3;
        let x: Axis = "beta=-19:-1:2".parse().unwrap();
        let y: Axis = "lambda=0.3:0.3:1".parse().unwrap();
        let r = sweep(&base, &x, &y, Metric::PathRms, false);
        assert_eq!(r.cells.len(), 2);
        assert_eq!(r.cells[0].status, Status::Diverged, "{:?}", r.cells[0]);
        assert!(r.cells[0].value.is_nan());
        assert_eq!(r.cells[1].status, Status::Ok, "{:?}", r.cells[1]);
        assert!(r.cells[1].value.is_finite());
        // The diverged run itself: out of the bound, and not at the end.
        let mut s = base.clone();
        s.config.beta_per_s = -19.0;
        let run = crate::closed_loop::sim::run(&s).unwrap();
        assert!(!run.reached_end && run.fault.is_none(), "{run:?}");
        assert!(run.path_error_mm.max.max(run.rcm_error_mm.max) > DIVERGED_MM, "{run:?}");
        assert!(run.stalled.is_some(), "{run:?}");
        assert_eq!(mark(&r.cells[0].status).map(|(letter, _)| letter), Some("D"));
    }
}
