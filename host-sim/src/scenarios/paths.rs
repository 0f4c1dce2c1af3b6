//! The paths a scenario can follow, in the insertion frame (origin R, `y_r` into the
//! tissue), m: the paper's line-then-helix, a polyline read from a CSV file, or a smooth
//! curve through waypoints. Each gives the points the controller follows and the
//! continuous curve the metrics measure against.

use std::path::Path as FsPath;

use nalgebra::Vector3;

use controller_core::{PaperPath, Path, PathError};

/// Path capacity of the simulated controller, points: the device's, so that a path
/// that runs in process runs on every link and on a board.
pub const PATH_CAPACITY: usize = firmware::PATH_CAPACITY;

/// How far the first point may be from R (the insertion frame's origin), m: the
/// approach ends with the tip at R, so a path must start there.
pub const START_TOLERANCE_M: f64 = 1e-6;

/// Dense samples per waypoint span of the smooth curve, for the metrics' "continuous"
/// curve (chord error below 1e-9 m for spans of a few mm).
const DENSE_PER_SPAN: usize = 256;

/// A path, as a scenario describes it.
#[derive(Debug, Clone, PartialEq)]
pub enum PathSpec {
    /// The paper's 15 mm line then helix (or other parameters of the same shape).
    LineHelix(PaperPath),
    /// A polyline: the points as given (from a CSV file of `x,y,z` in m).
    Polyline {
        /// Where the points came from (shown in reports and written back to files).
        source: String,
        /// The points, insertion frame, m.
        points_m: Vec<Vector3<f64>>,
    },
    /// A centripetal Catmull–Rom curve through the waypoints, sampled every `step_m` of
    /// arc length.
    Waypoints {
        /// Waypoints, insertion frame, m; the first is R = (0, 0, 0).
        waypoints_m: Vec<Vector3<f64>>,
        /// Arc length between samples, m.
        step_m: f64,
    },
}

/// Why a path spec could not be turned into points.
#[derive(Debug, Clone, PartialEq)]
pub enum PathSpecError {
    /// The controller's path check refused the points.
    Path(PathError),
    /// The first point is not R.
    DoesNotStartAtIncision {
        /// Its distance from R, m.
        distance_m: f64,
    },
    /// Fewer than two waypoints, or a non-positive or non-finite sampling step.
    BadWaypoints(&'static str),
    /// The CSV file could not be read or parsed.
    Csv(String),
    /// The sampling would give more points than the device holds.
    TooManyPoints {
        /// About how many, at the step given.
        about: f64,
        /// The device's capacity.
        capacity: usize,
        /// The curve's length, m.
        length_m: f64,
    },
}

impl std::fmt::Display for PathSpecError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Path(e) => write!(f, "{e}"),
            Self::DoesNotStartAtIncision { distance_m } => write!(
                f,
                "the first point must be the incision point (0, 0, 0) of the insertion frame; it is {distance_m} m away"
            ),
            Self::BadWaypoints(why) => f.write_str(why),
            Self::Csv(why) => f.write_str(why),
            Self::TooManyPoints { about, capacity, length_m } => write!(
                f,
                "step_m gives about {about:.0} points; the device holds {capacity}: sample more coarsely (at least {:.3e} m)",
                length_m / (*capacity as f64 - 2.0)
            ),
        }
    }
}

impl std::error::Error for PathSpecError {}

impl PathSpec {
    /// The points the controller follows, insertion frame, m.
    ///
    /// # Errors
    /// [`PathSpecError`] for a path that does not start at R or that the controller's
    /// path check refuses.
    pub fn points(&self) -> Result<Vec<Vector3<f32>>, PathSpecError> {
        let points: Vec<Vector3<f32>> = match self {
            Self::LineHelix(p) => {
                let path = p.build::<{ PATH_CAPACITY }>().map_err(PathSpecError::Path)?;
                path.points().collect()
            }
            Self::Polyline { points_m, .. } => points_m.iter().map(|p| p.cast()).collect(),
            Self::Waypoints { waypoints_m, step_m } => {
                resample(&dense_curve(waypoints_m)?, *step_m)?.iter().map(|p| p.cast()).collect()
            }
        };
        let first = points.first().map_or(0.0, |p| p.cast::<f64>().norm());
        if first > START_TOLERANCE_M {
            return Err(PathSpecError::DoesNotStartAtIncision { distance_m: first });
        }
        Path::<{ PATH_CAPACITY }>::check_points(&points).map_err(PathSpecError::Path)?;
        Ok(points)
    }

    /// The continuous curve the metrics measure against: the line and helix themselves
    /// (`None`: [`crate::closed_loop::metrics::PathTruth`] has them in closed form), the polyline
    /// itself, or the curve through the waypoints sampled densely.
    #[must_use]
    pub fn continuous(&self) -> Option<Vec<Vector3<f64>>> {
        match self {
            Self::LineHelix(_) => None,
            Self::Polyline { points_m, .. } => Some(points_m.clone()),
            Self::Waypoints { waypoints_m, .. } => dense_curve(waypoints_m).ok(),
        }
    }

    /// The line-then-helix parameters, if this is one.
    #[must_use]
    pub fn line_helix(&self) -> Option<PaperPath> {
        match self {
            Self::LineHelix(p) => Some(*p),
            _ => None,
        }
    }

    /// A short name for reports.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::LineHelix(_) => "line-helix",
            Self::Polyline { .. } => "polyline",
            Self::Waypoints { .. } => "waypoints",
        }
    }
}

/// Reads a polyline from CSV text: one point per line, `x,y,z` in m (insertion frame);
/// a first line with no number in it is a header; `#` starts a comment. At most the
/// device's path capacity of points (checked while reading).
///
/// # Errors
/// The line and column of the first bad value.
pub fn parse_csv_points(text: &str) -> Result<Vec<Vector3<f64>>, PathSpecError> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .comment(Some(b'#'))
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let mut points = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let record = record.map_err(|e| PathSpecError::Csv(format!("CSV: {e}")))?;
        let line = record.position().map_or(i as u64 + 1, csv::Position::line);
        let values: Result<Vec<f64>, _> = record.iter().map(str::parse::<f64>).collect();
        match values {
            Ok(_) if points.len() == PATH_CAPACITY => {
                return Err(PathSpecError::Csv(format!(
                    "CSV line {line}: more than {} points, the device's capacity",
                    PATH_CAPACITY
                )));
            }
            Ok(v) if v.len() == 3 => points.push(Vector3::new(v[0], v[1], v[2])),
            Ok(v) => {
                return Err(PathSpecError::Csv(format!("CSV line {line}: {} values, expected x,y,z", v.len())));
            }
            // A header: a first line with no number at all (`0,0,x` is a typo, not one).
            Err(_) if i == 0 && record.iter().all(|f| f.parse::<f64>().is_err()) => {}
            Err(e) => return Err(PathSpecError::Csv(format!("CSV line {line}: {e}"))),
        }
    }
    Ok(points)
}

/// Reads a polyline CSV file (see [`parse_csv_points`]).
///
/// # Errors
/// The file cannot be read, or a value is bad.
pub fn read_csv_points(path: &FsPath) -> Result<Vec<Vector3<f64>>, PathSpecError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| PathSpecError::Csv(format!("cannot read {}: {e}", path.display())))?;
    parse_csv_points(&text).map_err(|e| PathSpecError::Csv(format!("{}: {e}", path.display())))
}

/// The centripetal Catmull–Rom curve through `w`, [`DENSE_PER_SPAN`] points per span.
fn dense_curve(w: &[Vector3<f64>]) -> Result<Vec<Vector3<f64>>, PathSpecError> {
    if w.len() < 2 {
        return Err(PathSpecError::BadWaypoints("waypoints: at least two are needed"));
    }
    if w.iter().any(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(PathSpecError::BadWaypoints("waypoints: a coordinate is NaN or infinite"));
    }
    if w.windows(2).any(|s| (s[1] - s[0]).norm() < 1e-9) {
        return Err(PathSpecError::BadWaypoints("waypoints: two consecutive waypoints coincide"));
    }
    let n = w.len();
    // Phantom end points, reflected, so the curve starts and ends at the waypoints.
    let at = |i: isize| -> Vector3<f64> {
        if i < 0 {
            w[0] * 2.0 - w[1]
        } else if i as usize >= n {
            w[n - 1] * 2.0 - w[n - 2]
        } else {
            w[i as usize]
        }
    };
    let mut out = vec![w[0]];
    for i in 0..n - 1 {
        let i = i as isize;
        let (p0, p1, p2, p3) = (at(i - 1), at(i), at(i + 1), at(i + 2));
        // Centripetal knots: t_{j+1} = t_j + |P_{j+1} − P_j|^½.
        let t0 = 0.0;
        let t1 = t0 + (p1 - p0).norm().sqrt();
        let t2 = t1 + (p2 - p1).norm().sqrt();
        let t3 = t2 + (p3 - p2).norm().sqrt();
        for k in 1..=DENSE_PER_SPAN {
            let t = t1 + (t2 - t1) * k as f64 / DENSE_PER_SPAN as f64;
            let a1 = p0 * ((t1 - t) / (t1 - t0)) + p1 * ((t - t0) / (t1 - t0));
            let a2 = p1 * ((t2 - t) / (t2 - t1)) + p2 * ((t - t1) / (t2 - t1));
            let a3 = p2 * ((t3 - t) / (t3 - t2)) + p3 * ((t - t2) / (t3 - t2));
            let b1 = a1 * ((t2 - t) / (t2 - t0)) + a2 * ((t - t0) / (t2 - t0));
            let b2 = a2 * ((t3 - t) / (t3 - t1)) + a3 * ((t - t1) / (t3 - t1));
            out.push(b1 * ((t2 - t) / (t2 - t1)) + b2 * ((t - t1) / (t2 - t1)));
        }
    }
    Ok(out)
}

/// Points every `step_m` of arc length along the dense polyline, and its end.
fn resample(dense: &[Vector3<f64>], step_m: f64) -> Result<Vec<Vector3<f64>>, PathSpecError> {
    if !(step_m.is_finite() && step_m > 0.0) {
        return Err(PathSpecError::BadWaypoints("step_m must be a positive number of metres"));
    }
    // Counted before anything is sampled: a tiny step must not allocate a huge path.
    let length_m: f64 = dense.windows(2).map(|s| (s[1] - s[0]).norm()).sum();
    let capacity = PATH_CAPACITY;
    if length_m / step_m + 2.0 > capacity as f64 {
        return Err(PathSpecError::TooManyPoints { about: length_m / step_m + 2.0, capacity, length_m });
    }
    let mut out = vec![dense[0]];
    let mut next = step_m;
    let mut s = 0.0;
    for seg in dense.windows(2) {
        let len = (seg[1] - seg[0]).norm();
        while next <= s + len {
            out.push(seg[0] + (seg[1] - seg[0]) * ((next - s) / len));
            next += step_m;
        }
        s += len;
    }
    let end = dense[dense.len() - 1];
    // The end, unless a sample is already (almost) there.
    if out.last().is_some_and(|p| (p - end).norm() > 0.25 * step_m) {
        out.push(end);
    } else if let Some(last) = out.last_mut() {
        *last = end;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_points_with_header_and_comments() {
        let p = parse_csv_points("x_m,y_m,z_m\n# start at R\n0,0,0\n0.001, 0.002, 0\n").unwrap();
        assert_eq!(p, vec![Vector3::zeros(), Vector3::new(0.001, 0.002, 0.0)]);
        let e = parse_csv_points("0,0,0\n0,1,x\n").unwrap_err();
        assert!(e.to_string().contains("line 2"), "{e}");
        let e = parse_csv_points("0,0,0\n0,1\n").unwrap_err();
        assert!(e.to_string().contains("2 values"), "{e}");
    }

    #[test]
    fn waypoint_curve_passes_through_them_at_even_steps() {
        let w = vec![
            Vector3::zeros(),
            Vector3::new(0.0, 0.01, 0.0),
            Vector3::new(0.004, 0.016, 0.002),
            Vector3::new(0.008, 0.02, 0.0),
        ];
        let spec = PathSpec::Waypoints { waypoints_m: w.clone(), step_m: 5e-4 };
        let pts = spec.points().unwrap();
        let dense = spec.continuous().unwrap();
        for wp in &w {
            assert!(dense.iter().any(|p| (p - wp).norm() < 1e-12), "passes through {wp}");
        }
        let steps: Vec<f64> = pts.windows(2).map(|s| (s[1] - s[0]).cast::<f64>().norm()).collect();
        // Chords of 0.5 mm arcs: a little shorter than 0.5 mm; the last may be shorter.
        assert!(steps[..steps.len() - 1].iter().all(|d| (d - 5e-4).abs() < 1e-5), "{steps:?}");
        assert!((pts[pts.len() - 1].cast::<f64>() - w[3]).norm() < 1e-7);
    }

    /// Sizes are checked before anything is allocated, and a first line that is half
    /// numbers is an error, not a header.
    #[test]
    fn sizes_are_checked_first_and_a_bad_first_line_is_not_a_header() {
        let w = vec![Vector3::zeros(), Vector3::new(0.0, 0.01, 0.0), Vector3::new(0.005, 0.02, 0.0)];
        let started = std::time::Instant::now();
        let e = PathSpec::Waypoints { waypoints_m: w.clone(), step_m: 1e-12 }.points().unwrap_err();
        assert!(matches!(e, PathSpecError::TooManyPoints { capacity: 512, .. }), "{e}");
        assert!(e.to_string().contains("sample more coarsely"), "{e}");
        assert!(started.elapsed().as_secs() < 5, "refused before sampling");
        let fits = PathSpec::Waypoints { waypoints_m: w, step_m: 1e-4 }.points().unwrap();
        assert!(fits.len() <= PATH_CAPACITY);
        let many: String = (0..600).map(|k| format!("0,{},0\n", f64::from(k) * 1e-4)).collect();
        let e = parse_csv_points(&many).unwrap_err().to_string();
        assert!(e.contains("line 513") && e.contains("capacity"), "{e}");
        let e = parse_csv_points("0,0,x\n0,0.001,0\n").unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
    }

    #[test]
    fn a_path_must_start_at_the_incision_point() {
        let spec = PathSpec::Polyline {
            source: "test".into(),
            points_m: vec![Vector3::new(0.0, 0.001, 0.0), Vector3::new(0.0, 0.002, 0.0)],
        };
        assert!(matches!(spec.points(), Err(PathSpecError::DoesNotStartAtIncision { .. })));
        let spec = PathSpec::Waypoints { waypoints_m: vec![Vector3::zeros()], step_m: 1e-3 };
        assert!(matches!(spec.points(), Err(PathSpecError::BadWaypoints(_))));
    }
}
