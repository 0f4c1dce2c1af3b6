//! The geometric path Γ: a validated polyline whose capacity is in its type.
//!
//! Points are in the *insertion frame*: origin at the incision point R, axes fixed at
//! the instant insertion begins (see [`crate::controller`]). Keeping coordinates
//! relative to R keeps them small, which lowers f32 round-off (about 1e-9 m at 2 cm
//! instead of 3e-8 m at 0.5 m).
//!
//! The path is checked once, when it is built ([`Path::from_points`]); every later
//! operation relies on those invariants (at least one segment, every segment longer than
//! [`MIN_SEGMENT_LENGTH_M`], every number finite) and still never indexes unchecked.
//!
//! Projection (Algorithm 2's `nearest_point`, erratum 17) finds the nearest *segment*
//! by clamped point-to-segment distance, searched in a window of
//! [`WINDOW_BEHIND`]..=[`WINDOW_AHEAD`] segments around the previous one, so its cost
//! does not depend on the length of the path, and it cannot jump to a neighbouring
//! turn of a helix.

use crate::math::{HwNorm, clamp, max, min};
use heapless::Vec;
use nalgebra::Vector3;

/// Segments shorter than this (m) are rejected as zero-length.
pub const MIN_SEGMENT_LENGTH_M: f32 = 1e-6;
/// Coordinates beyond this (m, from R) are rejected: no tool reaches them, and their
/// squares would overflow f32.
pub const MAX_COORDINATE_M: f32 = 10.0;
/// Segments searched before the previous one.
pub const WINDOW_BEHIND: usize = 4;
/// Segments searched after the previous one: the tip may advance at most this many
/// segments per period (8 × 0.5 mm = 4 mm per period with the default sampling).
pub const WINDOW_AHEAD: usize = 8;

/// Why a list of points is not a valid path. Indices are those of the input points.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathError {
    /// Fewer than two points.
    TooFewPoints {
        /// Number of points given.
        len: usize,
    },
    /// More points than the path type holds.
    CapacityExceeded {
        /// Number of points given.
        len: usize,
        /// Capacity of the path type.
        capacity: usize,
    },
    /// Point `index` has a NaN or infinite coordinate.
    NonFinitePoint {
        /// Index of the offending point.
        index: usize,
    },
    /// Point `index` lies farther than [`MAX_COORDINATE_M`] from R on some axis.
    PointOutOfRange {
        /// Index of the offending point.
        index: usize,
    },
    /// Points `index` and `index + 1` are closer than [`MIN_SEGMENT_LENGTH_M`].
    ZeroLengthSegment {
        /// Index of the segment's first point.
        index: usize,
    },
}

impl core::fmt::Display for PathError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::TooFewPoints { len } => write!(f, "a path needs at least 2 points, got {len}"),
            Self::CapacityExceeded { len, capacity } => {
                write!(f, "{len} points exceed the path capacity of {capacity}")
            }
            Self::NonFinitePoint { index } => {
                write!(f, "point {index} has a NaN or infinite coordinate")
            }
            Self::PointOutOfRange { index } => {
                write!(f, "point {index} is more than {MAX_COORDINATE_M} m from the incision point")
            }
            Self::ZeroLengthSegment { index } => write!(
                f,
                "points {index} and {} are closer than {MIN_SEGMENT_LENGTH_M} m (zero-length segment)",
                index.saturating_add(1)
            ),
        }
    }
}

/// One segment `M_k → M_{k+1}` with its precomputed tangent and arc length.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    start: Vector3<f32>,
    /// K_s of eq. 22: unit vector from `M_k` to `M_{k+1}`.
    unit: Vector3<f32>,
    /// Chord length, m.
    length_m: f32,
    /// Arc length of `M_k` from the first point, m (along the curve when smooth).
    s_start_m: f32,
    /// The curve of the segment, `c(u) = M_k + a u + b u² + d u³` for `u ∈ [0, 1]`
    /// (m): `a` is the chord and `b = d = 0` for a polyline.
    a: Vector3<f32>,
    b: Vector3<f32>,
    d: Vector3<f32>,
    /// Arc length of the curve over the segment, m (the chord for a polyline).
    arc_m: f32,
}

/// How the points of a path are joined.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PathShape {
    /// Straight segments (Algorithm 2 as the paper writes it).
    Polyline,
    /// A centripetal Catmull–Rom spline through the points (C¹, no cusps or
    /// self-intersections within a segment), with a corner kept wherever the points
    /// turn by more than [`CORNER_ANGLE_RAD`], and at both ends.
    Smooth,
}

/// A point where consecutive chords turn by more than this (rad) is a corner of a
/// smooth path: each side keeps its own chord's direction there.
pub const CORNER_ANGLE_RAD: f32 = 0.5;
/// `cos(CORNER_ANGLE_RAD)`.
const CORNER_COSINE: f32 = 0.877_582_56;

/// A polyline of at most `N` points (`N − 1` segments), in the insertion frame, m.
#[derive(Debug, Clone, PartialEq)]
pub struct Path<const N: usize> {
    segments: Vec<Segment, N>,
    shape: PathShape,
    end: Vector3<f32>,
    length_m: f32,
    /// The segment nearest R (the origin), found when the path is loaded: the first
    /// insertion projection searches the window around it.
    nearest_origin: usize,
    /// A lower bound of the distance from R to every segment outside that window, m
    /// (`+∞` when the window holds the whole path): the certificate of
    /// [`Path::project_from_origin`].
    outside_clearance_m: f32,
}

/// The projection of a point on the path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Projection {
    /// Index of the nearest segment.
    pub segment: usize,
    /// The projected point S, m.
    pub point: Vector3<f32>,
    /// `d = X − S` (eq. 20), m.
    pub offset: Vector3<f32>,
    /// Unit tangent K_s of the nearest segment (eq. 22).
    pub tangent: Vector3<f32>,
    /// Arc length s of S from the first point, m.
    pub arc_length_m: f32,
    /// Where S is on its segment: the distance from its start, m, on a polyline; the
    /// curve parameter `u ∈ [0, 1]` on a [smooth](PathShape::Smooth) path.
    pub segment_offset_m: f32,
    /// Curvature vector C (eq. 26, corrected: `C = K × (K⁺ − K⁻)/(2Δs)`), 1/m;
    /// `C × K = dK/ds` and `‖C‖` = 1/radius.
    pub curvature_per_m: Vector3<f32>,
}

impl<const N: usize> Path<N> {
    /// Builds and checks a path from its points (insertion frame, m).
    ///
    /// # Errors
    /// [`PathError`] naming the first bad point or segment.
    pub fn from_points(points: &[Vector3<f32>]) -> Result<Self, PathError> {
        let mut path = Self::unset();
        path.rebuild(points)?;
        Ok(path)
    }

    /// A path with no points yet: storage to load one into with [`Path::rebuild`]
    /// (a `const`, so a firmware can keep it in static memory). Queries on it return
    /// neutral values, and a [`crate::Controller`] refuses to step on it.
    #[must_use]
    pub const fn unset() -> Self {
        Self {
            segments: Vec::new(),
            shape: PathShape::Polyline,
            end: Vector3::new(0.0, 0.0, 0.0),
            length_m: 0.0,
            nearest_origin: 0,
            outside_clearance_m: f32::INFINITY,
        }
    }

    /// Checks points as [`Path::from_points`] would, without building anything, and
    /// returns the length of the shortest segment but the last (see
    /// [`Path::shortest_inner_segment_m`]), m.
    ///
    /// # Errors
    /// [`PathError`] naming the first bad point or segment.
    pub fn check_points(points: &[Vector3<f32>]) -> Result<f32, PathError> {
        if points.len() < 2 {
            return Err(PathError::TooFewPoints { len: points.len() });
        }
        if points.len() > N {
            return Err(PathError::CapacityExceeded { len: points.len(), capacity: N });
        }
        if let Some(index) = points.iter().position(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite())) {
            return Err(PathError::NonFinitePoint { index });
        }
        let within = |c: f32| c.abs() <= MAX_COORDINATE_M;
        if let Some(index) = points.iter().position(|p| !(within(p.x) && within(p.y) && within(p.z))) {
            return Err(PathError::PointOutOfRange { index });
        }
        let segments = points.len() - 1;
        let mut shortest_inner = f32::INFINITY;
        for (index, pair) in points.windows(2).enumerate() {
            let [a, b] = pair else { continue };
            let length_m = (b - a).hw_norm();
            if !(length_m >= MIN_SEGMENT_LENGTH_M) {
                return Err(PathError::ZeroLengthSegment { index });
            }
            if index + 1 < segments || segments == 1 {
                shortest_inner = min(shortest_inner, length_m);
            }
        }
        Ok(shortest_inner)
    }

    /// Replaces the points of this path in place: no copy of the path is made, which
    /// matters on a microcontroller's stack. The points are checked first; on an error
    /// the path is unchanged.
    ///
    /// # Errors
    /// [`PathError`] naming the first bad point or segment.
    pub fn rebuild(&mut self, points: &[Vector3<f32>]) -> Result<(), PathError> {
        Self::check_points(points)?;
        self.segments.clear();
        let mut s = 0.0_f32;
        for pair in points.windows(2) {
            let [a, b] = pair else { continue };
            let delta = b - a;
            let length_m = delta.hw_norm();
            let seg = Segment {
                start: *a,
                unit: delta / length_m,
                length_m,
                s_start_m: s,
                a: delta,
                b: Vector3::zeros(),
                d: Vector3::zeros(),
                arc_m: length_m,
            };
            // Cannot fail: checked above that the points fit.
            self.segments.push(seg).map_err(|_| PathError::CapacityExceeded { len: points.len(), capacity: N })?;
            s += length_m;
        }
        // Not `points.last().copied().unwrap_or(self.end)`: that copied `self.end` onto
        // itself or a point, a `memmove` in the firmware.
        if let Some(last) = points.last() {
            self.end = *last;
        }
        self.length_m = s;
        self.shape = PathShape::Polyline;
        self.index_origin();
        Ok(())
    }

    /// The point of segment `k` at curve parameter `u ∈ [0, 1]` (clamped), m: on the
    /// chord for a polyline, on the curve for a smooth path. For ground-truth metrics
    /// and plots; `None` past the last segment.
    #[must_use]
    pub fn point_on_segment(&self, k: usize, u: f32) -> Option<Vector3<f32>> {
        self.segments.get(k).map(|seg| seg.start + seg.eval(clamp(u, 0.0, 1.0)).0)
    }

    /// Number of segments (0 for an unset path).
    #[must_use]
    pub fn segment_count(&self) -> usize {
        self.segments.len()
    }

    /// How the points are joined.
    #[must_use]
    pub fn shape(&self) -> PathShape {
        self.shape
    }

    /// Joins the same points as `shape` says, in place: the curve of every segment,
    /// the arc lengths and the index of R are recomputed. O(N), once per load.
    pub fn reshape(&mut self, shape: PathShape) {
        let count = self.segments.len();
        for k in 0..count {
            let point = |i: usize| self.segments.get(i).map_or(self.end, |s| s.start);
            let Some(seg) = self.segments.get(k) else { continue };
            let (p0, p1) = (seg.start, point(k + 1));
            let chord = p1 - p0;
            let (a, b, d) = match shape {
                PathShape::Polyline => (chord, Vector3::zeros(), Vector3::zeros()),
                PathShape::Smooth => {
                    // The neighbours (`prev` is only used when k ≥ 1), and whether the
                    // segment's ends are smooth: a point is smooth if it has both
                    // neighbours and the chords turn there by less than the corner angle.
                    let (prev, next) = (point(k.wrapping_sub(1)), point(k + 2));
                    let smooth_start = k >= 1 && !is_corner(&prev, &p0, &p1);
                    let smooth_end = k + 1 < count && !is_corner(&p0, &p1, &next);
                    let m0 = if smooth_start {
                        catmull_rom_tangent(&prev, &p0, &p1, true)
                    } else if smooth_end {
                        one_sided_tangent(&p0, &p1, &next)
                    } else {
                        chord
                    };
                    let m1 = if smooth_end {
                        catmull_rom_tangent(&p0, &p1, &next, false)
                    } else if smooth_start {
                        -one_sided_tangent(&p1, &p0, &prev)
                    } else {
                        chord
                    };
                    (m0, chord * 3.0 - m0 * 2.0 - m1, m0 + m1 - chord * 2.0)
                }
            };
            let arc_m = match shape {
                PathShape::Polyline => seg.length_m,
                PathShape::Smooth => arc_length(&a, &b, &d, 0.0, 1.0),
            };
            if let Some(seg) = self.segments.get_mut(k) {
                (seg.a, seg.b, seg.d, seg.arc_m) = (a, b, d, arc_m);
            }
        }
        let mut s = 0.0_f32;
        for seg in &mut self.segments {
            seg.s_start_m = s;
            s += seg.arc_m;
        }
        self.length_m = s;
        self.shape = shape;
        self.index_origin();
    }

    /// Finds the segment nearest R and the clearance of the segments outside its
    /// window (see [`Path::project_from_origin`]). Once per load: O(N). For the
    /// firmware's capacity through the copy compiled in this crate
    /// ([`crate::compiled`]), which calls the step's own search and projection.
    fn index_origin(&mut self) {
        crate::compiled::index_origin(self);
    }

    /// [`Path::index_origin`], compiled where it is instantiated.
    pub(crate) fn index_origin_here(&mut self) {
        let origin = Vector3::zeros();
        self.nearest_origin = self.project_global(&origin).segment;
        let (lo, hi) = self.window(self.nearest_origin);
        self.outside_clearance_m = self
            .segments
            .iter()
            .enumerate()
            .filter(|(k, _)| *k < lo || *k > hi)
            .map(|(_, seg)| segment_distance(&origin, seg))
            .fold(f32::INFINITY, min);
    }

    /// Total arc length, m.
    #[must_use]
    pub fn length_m(&self) -> f32 {
        self.length_m
    }

    /// Length of the shortest segment but the last (a shorter last segment is only
    /// ever reached at the end), m. It bounds how far the tip may move per period for
    /// the projection window to keep up.
    #[must_use]
    pub fn shortest_inner_segment_m(&self) -> f32 {
        let inner = self.segments.len().saturating_sub(1).max(1);
        self.segments.iter().take(inner).map(|s| s.length_m).fold(f32::INFINITY, min)
    }

    /// Number of points (0 for an [unset](Path::unset) path).
    #[must_use]
    pub fn len(&self) -> usize {
        if self.segments.is_empty() { 0 } else { self.segments.len() + 1 }
    }

    /// Whether this is an [unset](Path::unset) path; a built path has two points or more.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.segments.is_empty()
    }

    /// The points of the path, in order.
    pub fn points(&self) -> impl Iterator<Item = Vector3<f32>> + '_ {
        let end = (!self.segments.is_empty()).then_some(self.end);
        self.segments.iter().map(|s| s.start).chain(end)
    }

    /// First point.
    #[must_use]
    pub fn start(&self) -> Vector3<f32> {
        self.segments.first().map_or(self.end, |s| s.start)
    }

    /// Last point.
    #[must_use]
    pub fn end(&self) -> Vector3<f32> {
        self.end
    }

    fn last_index(&self) -> usize {
        self.segments.len().saturating_sub(1)
    }

    /// The window of segments searched around `hint`: `hint − WINDOW_BEHIND ..= hint +
    /// WINDOW_AHEAD`, clipped to the path.
    fn window(&self, hint: usize) -> (usize, usize) {
        let hint = if hint > self.last_index() { self.last_index() } else { hint };
        (hint.saturating_sub(WINDOW_BEHIND), hint.saturating_add(WINDOW_AHEAD))
    }

    /// Projection searched in the window around segment `hint` (constant cost).
    #[must_use]
    pub fn project_near(&self, x: &Vector3<f32>, hint: usize) -> Projection {
        let (lo, hi) = self.window(hint);
        self.project_range(x, lo, hi)
    }

    /// Projection searched in `hint − behind ..= hint + ahead` (clipped to the path, and
    /// to the default window: at most [`WINDOW_BEHIND`] and [`WINDOW_AHEAD`]).
    #[must_use]
    #[inline(always)] // on the control step (measured: docs/FIRMWARE.md)
    pub fn project_near_within(&self, x: &Vector3<f32>, hint: usize, behind: usize, ahead: usize) -> Projection {
        let hint = if hint > self.last_index() { self.last_index() } else { hint };
        if self.shape == PathShape::Smooth
            && let Some(seg) = self.segments.get(hint)
        {
            // On the curve: Newton from the previous segment, hopping to the next ones
            // as the root passes their ends. A local descent from where the tip was:
            // it keeps the branch (erratum 17) and costs one segment, not a window.
            let (_, along) = segment_distance2(x, seg);
            return self.projection_at(x, hint, along);
        }
        let behind = if behind < WINDOW_BEHIND { behind } else { WINDOW_BEHIND };
        let ahead = if ahead < WINDOW_AHEAD { ahead } else { WINDOW_AHEAD };
        self.project_range(x, hint.saturating_sub(behind), hint.saturating_add(ahead))
    }

    /// The projection of a point near R (the tip when insertion begins): the window
    /// around the segment nearest R, certified equal to [`Path::project_global`].
    /// Constant cost unless another part of the path comes near R.
    ///
    /// The certificate is the triangle inequality. For a segment `j` outside the window,
    /// `dist(x, j) ≥ dist(R, j) − ‖x − R‖ ≥ clearance − ‖x‖` (R is the origin). If the
    /// window's best distance is below that bound by more than the rounding of the
    /// computed distances, no outside segment is as near, so the global search (which
    /// keeps the first of equal minima) picks the same segment and, computing it the
    /// same way, the same bits. Otherwise it searches globally.
    #[must_use]
    pub fn project_from_origin(&self, x: &Vector3<f32>) -> Projection {
        let (lo, hi) = self.window(self.nearest_origin);
        let (best_dist2, k, along) = self.nearest_in(x, lo, hi);
        // Rounding of the f32 distances (relative 1e-6 of coordinates up to 10 m, and
        // of the clearance itself): far more than their error, far less than any
        // geometry that matters.
        let slack = 1e-6 * (1.0 + self.outside_clearance_m);
        let bound = self.outside_clearance_m - x.hw_norm() - slack;
        if bound > 0.0 && crate::math::sqrtf(best_dist2) < bound {
            self.projection_at(x, k, along)
        } else {
            self.project_global(x)
        }
    }

    /// Whether [`Path::project_from_origin`] would answer `x` from its window (for
    /// tests and analysis).
    #[must_use]
    pub fn origin_window_certifies(&self, x: &Vector3<f32>) -> bool {
        let (lo, hi) = self.window(self.nearest_origin);
        let (best_dist2, _, _) = self.nearest_in(x, lo, hi);
        let slack = 1e-6 * (1.0 + self.outside_clearance_m);
        let bound = self.outside_clearance_m - x.hw_norm() - slack;
        bound > 0.0 && crate::math::sqrtf(best_dist2) < bound
    }

    /// Projection on the nearest segment of the whole path (cost ∝ length; use once to
    /// initialise, then [`Path::project_near`]).
    #[must_use]
    pub fn project_global(&self, x: &Vector3<f32>) -> Projection {
        self.project_range(x, 0, self.last_index())
    }

    fn project_range(&self, x: &Vector3<f32>, lo: usize, hi: usize) -> Projection {
        let (_, k, along) = self.nearest_in(x, lo, hi);
        self.projection_at(x, k, along)
    }

    /// The nearest point of the curve to `x`, from the nearest chord's segment `k` and
    /// the distance `along` it: Newton on `(c(u) − x)·c'(u) = 0`, moving to the
    /// neighbouring segment when the root is past an end (at most [`WINDOW_AHEAD`]
    /// times). The tip is
    /// within micrometres of the curve and the chord within `Δs²/(8ρ)` of it, so two
    /// iterations reach f32 precision.
    fn refine(&self, x: &Vector3<f32>, mut k: usize, along: f32) -> (usize, f32) {
        let Some(first) = self.segments.get(k) else { return (k, 0.0) };
        let mut u = along / first.length_m;
        for _hop in 0..=WINDOW_AHEAD {
            let Some(seg) = self.segments.get(k) else { break };
            let rel = x - seg.start;
            // Two iterations: Newton doubles the digits, and the first guess (the
            // chord's) is within the chord error (~1e-2 of the segment) of the root.
            for _ in 0..2 {
                let (c, c1, c2) = seg.eval(u);
                let diff = c - rel;
                let g = diff.dot(&c1);
                let gp = c1.norm_squared() + diff.dot(&c2);
                if !(gp > 0.0) {
                    break;
                }
                u = clamp(u - g / gp, -0.5, 1.5);
            }
            if u < 0.0 && k > 0 {
                k -= 1;
                u = 1.0;
            } else if u > 1.0 && k < self.last_index() {
                k += 1;
                u = 0.0;
            } else {
                break;
            }
        }
        // Before the start, the first segment's curve continues (up to half a segment):
        // the tip that ends the approach up to the switch tolerance short of R then
        // has a lateral offset only and goes on at the tissue speed. Clamped at u = 0,
        // the offset pointed along the path and β·d sped the first periods of
        // insertion up (a jump of 3e-4 m/s in v at Ts = 10 ms).
        let lo = if k == 0 { -0.5 } else { 0.0 };
        (k, clamp(u, lo, 1.0))
    }

    /// The nearest segment of `lo..=hi` (the first of equal ones): squared distance,
    /// index, distance along it.
    fn nearest_in(&self, x: &Vector3<f32>, lo: usize, hi: usize) -> (f32, usize, f32) {
        let mut best: Option<(f32, usize, f32)> = None;
        for (k, seg) in self.segments.iter().enumerate().skip(lo).take(hi.saturating_sub(lo).saturating_add(1)) {
            let (dist2, along) = segment_distance2(x, seg);
            if best.is_none_or(|(d, _, _)| dist2 < d) {
                best = Some((dist2, k, along));
            }
        }
        best.unwrap_or((0.0, 0, 0.0))
    }

    fn projection_at(&self, x: &Vector3<f32>, k: usize, along: f32) -> Projection {
        let Some(seg) = self.segments.get(k) else {
            return Projection {
                segment: 0,
                point: self.end,
                offset: x - self.end,
                tangent: Vector3::y(),
                arc_length_m: self.length_m,
                segment_offset_m: 0.0,
                curvature_per_m: Vector3::zeros(),
            };
        };
        if self.shape == PathShape::Smooth {
            let (k, u) = self.refine(x, k, along);
            if let Some(seg) = self.segments.get(k) {
                let (c, c1, c2) = seg.eval(u);
                let speed = c1.hw_norm();
                // Arc length on the segment by the midpoint rule (its error, u³ times the
                // curvature of ‖c'‖, is far below f32 on a segment a tenth of a radius):
                // it places the tip along the path for the end test and the telemetry.
                // Clamped to the segment's arc: where the curve's speed varies strongly
                // along a segment (points far from even), the rule is off by up to a few
                // per cent of the segment, and s must stay within the path.
                let on_curve = min(u * seg.eval(0.5 * u).1.hw_norm(), seg.arc_m);
                return Projection {
                    segment: k,
                    point: seg.start + c,
                    offset: (x - seg.start) - c,
                    tangent: c1 / speed,
                    arc_length_m: seg.s_start_m + on_curve,
                    segment_offset_m: u,
                    curvature_per_m: c1.cross(&c2) / (speed * speed * speed),
                };
            }
        }
        let point = seg.start + seg.unit * along;
        Projection {
            segment: k,
            point,
            offset: x - point,
            tangent: seg.unit,
            arc_length_m: seg.s_start_m + along,
            segment_offset_m: along,
            curvature_per_m: self.curvature(k),
        }
    }

    /// Curvature vector at segment `k` (eq. 26 with erratum 12's sign):
    /// `C = K × (K⁺ − K⁻) / Δ`, K⁺ the next segment's tangent, K⁻ the previous one's
    /// (erratum 11), Δ the distance between their midpoints (`2Δs` for uniform
    /// sampling). At either end the missing neighbour is the segment itself.
    #[must_use]
    pub fn curvature(&self, k: usize) -> Vector3<f32> {
        let Some(seg) = self.segments.get(k) else {
            return Vector3::zeros();
        };
        let prev = k.checked_sub(1).and_then(|i| self.segments.get(i)).unwrap_or(seg);
        let next = self.segments.get(k.saturating_add(1)).unwrap_or(seg);
        let span = 0.5 * prev.length_m + seg.length_m + 0.5 * next.length_m;
        seg.unit.cross(&(next.unit - prev.unit)) / span
    }

    /// The displacement from the projected point `from` to the point `distance_m`
    /// further along the polyline (through its vertices, clamped at the end), walking
    /// at most [`WINDOW_AHEAD`] segments. Summed segment by segment from small numbers,
    /// so it is exact to f32 rounding of the displacement itself, not of the path's
    /// coordinates.
    #[must_use]
    pub fn displacement_along(&self, from: &Projection, distance_m: f32) -> Vector3<f32> {
        if self.shape == PathShape::Smooth {
            return self.displacement_along_curve(from, distance_m);
        }
        let mut left = max(distance_m, 0.0);
        let mut offset = from.segment_offset_m;
        let mut total = Vector3::zeros();
        for seg in self.segments.iter().skip(from.segment).take(WINDOW_AHEAD) {
            let room = max(seg.length_m - offset, 0.0);
            if left <= room {
                return total + seg.unit * left;
            }
            total += seg.unit * room;
            left -= room;
            offset = 0.0;
        }
        total
    }

    /// [`Path::displacement_along`] on the curve: from the parameter `u` of the
    /// projection, the parameter `u'` a distance `δ` further is found by Newton on the
    /// arc length (Gauss–Legendre), segment by segment; the displacement
    /// `c(u') − c(u) = a Δu + b Δu (u' + u) + d Δu (u'² + u'u + u²)` is formed from
    /// small numbers, so it is exact to the rounding of the displacement itself.
    fn displacement_along_curve(&self, from: &Projection, distance_m: f32) -> Vector3<f32> {
        let mut left = max(distance_m, 0.0);
        let mut u = from.segment_offset_m;
        let mut total = Vector3::zeros();
        // Arc lengths on a segment by the midpoint rule on ‖c'‖, whose error grows as
        // the cube of the interval: exact enough on the short intervals where it
        // matters (the step, and what is left of a segment when the step crosses its
        // end). Over a whole segment it is not: taking the segment's arc minus the
        // projection's made the speed jump at every segment crossing (2e-4 rad/s in ω
        // at Ts = 1 ms).
        let mut first = true;
        for seg in self.segments.iter().skip(from.segment).take(WINDOW_AHEAD) {
            let room = if first { (1.0 - u) * seg.eval(0.5 * (1.0 + u)).1.hw_norm() } else { seg.arc_m };
            first = false;
            if left <= room {
                // v with (v − u)·‖c'((u + v)/2)‖ = δ: a guess at the start's speed, then
                // at the midpoint's.
                let v0 = clamp(u + left / max(seg.eval(u).1.hw_norm(), 1e-12), u, 1.0);
                let v = clamp(u + left / max(seg.eval(0.5 * (u + v0)).1.hw_norm(), 1e-12), u, 1.0);
                return total + seg.delta(u, v);
            }
            total += seg.delta(u, 1.0);
            left -= room;
            u = 0.0;
        }
        total
    }

    /// [`Path::displacement_along`] backwards: how far the point `distance_m` (m, ≥ 0)
    /// *before* the projection along the path is from it (insertion frame, m), walking at
    /// most [`WINDOW_AHEAD`] segments back, and stopping at the path's start. The
    /// retraction follows it.
    #[must_use]
    pub fn displacement_back(&self, from: &Projection, distance_m: f32) -> Vector3<f32> {
        let mut left = max(distance_m, 0.0);
        let mut total = Vector3::zeros();
        let smooth = self.shape == PathShape::Smooth;
        // On the curve the position on a segment is its parameter u; on the polyline, the
        // distance from the segment's start. (Before the start, on the first segment's
        // continuation, there is nothing to walk back along.)
        let mut at = max(from.segment_offset_m, 0.0);
        let mut k = from.segment;
        for _ in 0..WINDOW_AHEAD {
            let Some(seg) = self.segments.get(k) else { break };
            let (room, step) = if smooth {
                let room = at * seg.eval(0.5 * at).1.hw_norm();
                if left <= room {
                    // v with (u − v)·‖c'((u + v)/2)‖ = δ, as forwards.
                    let v0 = clamp(at - left / max(seg.eval(at).1.hw_norm(), 1e-12), 0.0, at);
                    let v = clamp(at - left / max(seg.eval(0.5 * (at + v0)).1.hw_norm(), 1e-12), 0.0, at);
                    return total + seg.delta(at, v);
                }
                (room, seg.delta(at, 0.0))
            } else {
                let room = min(at, seg.length_m);
                if left <= room {
                    return total - seg.unit * left;
                }
                (room, -seg.unit * room)
            };
            total += step;
            left -= room;
            if k == 0 {
                break;
            }
            k -= 1;
            at = if smooth { 1.0 } else { self.segments.get(k).map_or(0.0, |s| s.length_m) };
        }
        total
    }

    /// The point at arc length `s_m` (clamped to the path), found by walking from
    /// segment `hint` at most [`WINDOW_AHEAD`] segments either way (constant cost).
    /// Returns the point and its segment.
    #[must_use]
    pub fn point_at(&self, s_m: f32, hint: usize) -> (Vector3<f32>, usize) {
        let s = clamp(s_m, 0.0, self.length_m);
        let mut k = hint.min(self.last_index());
        for _ in 0..WINDOW_AHEAD {
            let Some(seg) = self.segments.get(k) else {
                break;
            };
            if s < seg.s_start_m && k > 0 {
                k -= 1;
            } else if s > seg.s_start_m + seg.length_m && k < self.last_index() {
                k += 1;
            } else {
                break;
            }
        }
        match self.segments.get(k) {
            Some(_) if k == self.last_index() && s >= self.length_m => (self.end, k),
            Some(seg) => (seg.start + seg.unit * clamp(s - seg.s_start_m, 0.0, seg.length_m), k),
            None => (self.end, k),
        }
    }
}

impl Segment {
    /// `c(u) − M_k`, `c'(u)` and `c''(u)`.
    fn eval(&self, u: f32) -> (Vector3<f32>, Vector3<f32>, Vector3<f32>) {
        let (a, b, d) = (&self.a, &self.b, &self.d);
        let c = (a + (b + d * u) * u) * u;
        let c1 = a + (b * 2.0 + d * (3.0 * u)) * u;
        let c2 = b * 2.0 + d * (6.0 * u);
        (c, c1, c2)
    }

    /// `c(v) − c(u)`, from small numbers.
    fn delta(&self, u: f32, v: f32) -> Vector3<f32> {
        let du = v - u;
        self.a * du + self.b * (du * (v + u)) + self.d * (du * (v * v + v * u + u * u))
    }
}

/// Whether the chords `p0 → p1 → p2` turn at `p1` by more than [`CORNER_ANGLE_RAD`].
#[inline] // compiled with `Path::reshape`, its only caller: for size in the firmware
fn is_corner(p0: &Vector3<f32>, p1: &Vector3<f32>, p2: &Vector3<f32>) -> bool {
    let (c0, c1) = (p1 - p0, p2 - p1);
    !(c0.dot(&c1) >= CORNER_COSINE * c0.hw_norm() * c1.hw_norm())
}

/// The Hermite tangent (derivative in the segment's `u ∈ [0, 1]`) of a centripetal
/// Catmull–Rom spline at the middle point `p1` of `p0, p1, p2`, for the segment after it
/// (`outgoing`: `p1 → p2`) or before it (`p0 → p1`). With knot intervals `dᵢ = ‖Δᵢ‖^½`,
/// the derivative in the knot parameter is `Δ₀/d₀ − (p2 − p0)/(d₀ + d₁) + Δ₁/d₁`; it is
/// scaled by the segment's interval.
#[inline] // compiled with `Path::reshape`, its only caller: for size in the firmware
fn catmull_rom_tangent(p0: &Vector3<f32>, p1: &Vector3<f32>, p2: &Vector3<f32>, outgoing: bool) -> Vector3<f32> {
    let (c0, c1) = (p1 - p0, p2 - p1);
    let (d0, d1) = (crate::math::sqrtf(c0.hw_norm()), crate::math::sqrtf(c1.hw_norm()));
    let dt = c0 / d0 - (p2 - p0) / (d0 + d1) + c1 / d1;
    dt * if outgoing { d1 } else { d0 }
}

/// The tangent at `p1` of the segment `p1 → p2` at a corner or an end of the path,
/// from the parabola through `p1, p2, p3` (chord-length parameters `h₁`, `h₂`):
/// `Δ₁ (h₁ + h₂)/h₂ − (p3 − p1) h₁²/((h₁ + h₂) h₂)`. Second-order, where the chord
/// alone is off by half the turn per segment (3e-3 mm on the first helix segment of
/// the default path).
#[inline] // compiled with `Path::reshape`, its only caller: for size in the firmware
fn one_sided_tangent(p1: &Vector3<f32>, p2: &Vector3<f32>, p3: &Vector3<f32>) -> Vector3<f32> {
    let c1 = p2 - p1;
    let (h1, h2) = (c1.hw_norm(), (p3 - p2).hw_norm());
    c1 * ((h1 + h2) / h2) - (p3 - p1) * (h1 * h1 / ((h1 + h2) * h2))
}

/// Arc length of `c(u) = a u + b u² + d u³` from `u0` to `u1`, m: 3-point
/// Gauss–Legendre on ‖c'‖ (exact for the chord; ‖c'‖ of a segment 1/10 of a radius
/// long varies by parts in 10⁴, which the rule integrates far below f32 rounding).
#[inline] // compiled with `Path::reshape`, its only caller: for size in the firmware
fn arc_length(a: &Vector3<f32>, b: &Vector3<f32>, d: &Vector3<f32>, u0: f32, u1: f32) -> f32 {
    const NODES: [(f32, f32); 3] = [(0.0, 8.0 / 9.0), (-0.774_596_7, 5.0 / 9.0), (0.774_596_7, 5.0 / 9.0)];
    let (half, mid) = (0.5 * (u1 - u0), 0.5 * (u1 + u0));
    let mut sum = 0.0;
    for (x, w) in NODES {
        let u = mid + half * x;
        let c1 = a + (b * 2.0 + d * (3.0 * u)) * u;
        sum += w * c1.hw_norm();
    }
    sum * half
}

/// Squared distance from `x` to a segment, and the distance along it of the nearest
/// point.
#[inline(always)] // on the control step (measured: docs/FIRMWARE.md)
fn segment_distance2(x: &Vector3<f32>, seg: &Segment) -> (f32, f32) {
    let along = clamp((x - seg.start).dot(&seg.unit), 0.0, seg.length_m);
    ((x - (seg.start + seg.unit * along)).norm_squared(), along)
}

fn segment_distance(x: &Vector3<f32>, seg: &Segment) -> f32 {
    crate::math::sqrtf(segment_distance2(x, seg).0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f32, y: f32, z: f32) -> Vector3<f32> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn validation_errors_name_the_bad_point() {
        type P = Path<4>;
        assert_eq!(P::from_points(&[]), Err(PathError::TooFewPoints { len: 0 }));
        assert_eq!(P::from_points(&[v(0.0, 0.0, 0.0)]), Err(PathError::TooFewPoints { len: 1 }));
        let five = [v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(2.0, 0.0, 0.0), v(3.0, 0.0, 0.0), v(4.0, 0.0, 0.0)];
        assert_eq!(P::from_points(&five), Err(PathError::CapacityExceeded { len: 5, capacity: 4 }));
        assert_eq!(
            P::from_points(&[v(0.0, 0.0, 0.0), v(1.0, f32::NAN, 0.0), v(2.0, 0.0, 0.0)]),
            Err(PathError::NonFinitePoint { index: 1 })
        );
        assert_eq!(
            P::from_points(&[v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(1.0, 0.0, 1e-7)]),
            Err(PathError::ZeroLengthSegment { index: 1 })
        );
        assert_eq!(
            P::from_points(&[v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(2.0, 0.0, -11.0)]),
            Err(PathError::PointOutOfRange { index: 2 })
        );
        assert!(P::from_points(&five[..4]).is_ok());
        // In place: a bad rebuild leaves the path as it was; a good one replaces it.
        let mut path = P::from_points(&five[..3]).unwrap();
        let before = path.clone();
        assert_eq!(path.rebuild(&[v(0.0, 0.0, 0.0), v(0.0, 0.0, 0.0)]), Err(PathError::ZeroLengthSegment { index: 0 }));
        assert_eq!(path, before);
        path.rebuild(&five[..4]).unwrap();
        assert_eq!(path, P::from_points(&five[..4]).unwrap());
        let unset = P::unset();
        assert!(unset.is_empty() && unset.points().count() == 0);
        assert_eq!(unset.len(), 0);
        assert_eq!(P::check_points(&five[..4]), Ok(1.0));
    }

    #[test]
    fn projection_on_nearest_segment() {
        let p =
            Path::<8>::from_points(&[v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(1.0, 1.0, 0.0), v(2.0, 1.0, 0.0)]).unwrap();
        assert!((p.length_m() - 3.0).abs() < 1e-6);
        let pr = p.project_global(&v(0.4, -0.2, 0.1));
        assert_eq!(pr.segment, 0);
        assert!((pr.point - v(0.4, 0.0, 0.0)).norm() < 1e-6);
        assert!((pr.offset - v(0.0, -0.2, 0.1)).norm() < 1e-6);
        assert!((pr.arc_length_m - 0.4).abs() < 1e-6);
        let pr = p.project_near(&v(1.3, 0.6, 0.0), 0);
        assert_eq!(pr.segment, 1);
        assert!((pr.arc_length_m - 1.6).abs() < 1e-6);
        // Before the start and past the end: clamped.
        let pr = p.project_global(&v(-0.5, 0.0, 0.0));
        assert_eq!(pr.arc_length_m, 0.0);
        assert!((pr.offset - v(-0.5, 0.0, 0.0)).norm() < 1e-6);
        let pr = p.project_global(&v(2.5, 1.0, 0.0));
        assert_eq!(pr.arc_length_m, 3.0);
        // The window does not see far segments.
        let far = p.project_near(&v(2.0, 1.0, 0.0), 0);
        assert_eq!(far.segment, 2);
    }

    #[test]
    fn point_at_walks_and_clamps() {
        let p =
            Path::<8>::from_points(&[v(0.0, 0.0, 0.0), v(1.0, 0.0, 0.0), v(1.0, 1.0, 0.0), v(2.0, 1.0, 0.0)]).unwrap();
        assert_eq!(p.point_at(1.5, 0), (v(1.0, 0.5, 0.0), 1));
        assert_eq!(p.point_at(0.25, 2), (v(0.25, 0.0, 0.0), 0));
        assert_eq!(p.point_at(9.0, 0).0, v(2.0, 1.0, 0.0));
        assert_eq!(p.point_at(-1.0, 1).0, v(0.0, 0.0, 0.0));
    }

    fn circle(radius: f32, n: usize) -> std::vec::Vec<Vector3<f32>> {
        (0..n)
            .map(|i| {
                let a = i as f32 * 0.05;
                v(radius * a.cos(), radius * a.sin(), 0.0)
            })
            .collect()
    }

    /// Erratum 12: `C = +K × (K⁺ − K⁻)/(2Δs)` has ‖C‖ = 1/r on a circle and
    /// `C × K = dK/ds`, which points to the centre; the printed `−K × …` points away.
    #[test]
    fn erratum_12_curvature_sign_and_magnitude() {
        let r = 0.005;
        let p = Path::<64>::from_points(&circle(r, 40)).unwrap();
        for k in [0usize, 10, 37] {
            let c = p.curvature(k);
            let mid = p.point_at((k as f32 + 0.5) * p.length_m() / 39.0, k).0;
            let tangent = p.project_near(&mid, k).tangent;
            let to_centre = -mid.normalize();
            if k == 0 {
                // One-sided at the ends: half the turn, so half the curvature.
                assert!((c.norm() * r - 0.5).abs() < 1e-2, "{}", c.norm() * r);
                continue;
            }
            // Chord sampling: ‖C‖ = cos(θ/2)/r with θ = 0.05 rad turned per vertex.
            assert!((c.norm() * r - (0.025f32).cos()).abs() < 1e-3, "{}", c.norm() * r);
            assert!(c.normalize().dot(&v(0.0, 0.0, 1.0)) > 0.999, "binormal of a counter-clockwise circle");
            let dk_ds = c.cross(&tangent);
            assert!(dk_ds.normalize().dot(&to_centre) > 0.999, "C × K = dK/ds points to the centre");
            let printed = -c;
            assert!(printed.cross(&tangent).dot(&to_centre) < 0.0, "the printed sign points away");
        }
    }

    /// The first insertion projection: from the window around the segment nearest R
    /// when that is certified, globally otherwise, and always the global answer.
    #[test]
    fn projection_from_origin_equals_the_global_one() {
        let mut next = crate::test_rng::uniform(0xC0FF_EE11);
        let paper = crate::PaperPath::default().build::<512>().unwrap();
        // A path that leaves R and comes back to pass 0.3 mm from it, 40 segments later.
        let mut hairpin = std::vec::Vec::new();
        for i in 0..=20 {
            hairpin.push(v(0.0, i as f32 * 5e-4, 0.0));
        }
        for i in (0..=20).rev() {
            hairpin.push(v(3e-4, i as f32 * 5e-4, 0.0));
        }
        let hairpin = Path::<64>::from_points(&hairpin).unwrap();
        let (mut certified, mut fallback) = (0, 0);
        for _ in 0..2000 {
            let x = v(next(), next(), next()) * (1e-3 * next().abs());
            assert_eq!(paper.project_from_origin(&x), paper.project_global(&x), "{x}");
            assert_eq!(hairpin.project_from_origin(&x), hairpin.project_global(&x), "{x}");
            certified += usize::from(paper.origin_window_certifies(&x));
            fallback += usize::from(!hairpin.origin_window_certifies(&x));
            // Random walks that wander back near R.
            let mut pts = std::vec::Vec::new();
            let mut p = v(0.0, 0.0, 0.0);
            for _ in 0..40 {
                pts.push(p);
                p += v(next(), next(), next()) * 1e-3 + v(1e-5, 0.0, 0.0);
            }
            let walk = Path::<64>::from_points(&pts).unwrap();
            assert_eq!(walk.project_from_origin(&x), walk.project_global(&x), "{x} {pts:?}");
        }
        assert_eq!(certified, 2000, "within 1 mm of R the paper path's window always certifies");
        assert!(fallback > 500, "the hairpin's return leg 0.3 mm from R often leaves it uncertified: {fallback}");
        assert!(fallback < 2000, "and near R, far from the return leg, it certifies: {fallback}");
    }

    /// Erratum 17: the windowed search stays on the branch the tip is following even
    /// where another branch of the path is nearer (a hairpin, or the next helix turn).
    #[test]
    fn erratum_17_window_keeps_the_branch() {
        let mut pts = std::vec::Vec::new();
        for i in 0..=20 {
            pts.push(v(i as f32 * 5e-4, 0.0, 0.0));
        }
        for i in (0..=20).rev() {
            pts.push(v(i as f32 * 5e-4, 1e-3, 0.0));
        }
        let p = Path::<64>::from_points(&pts).unwrap();
        let x = v(0.0022, 6e-4, 0.0);
        let global = p.project_global(&x);
        assert!(global.segment > 20, "the return leg is nearer");
        let local = p.project_near(&x, 4);
        assert_eq!(local.segment, 4, "the window keeps the outbound leg");
        assert!((local.offset - v(0.0, 6e-4, 0.0)).norm() < 1e-7);
    }
}
