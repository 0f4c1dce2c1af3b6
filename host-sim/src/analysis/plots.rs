//! Figures, each written as SVG and PNG (plotters; the PNG encoded by `png`):
//!
//! - `tip_path_3d`: the tool tip during insertion against the desired path, with the
//!   incision point, in mm from R (the paper's Figure 3);
//! - `errors`: RCM error and path error (tip to R in the approach) over time, log scale,
//!   per phase (its Figure 4);
//! - `heatmap_*` of a sweep ([`crate::analysis::sweep`]; its Figure 5).
//!
//! Text is drawn with a TrueType font found on the system (`RCM_FONT` or the usual
//! DejaVu/Liberation paths; Debian: `apt-get install fonts-dejavu-core`). Without one
//! the figures cannot be drawn and the error says so.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::analysis::error::WriteError;
use crate::closed_loop::sim::RunOutput;

/// Font files tried, in order, after `$RCM_FONT`.
const FONT_CANDIDATES: [&str; 4] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
    "/usr/share/fonts/truetype/liberation/LiberationSans-Regular.ttf",
    "/Library/Fonts/Arial Unicode.ttf",
];

/// Registers the font once; the error says how to get one.
fn ensure_font() -> Result<(), WriteError> {
    static FONT: OnceLock<bool> = OnceLock::new();
    let found = *FONT.get_or_init(|| {
        let candidates = std::env::var("RCM_FONT").into_iter().chain(FONT_CANDIDATES.iter().map(|s| (*s).to_string()));
        for path in candidates {
            if let Ok(bytes) = std::fs::read(&path) {
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    });
    if found { Ok(()) } else { Err(WriteError::NoFont { tried: FONT_CANDIDATES.join(", ") }) }
}

/// Something drawn on any backend.
pub trait Figure {
    /// File name without extension.
    fn stem(&self) -> String;
    /// Size in pixels.
    fn size(&self) -> (u32, u32) {
        (900, 700)
    }
    /// Draws on `root`.
    ///
    /// # Errors
    /// The drawing error.
    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), WriteError>;
}

fn e<T: std::fmt::Display>(x: T) -> WriteError {
    WriteError::draw(x)
}

/// Writes `fig` as `dir/stem.svg` and `dir/stem.png`.
///
/// # Errors
/// Font, drawing or I/O errors.
pub fn render(fig: &impl Figure, dir: &Path) -> Result<Vec<PathBuf>, WriteError> {
    ensure_font()?;
    let (w, h) = fig.size();
    let svg = dir.join(format!("{}.svg", fig.stem()));
    {
        let root = SVGBackend::new(&svg, (w, h)).into_drawing_area();
        fig.draw(&root)?;
        root.present().map_err(e)?;
    }
    let png_path = dir.join(format!("{}.png", fig.stem()));
    let mut buf = vec![0u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        fig.draw(&root)?;
        root.present().map_err(e)?;
    }
    let file = std::fs::File::create(&png_path).map_err(|x| WriteError::file(&png_path, x))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.set_compression(png::Compression::Default);
    let png = |x| WriteError::file(&png_path, x);
    let mut writer = enc.write_header().map_err(png)?;
    writer.write_image_data(&buf).map_err(png)?;
    writer.finish().map_err(png)?;
    Ok(vec![svg, png_path])
}

/// The figures of one run, written into `dir`.
///
/// # Errors
/// As [`render`].
pub fn run_figures(dir: &Path, out: &RunOutput) -> Result<Vec<PathBuf>, WriteError> {
    let mut files = render(&TipPath3d { out }, dir)?;
    files.extend(render(&Errors { out }, dir)?);
    Ok(files)
}

/// The 3D figure's axis names (world axes, mm from R).
pub const AXIS_NAMES: [&str; 3] = ["x / mm", "y / mm", "z / mm"];

/// The 3D figure's legend: the desired path, the tip, R.
pub const LEGEND: [&str; 3] = ["desired path", "tool tip (insertion)", "incision point R"];

/// Figure 3: the tip during insertion, the desired path, R.
#[derive(Debug)]
pub struct TipPath3d<'a> {
    /// The run.
    pub out: &'a RunOutput,
}

impl Figure for TipPath3d<'_> {
    fn stem(&self) -> String {
        "tip_path_3d".into()
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), WriteError> {
        root.fill(&WHITE).map_err(e)?;
        let first = self.out.rows.first().ok_or_else(|| WriteError::draw("no samples to plot"))?;
        // R, from the first row: tip − R has length tip_to_incision; use the path's
        // first point when there is one (it is R).
        let r = self.out.path_world_m.first().copied().unwrap_or_else(|| first.tip_m.into());
        let mm = |p: [f64; 3]| ((p[0] - r.x) * 1e3, (p[1] - r.y) * 1e3, (p[2] - r.z) * 1e3);
        let tip: Vec<(f64, f64, f64)> =
            self.out.rows.iter().filter(|row| row.phase != "approach").map(|row| mm(row.tip_m)).collect();
        let path: Vec<(f64, f64, f64)> = self.out.path_world_m.iter().map(|p| mm([p.x, p.y, p.z])).collect();
        let all: Vec<_> = tip.iter().chain(&path).chain(std::iter::once(&(0.0, 0.0, 0.0))).copied().collect();
        // One scale on every axis (a cube), so a circle looks like one.
        let bounds = |f: fn(&(f64, f64, f64)) -> f64| {
            let lo = all.iter().map(f).fold(f64::INFINITY, f64::min);
            let hi = all.iter().map(f).fold(f64::NEG_INFINITY, f64::max);
            (lo, hi)
        };
        let axes = [bounds(|p| p.0), bounds(|p| p.1), bounds(|p| p.2)];
        let half = axes.iter().map(|(lo, hi)| hi - lo).fold(1.0, f64::max) * 0.55;
        let range = |(lo, hi): (f64, f64)| {
            let mid = 0.5 * (lo + hi);
            (mid - half)..(mid + half)
        };
        let mut chart = ChartBuilder::on(root)
            .caption("Tool tip and desired path during insertion, world axes, mm from R", ("sans-serif", 22))
            .margin(20)
            .build_cartesian_3d(range(axes[0]), range(axes[1]), range(axes[2]))
            .map_err(e)?;
        chart.with_projection(|mut pb| {
            pb.yaw = 0.6;
            pb.pitch = 0.35;
            pb.scale = 0.85;
            pb.into_matrix()
        });
        chart.configure_axes().label_style(("sans-serif", 14)).draw().map_err(e)?;
        // The axis names, beside the middle of the edges plotters puts the tick labels on
        // at this yaw and pitch (x and z along the floor's front edges, y up the left).
        let [(x0, x1), (y0, y1), (z0, z1)] = axes.map(|a| {
            let r = range(a);
            (r.start, r.end)
        });
        let name_style = ("sans-serif", 16).into_font().color(&BLACK);
        for (at, offset, name) in [
            ((0.5 * (x0 + x1), y0, z1), (-70, 30), AXIS_NAMES[0]),
            ((x0, 0.5 * (y0 + y1), z1), (-85, 0), AXIS_NAMES[1]),
            ((x1, y0, 0.5 * (z0 + z1)), (40, 30), AXIS_NAMES[2]),
        ] {
            chart
                .plotting_area()
                .draw(&(EmptyElement::at(at) + Text::new(name, offset, name_style.clone())))
                .map_err(e)?;
        }
        // The path wide and pale under a thin tip: where the tip follows the path (within
        // micrometres) the path shows on both sides of it.
        let path_style = RGBColor(120, 160, 235).stroke_width(7);
        let tip_style = RED.stroke_width(2);
        // A wide line through points closer than a few pixels gets spikes at its joins
        // (the bitmap backend's mitres): each line is drawn through points some pixels apart.
        let area = chart.plotting_area();
        let (path, tip) = (thin(&path, 6, |p| area.map_coordinate(p)), thin(&tip, 2, |p| area.map_coordinate(p)));
        chart
            .draw_series(LineSeries::new(path, path_style))
            .map_err(e)?
            .label(LEGEND[0])
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], path_style));
        chart
            .draw_series(LineSeries::new(tip, tip_style))
            .map_err(e)?
            .label(LEGEND[1])
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], tip_style));
        chart
            .draw_series(PointSeries::of_element([(0.0, 0.0, 0.0)], 5, BLACK.filled(), &|c, s, st| {
                Circle::new(c, s, st)
            }))
            .map_err(e)?
            .label(LEGEND[2])
            .legend(|(x, y)| Circle::new((x + 10, y), 5, BLACK.filled()));
        draw_legend(&mut chart, SeriesLabelPosition::UpperLeft)
    }
}

/// The series' legend, in the figures' style, at `position`.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    position: SeriesLabelPosition,
) -> Result<(), WriteError> {
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 14))
        .draw()
        .map_err(e)
}

/// The points of a line at least `min_px` pixels apart where `to_px` puts them, and the
/// last one.
fn thin<P: Copy>(points: &[P], min_px: i32, to_px: impl Fn(&P) -> (i32, i32)) -> Vec<P> {
    let mut last: Option<(i32, i32)> = None;
    let mut kept = Vec::new();
    for (i, p) in points.iter().enumerate() {
        let px = to_px(p);
        if i + 1 == points.len() || last.is_none_or(|l| (px.0 - l.0).pow(2) + (px.1 - l.1).pow(2) >= min_px.pow(2)) {
            last = Some(px);
            kept.push(*p);
        }
    }
    kept
}

/// One line of a panel: the phase its rows come from, its label, its value (m).
type Line = (&'static str, &'static str, fn(&crate::closed_loop::sim::Row) -> f64);

/// Figure 4: errors over time per phase, log scale.
#[derive(Debug)]
pub struct Errors<'a> {
    /// The run.
    pub out: &'a RunOutput,
}

impl Figure for Errors<'_> {
    fn stem(&self) -> String {
        "errors".into()
    }

    fn size(&self) -> (u32, u32) {
        (1000, 800)
    }

    fn draw<DB: DrawingBackend>(&self, root: &DrawingArea<DB, Shift>) -> Result<(), WriteError> {
        root.fill(&WHITE).map_err(e)?;
        let rows = &self.out.rows;
        let t_end = rows.last().map_or(1.0, |r| r.t_s).max(1e-3);
        let panels = root.split_evenly((2, 1));
        let floor = 1e-7;
        let series = |phase: &str, f: fn(&crate::closed_loop::sim::Row) -> f64| -> Vec<(f64, f64)> {
            rows.iter()
                .filter(|r| r.phase == phase && f(r).is_finite())
                .map(|r| (r.t_s, (f(r) * 1e3).max(floor)))
                .collect()
        };
        let specs: [(&str, [Line; 2]); 2] = [
            (
                "RCM error: distance from R to the tool axis, mm",
                [("approach", "approach", |r| r.rcm_error_m), ("insertion", "insertion", |r| r.rcm_error_m)],
            ),
            (
                "Tip to R (approach) and tip to path (insertion), mm",
                [
                    ("approach", "approach: tip to R", |r| r.tip_to_incision_m),
                    ("insertion", "insertion: tip to path", |r| r.path_error_m),
                ],
            ),
        ];
        for (panel, (title, lines)) in panels.iter().zip(specs) {
            let data: Vec<Vec<(f64, f64)>> = lines.iter().map(|(phase, _, f)| series(phase, *f)).collect();
            let hi = data.iter().flatten().map(|p| p.1).fold(floor * 10.0, f64::max) * 3.0;
            let lo = data.iter().flatten().map(|p| p.1).fold(hi, f64::min).max(floor) / 3.0;
            let mut chart = ChartBuilder::on(panel)
                .caption(title, ("sans-serif", 20))
                .margin(15)
                .x_label_area_size(40)
                .y_label_area_size(80)
                .build_cartesian_2d(0.0..t_end, (lo..hi).log_scale())
                .map_err(e)?;
            chart
                .configure_mesh()
                .x_desc("time, s")
                .y_desc("mm")
                .y_label_formatter(&|v| format!("{v:.0e}"))
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(e)?;
            for ((_, label, _), (points, color)) in lines.iter().zip(data.into_iter().zip([BLUE, RED])) {
                chart
                    .draw_series(LineSeries::new(points, color.stroke_width(1)))
                    .map_err(e)?
                    .label(*label)
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
            }
            draw_legend(&mut chart, SeriesLabelPosition::UpperRight)?;
        }
        Ok(())
    }
}

/// A colour for `t` in [0, 1] on a perceptual scale (viridis, by its end and mid stops).
#[must_use]
pub fn viridis(t: f64) -> RGBColor {
    const STOPS: [(f64, f64, f64); 5] =
        [(68.0, 1.0, 84.0), (59.0, 82.0, 139.0), (33.0, 145.0, 140.0), (94.0, 201.0, 98.0), (253.0, 231.0, 37.0)];
    let t = if t.is_finite() { t.clamp(0.0, 1.0) } else { 0.0 } * (STOPS.len() - 1) as f64;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |x: f64, y: f64| (x + (y - x) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}
