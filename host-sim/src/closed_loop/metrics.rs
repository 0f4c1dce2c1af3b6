//! Ground-truth metrics, in f64, against the true robot pose.
//!
//! - RCM error: distance from R to the tool-axis line.
//! - Path error to the sampled path: distance from the tip to the nearest segment of
//!   the polyline the controller follows (the whole path's nearest, found near the
//!   previous one with a proof that no other is nearer: [`Polyline`]).
//! - Path error to the continuous curve: distance from the tip to the analytic line and
//!   helix the polyline samples (it adds the chord error `Δs²/(8·radius)`), to a user
//!   polyline itself, or to the densely sampled smooth curve through waypoints.

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use controller_core::PaperPath;

/// Running statistics of one quantity.
#[derive(Debug, Clone, Copy, Default)]
pub struct Stats {
    n: u64,
    mean: f64,
    m2: f64,
    sum_sq: f64,
    max: f64,
}

/// Summary of a [`Stats`], in the unit it was fed scaled to mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Summary {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Root mean square.
    pub rms: f64,
    /// Maximum.
    pub max: f64,
}

impl Stats {
    /// Adds a sample (Welford's update).
    pub fn push(&mut self, x: f64) {
        self.n += 1;
        let d = x - self.mean;
        self.mean += d / self.n as f64;
        self.m2 += d * (x - self.mean);
        self.sum_sq += x * x;
        self.max = self.max.max(x);
    }

    /// Number of samples.
    #[must_use]
    pub fn count(&self) -> u64 {
        self.n
    }

    /// The summary, multiplied by `scale` (1000 for m → mm). All zero without samples.
    #[must_use]
    pub fn summary(&self, scale: f64) -> Summary {
        if self.n == 0 {
            return Summary { mean: 0.0, std: 0.0, rms: 0.0, max: 0.0 };
        }
        let n = self.n as f64;
        Summary {
            mean: self.mean * scale,
            std: (self.m2 / n).max(0.0).sqrt() * scale,
            rms: (self.sum_sq / n).sqrt() * scale,
            max: self.max * scale,
        }
    }
}

/// The largest change of the commanded twist from one control period to the next, in
/// insertion: the Euclidean norm of the difference of the E-frame vectors v and ω of two
/// consecutive periods that are both in the insertion phase (the phase-switch period,
/// whose predecessor is an approach period, and the Done period are not counted), and the
/// same divided by the period Ts. All zero with fewer than two insertion periods.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct TwistChange {
    /// max |v_k − v_(k−1)|, m/s.
    pub linear_m_s: f64,
    /// max |ω_k − ω_(k−1)|, rad/s.
    pub angular_rad_s: f64,
    /// `linear_m_s` / Ts: the largest commanded linear acceleration, m/s².
    pub linear_m_s2: f64,
    /// `angular_rad_s` / Ts: the largest commanded angular acceleration, rad/s².
    pub angular_rad_s2: f64,
}

/// Running maximum of the change of the commanded twist between consecutive insertion
/// periods (see [`TwistChange`]). Feed it every period's twist and whether the period was
/// in insertion.
#[derive(Debug, Clone, Copy, Default)]
pub struct TwistChangeMax {
    /// The previous period's twist, `[v; ω]` in f64, if that period was in insertion.
    prev: Option<([f64; 3], [f64; 3])>,
    linear: f64,
    angular: f64,
}

impl TwistChangeMax {
    /// One period's commanded twist (E frame, m/s and rad/s), `insertion` if the period
    /// was in the insertion phase.
    pub fn push(&mut self, v: [f32; 3], w: [f32; 3], insertion: bool) {
        if !insertion {
            self.prev = None;
            return;
        }
        let (v, w) = (v.map(f64::from), w.map(f64::from));
        if let Some((pv, pw)) = self.prev {
            let norm = |a: [f64; 3], b: [f64; 3]| Vector3::new(a[0] - b[0], a[1] - b[1], a[2] - b[2]).norm();
            self.linear = self.linear.max(norm(v, pv));
            self.angular = self.angular.max(norm(w, pw));
        }
        self.prev = Some((v, w));
    }

    /// The maxima, and per second over the control period `ts` (s).
    #[must_use]
    pub fn summary(&self, ts: f64) -> TwistChange {
        TwistChange {
            linear_m_s: self.linear,
            angular_rad_s: self.angular,
            linear_m_s2: self.linear / ts,
            angular_rad_s2: self.angular / ts,
        }
    }
}

/// Distance from `r` to the line through `e` along the unit `axis`, m.
#[must_use]
pub fn distance_to_line(r: &Vector3<f64>, e: &Vector3<f64>, axis: &Vector3<f64>) -> f64 {
    (r - e).cross(axis).norm()
}

/// Distance from `p` to the segment `a`–`b`, m.
#[must_use]
pub fn distance_to_segment(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    distance_sq_to_segment(p, a, b).sqrt()
}

/// The square of [`distance_to_segment`], m²: its square root is `distance_to_segment`
/// bit for bit (nalgebra's `norm` is `norm_squared().sqrt()`). NaN for a segment of zero
/// length, which `f64::min` then passes over.
#[inline]
fn distance_sq_to_segment(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let d = b - a;
    let t = ((p - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
    (p - (a + d * t)).norm_squared()
}

/// A polyline prepared for nearest-segment queries that answer exactly (the same f64
/// bits) what the global search — [`distance_to_segment`] to every segment, folded with
/// `f64::min` — answers, while computing only the few segments near the answer.
///
/// The segments are grouped in leaves of [`LEAF`] consecutive segments, under a binary
/// tree of axis-aligned bounding boxes (each node the union of two). A query first
/// evaluates the leaf of the hint, comparing squared distances: the previous answer,
/// moved on as far as it moved the time before (the tip goes along the path at a nearly
/// steady speed), so this is nearly always the answer already. It then proves it, or finds a nearer segment, by climbing from that leaf to
/// the root and searching each sibling subtree on the way: a subtree is skipped when the
/// distance from the point to its box is at least the best distance found so far plus a
/// margin; a leaf that is not skipped has its segments evaluated. One square root at the
/// end, and one each time a nearer segment is found.
///
/// **Why a skip is safe.** A box holds every vertex of its segments (its bounds are their
/// coordinates' exact minima and maxima), so, being convex, every point of them: no point
/// of those segments is nearer to `p` than the box is.
///
/// **Why the bits are the global search's.** A computed distance differs from the true one
/// by rounding only (the computed nearest point is within a few ulps of the segment, its
/// distance to `p` a few ulps off), and so does the computed distance to a box: all of it
/// below `32·ε·(|p|₁ + max|P_i|₁)`. The margin is `1e-9` times that scale, some 10⁵ times
/// more. So a skipped segment's *computed* distance is at least the best computed so far,
/// and cannot lower the minimum (the best only decreases as the search goes on). The answer
/// is the least squared distance of the evaluated segments, then one square root: `sqrt` is
/// correctly rounded, hence monotone, so `sqrt(min x_i) = min sqrt(x_i)`; a NaN (a
/// zero-length segment) is passed over as `f64::min` passes it over. Each squared distance
/// is computed by the same operations as in [`distance_to_segment`] (the segment's
/// `b − a` and its squared norm are stored, not recomputed: the same bits). A NaN point
/// never skips (every comparison with NaN is false), so every segment is evaluated.
///
/// (An earlier version skipped runs along the path with the triangle inequality and the
/// arc length, `|p − q| ≥ |p − P_j| − arc(P_j, q)`: exact too, but on the paper's helix,
/// whose turns are 2 mm apart and 31 mm long, it made some 35 short jumps per query.)
///
/// The prepared geometry is shared (an [`Arc`]): a clone is cheap and has its own hint,
/// so the many runs of a sweep prepare it once.
#[derive(Debug)]
pub struct Polyline {
    shared: Arc<Prepared>,
    /// The nearest segment of the last query. Atomic only so that a prepared path can be
    /// shared by a sweep's threads, each run cloning it (`Relaxed`: it is a hint; the
    /// answer is the same whatever segment the search starts from).
    hint: AtomicUsize,
    /// The nearest segment of the query before it.
    previous: AtomicUsize,
}

impl Clone for Polyline {
    fn clone(&self) -> Self {
        let load = |a: &AtomicUsize| AtomicUsize::new(a.load(Ordering::Relaxed));
        Self { shared: Arc::clone(&self.shared), hint: load(&self.hint), previous: load(&self.previous) }
    }
}

/// What [`Polyline`] prepares once for every query.
#[derive(Debug)]
struct Prepared {
    points: Vec<Vector3<f64>>,
    /// Per segment: its start `a`, `d = b − a` and `|d|²`.
    segments: Vec<Segment>,
    /// `levels[0]`: the box of each leaf (segments `LEAF·i ..`); `levels[k + 1][i]`: the
    /// union of `levels[k][2i]` and `levels[k][2i + 1]`; the last level has one box.
    levels: Vec<Vec<Aabb>>,
    /// `max |P_i|₁`, m: with `|p|₁`, the scale of the rounding errors.
    extent: f64,
}

/// Segments per leaf of the box tree.
pub const LEAF: usize = 4;

/// The margin per metre of scale (see [`Polyline`]).
const MARGIN_PER_M: f64 = 1e-9;

#[derive(Debug, Clone, Copy)]
struct Segment {
    a: Vector3<f64>,
    d: Vector3<f64>,
    d_sq: f64,
}

impl Segment {
    /// [`distance_sq_to_segment`], from the stored `d` and `|d|²`.
    #[inline]
    fn distance_sq(&self, p: &Vector3<f64>) -> f64 {
        let t = ((p - self.a).dot(&self.d) / self.d_sq).clamp(0.0, 1.0);
        (p - (self.a + self.d * t)).norm_squared()
    }
}

/// An axis-aligned box, m.
#[derive(Debug, Clone, Copy)]
struct Aabb {
    lo: [f64; 3],
    hi: [f64; 3],
}

impl Aabb {
    fn of(points: &[Vector3<f64>]) -> Self {
        let mut b = Self { lo: [f64::INFINITY; 3], hi: [f64::NEG_INFINITY; 3] };
        for p in points {
            for k in 0..3 {
                b.lo[k] = b.lo[k].min(p[k]);
                b.hi[k] = b.hi[k].max(p[k]);
            }
        }
        b
    }

    fn union(&self, o: &Self) -> Self {
        let mut b = *self;
        for k in 0..3 {
            b.lo[k] = b.lo[k].min(o.lo[k]);
            b.hi[k] = b.hi[k].max(o.hi[k]);
        }
        b
    }

    /// Squared distance from `p` to the box (0 inside; for a NaN `p`, whatever: a NaN
    /// margin skips nothing).
    #[inline]
    fn distance_sq(&self, p: &Vector3<f64>) -> f64 {
        let mut s = 0.0;
        for k in 0..3 {
            let (below, above) = (self.lo[k] - p[k], p[k] - self.hi[k]);
            let e = if below > above { below } else { above };
            let e = if e > 0.0 { e } else { 0.0 };
            s += e * e;
        }
        s
    }
}

/// The search's state: the best squared distance so far, its segment, and the squared
/// distance a box must reach to be skipped.
struct Best {
    sq: f64,
    segment: usize,
    skip_sq: f64,
    margin: f64,
}

impl Best {
    #[inline]
    fn take(&mut self, d_sq: f64, segment: usize) {
        if d_sq < self.sq {
            self.sq = d_sq;
            self.segment = segment;
            let bound = self.sq.sqrt() + self.margin;
            self.skip_sq = bound * bound;
        }
    }
}

impl Polyline {
    /// `points`, m.
    #[must_use]
    pub fn new(points: Vec<Vector3<f64>>) -> Self {
        let segments: Vec<Segment> = points
            .windows(2)
            .map(|w| {
                let d = w[1] - w[0];
                Segment { a: w[0], d, d_sq: d.norm_squared() }
            })
            .collect();
        let n = segments.len();
        let mut levels = Vec::new();
        if n > 0 {
            let leaves: Vec<Aabb> =
                (0..n.div_ceil(LEAF)).map(|i| Aabb::of(&points[LEAF * i..=(LEAF * i + LEAF).min(n)])).collect();
            levels.push(leaves);
            while levels[levels.len() - 1].len() > 1 {
                let last = &levels[levels.len() - 1];
                let up = last.chunks(2).map(|c| c.iter().skip(1).fold(c[0], |a, b| a.union(b))).collect();
                levels.push(up);
            }
        }
        let extent = points.iter().map(|p| p.abs().sum()).fold(0.0, f64::max);
        Self {
            shared: Arc::new(Prepared { points, segments, levels, extent }),
            hint: AtomicUsize::new(0),
            previous: AtomicUsize::new(0),
        }
    }

    /// The points, m.
    #[must_use]
    pub fn points(&self) -> &[Vector3<f64>] {
        &self.shared.points
    }

    /// Distance from `p` to the nearest segment, m (infinite with fewer than two
    /// points): the global search's answer, bit for bit (see [`Polyline`]).
    #[must_use]
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        if self.shared.segments.is_empty() {
            return f64::INFINITY;
        }
        let n = self.shared.segments.len();
        let last = self.hint.load(Ordering::Relaxed).min(n - 1);
        let previous = self.previous.load(Ordering::Relaxed).min(n - 1);
        // Start from the last answer moved on as far as it moved the time before: a tip
        // going along the path at a steady speed passes several segments per period, and
        // a start near the answer makes the best distance small at once, so that the
        // climb below skips nearly every subtree. Any start gives the same answer.
        let k = (2 * last).saturating_sub(previous).min(n - 1);
        let margin = (self.shared.extent + p.abs().sum()) * MARGIN_PER_M;
        let mut best = Best { sq: f64::INFINITY, segment: k, skip_sq: f64::INFINITY, margin };
        let mut node = k / LEAF;
        self.leaf(p, node, &mut best);
        for level in 0..self.shared.levels.len() - 1 {
            let sibling = node ^ 1;
            if sibling < self.shared.levels[level].len() {
                self.search(p, level, sibling, &mut best);
            }
            node /= 2;
        }
        self.previous.store(last, Ordering::Relaxed);
        self.hint.store(best.segment, Ordering::Relaxed);
        best.sq.sqrt()
    }

    #[inline]
    fn leaf(&self, p: &Vector3<f64>, i: usize, best: &mut Best) {
        let first = LEAF * i;
        for (s, seg) in self.shared.segments[first..(first + LEAF).min(self.shared.segments.len())].iter().enumerate() {
            best.take(seg.distance_sq(p), first + s);
        }
    }

    fn search(&self, p: &Vector3<f64>, level: usize, i: usize, best: &mut Best) {
        // `>=` is false for a NaN: a NaN point or bound skips nothing.
        if self.shared.levels[level][i].distance_sq(p) >= best.skip_sq {
            return;
        }
        if level == 0 {
            self.leaf(p, i, best);
            return;
        }
        self.search(p, level - 1, 2 * i, best);
        if 2 * i + 1 < self.shared.levels[level - 1].len() {
            self.search(p, level - 1, 2 * i + 1, best);
        }
    }

    /// The global search: [`distance_to_segment`] to every segment, the least (for tests
    /// and benchmarks).
    #[must_use]
    pub fn distance_global(&self, p: &Vector3<f64>) -> f64 {
        self.shared.points.windows(2).map(|w| distance_to_segment(p, &w[0], &w[1])).fold(f64::INFINITY, f64::min)
    }
}

/// The continuous curve a path samples (insertion frame).
#[derive(Debug, Clone, PartialEq)]
pub enum Continuous {
    /// The paper's line then helix, in closed form.
    LineHelix(PaperPath),
    /// A polyline (a user polyline itself, or a smooth curve sampled densely), m.
    Polyline(Vec<Vector3<f64>>),
}

/// [`Continuous`], prepared for queries.
#[derive(Debug, Clone)]
enum Curve {
    /// The line's length, m, and the helix.
    LineHelix(f64, Helix),
    Polyline(Polyline),
}

/// The parts of a [`PathTruth`] that do not depend on where the path is placed: the
/// sampled polyline (insertion frame) and the continuous curve, prepared for queries.
/// A clone is cheap (the prepared polylines are shared): the runs of a sweep, which all
/// follow the same path, prepare it once.
#[derive(Debug, Clone)]
pub struct PathShapes {
    polyline_insertion: Polyline,
    curve: Curve,
}

impl PathShapes {
    /// `points` are the controller's path points (insertion frame, f32).
    #[must_use]
    pub fn new(points: impl Iterator<Item = Vector3<f32>>, spec: Continuous) -> Self {
        let curve = match spec {
            Continuous::LineHelix(s) => Curve::LineHelix(f64::from(s.line_length_m), Helix::new(&s)),
            Continuous::Polyline(points) => Curve::Polyline(Polyline::new(points)),
        };
        Self { polyline_insertion: Polyline::new(points.map(|p| p.cast()).collect()), curve }
    }
}

/// The desired path in the world, as the metrics see it: the sampled polyline the
/// controller follows and the continuous curve it samples, both placed by the
/// insertion frame (origin R, world ← insertion rotation `frame`).
#[derive(Debug, Clone)]
pub struct PathTruth {
    origin: Vector3<f64>,
    frame: Matrix3<f64>,
    /// `frame` transposed (insertion ← world).
    frame_t: Matrix3<f64>,
    polyline_insertion: Polyline,
    curve: Curve,
}

/// One tip against a [`PathTruth`], m (see [`PathTruth::errors`]).
#[derive(Debug, Clone, Copy)]
pub struct TipErrors {
    /// [`PathTruth::depth`].
    pub depth: f64,
    /// [`PathTruth::distance_sampled`].
    pub sampled: f64,
    /// The point in the insertion frame.
    insertion: Vector3<f64>,
}

impl PathTruth {
    /// `points` are the controller's path points (insertion frame, f32).
    #[must_use]
    pub fn new(
        origin: Vector3<f64>,
        frame: Matrix3<f64>,
        points: impl Iterator<Item = Vector3<f32>>,
        spec: Continuous,
    ) -> Self {
        Self::placed(origin, frame, PathShapes::new(points, spec))
    }

    /// `shapes` placed at `origin` with the rotation `frame` (world ← insertion).
    #[must_use]
    pub fn placed(origin: Vector3<f64>, frame: Matrix3<f64>, shapes: PathShapes) -> Self {
        let PathShapes { polyline_insertion, curve } = shapes;
        Self { origin, frame, frame_t: frame.transpose(), polyline_insertion, curve }
    }

    /// The depth of a world point and its distance to the sampled polyline, with the
    /// point taken to the insertion frame once: the bits of [`PathTruth::depth`] and
    /// [`PathTruth::distance_sampled`] (the same operations on the same point).
    #[must_use]
    pub fn errors(&self, p_world: &Vector3<f64>) -> TipErrors {
        let p = self.to_insertion(p_world);
        TipErrors { depth: p.y, sampled: self.polyline_insertion.distance(&p), insertion: p }
    }

    /// [`PathTruth::distance_continuous`] of the point of `errors` (its bits).
    #[must_use]
    pub fn distance_continuous_of(&self, errors: &TipErrors) -> f64 {
        self.distance_continuous_insertion(&errors.insertion)
    }

    /// The controller's path points in the world frame, m.
    #[must_use]
    pub fn path_world(&self) -> Vec<Vector3<f64>> {
        self.polyline_insertion.points().iter().map(|p| self.origin + self.frame * p).collect()
    }

    /// A world point in the insertion frame.
    #[must_use]
    pub fn to_insertion(&self, p_world: &Vector3<f64>) -> Vector3<f64> {
        self.frame_t * (p_world - self.origin)
    }

    /// Depth of a world point past R along the insertion axis y_r, m.
    #[must_use]
    pub fn depth(&self, p_world: &Vector3<f64>) -> f64 {
        self.to_insertion(p_world).y
    }

    /// Distance to the sampled polyline, m: the nearest of all its segments (found near
    /// the previous query's, with a proof that the others are not nearer: [`Polyline`]).
    #[must_use]
    pub fn distance_sampled(&self, p_world: &Vector3<f64>) -> f64 {
        self.polyline_insertion.distance(&self.to_insertion(p_world))
    }

    /// Distance to the continuous curve, m.
    #[must_use]
    pub fn distance_continuous(&self, p_world: &Vector3<f64>) -> f64 {
        let p = self.to_insertion(p_world);
        self.distance_continuous_insertion(&p)
    }

    /// [`PathTruth::distance_continuous`] of a point already in the insertion frame.
    fn distance_continuous_insertion(&self, p: &Vector3<f64>) -> f64 {
        let p = *p;
        match &self.curve {
            Curve::LineHelix(d_line, helix) => {
                let line = distance_to_segment(&p, &Vector3::zeros(), &Vector3::new(0.0, *d_line, 0.0));
                line.min(helix.distance(&p))
            }
            Curve::Polyline(poly) => poly.distance(&p),
        }
    }
}

/// The paper's helix, prepared: its constants and end points computed once.
#[derive(Debug, Clone)]
struct Helix {
    r: f64,
    d0: f64,
    c: f64,
    phi_end: f64,
    /// `h(0)` and `h(phi_end)`.
    ends: [Vector3<f64>; 2],
}

impl Helix {
    fn new(s: &PaperPath) -> Self {
        let (r, d0) = (f64::from(s.helix_radius_m), f64::from(s.line_length_m));
        let c = f64::from(s.helix_pitch_m) / std::f64::consts::TAU;
        let phi_end = f64::from(s.helix_turns) * std::f64::consts::TAU;
        let mut helix = Self { r, d0, c, phi_end, ends: [Vector3::zeros(); 2] };
        helix.ends = [helix.h(0.0), helix.h(phi_end)];
        helix
    }

    #[inline]
    fn h(&self, phi: f64) -> Vector3<f64> {
        let (r, d0, c) = (self.r, self.d0, self.c);
        Vector3::new(r - r * phi.cos(), d0 + c * phi, r * phi.sin())
    }

    /// Distance from `p` to the helix: Newton from the point's angle about the helix axis
    /// on the two turns nearest in depth, and the end points.
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        let (r, d0, c, phi_end) = (self.r, self.d0, self.c, self.phi_end);
        let dh = |phi: f64| Vector3::new(r * phi.sin(), c, r * phi.cos());
        let ddh = |phi: f64| Vector3::new(r * phi.cos(), 0.0, -r * phi.sin());
        let angle = p.z.atan2(r - p.x);
        let turns = ((p.y - d0) / c - angle) / std::f64::consts::TAU;
        let mut best = f64::INFINITY;
        let starts = [turns.floor(), turns.ceil()];
        // On a whole number of turns both starts are the same: once is enough.
        let count = if starts[0] == starts[1] { 1 } else { 2 };
        for k in &starts[..count] {
            let mut phi = (angle + k * std::f64::consts::TAU).clamp(0.0, phi_end);
            // `h(phi) − p` for the final `phi`, when the loop already has it.
            let mut last = None;
            for _ in 0..20 {
                let diff = self.h(phi) - p;
                let g = diff.dot(&dh(phi));
                let gp = dh(phi).norm_squared() + diff.dot(&ddh(phi));
                if gp <= 0.0 {
                    last = Some(diff);
                    break;
                }
                let next = (phi - g / gp).clamp(0.0, phi_end);
                if (next - phi).abs() < 1e-15 {
                    last = Some(diff);
                    break;
                }
                phi = next;
            }
            best = best.min(last.unwrap_or_else(|| self.h(phi) - p).norm());
        }
        best.min((self.ends[0] - p).norm()).min((self.ends[1] - p).norm())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The paper's path, as the controller samples it (f32 points, in f64).
    fn helix() -> Vec<Vector3<f64>> {
        PaperPath::default().build::<1024>().unwrap().points().map(|p| p.cast()).collect()
    }

    /// 40 mm out along y, a U-turn of radius 0.2 mm, 40 mm back: the way back is 0.4 mm
    /// from the way out in space and up to 80 mm from it along the path.
    fn hairpin() -> Vec<Vector3<f64>> {
        let step = 0.0005;
        let mut pts: Vec<_> = (0..=80).map(|i| Vector3::new(0.0, f64::from(i) * step, 0.0)).collect();
        let (r, top) = (0.0002, 80.0 * step);
        for k in 1..8 {
            let a = std::f64::consts::PI * f64::from(k) / 8.0;
            pts.push(Vector3::new(r - r * a.cos(), top + r * a.sin(), 0.0));
        }
        pts.extend((0..=80).rev().map(|i| Vector3::new(2.0 * r, f64::from(i) * step, 0.0)));
        pts
    }

    /// A query point: near a point of the path (within `near` m of it) or anywhere in a
    /// box of ±0.3 m.
    fn query(path: &[Vector3<f64>], pick: (usize, f64, [f64; 3], bool), near: f64) -> Vector3<f64> {
        let (i, t, o, far) = pick;
        if far {
            return Vector3::from(o) * 0.3;
        }
        let (a, b) = (path[i % (path.len() - 1)], path[i % (path.len() - 1) + 1]);
        a + (b - a) * t + Vector3::from(o) * near
    }

    fn picks() -> impl Strategy<Value = Vec<(usize, f64, [f64; 3], bool)>> {
        prop::collection::vec(
            (0usize..2000, 0.0..1.0f64, [-1.0..1.0f64, -1.0..1.0, -1.0..1.0], prop::bool::weighted(0.1)),
            1..40,
        )
    }

    fn same_bits(poly: &Polyline, p: &Vector3<f64>) -> Result<(), TestCaseError> {
        let (fast, global) = (poly.distance(p), poly.distance_global(p));
        prop_assert_eq!(fast.to_bits(), global.to_bits(), "at {:?}: {} vs {}", p, fast, global);
        Ok(())
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        /// Sequences of queries on one polyline (each starts from the previous answer's
        /// hint): near the helix (within 1 µm to 5 mm), far from it, jumping about.
        #[test]
        fn windowed_search_is_the_global_search_on_the_helix(picks in picks(), near in prop::sample::select(vec![1e-6, 1e-4, 1e-3, 5e-3])) {
            let path = helix();
            let poly = Polyline::new(path.clone());
            for pick in picks {
                same_bits(&poly, &query(&path, pick, near))?;
            }
        }

        /// On the hairpin, where a part of the path far along it is near in space.
        #[test]
        fn windowed_search_is_the_global_search_on_a_hairpin(picks in picks(), near in prop::sample::select(vec![1e-6, 1e-4, 4e-4, 2e-3])) {
            let path = hairpin();
            let poly = Polyline::new(path.clone());
            for pick in picks {
                same_bits(&poly, &query(&path, pick, near))?;
            }
        }

        /// A tip moving along the path by small steps, as in a run.
        #[test]
        fn windowed_search_is_the_global_search_along_the_path(start in 0usize..200, step in 1usize..6, o in [-1.0..1.0f64, -1.0..1.0, -1.0..1.0], near in 1e-7..1e-3f64) {
            for path in [helix(), hairpin()] {
                let poly = Polyline::new(path.clone());
                let mut i = start % (path.len() - 1);
                while i + 1 < path.len() {
                    same_bits(&poly, &query(&path, (i, 0.5, o, false), near))?;
                    i += step;
                }
            }
        }

        /// Random polylines (random walks, with repeated points: zero-length segments).
        #[test]
        fn windowed_search_is_the_global_search_on_random_polylines(
            steps in prop::collection::vec(([-1.0..1.0f64, -1.0..1.0, -1.0..1.0], prop::bool::weighted(0.05)), 1..300),
            picks in picks(),
            near in 1e-6..1e-2f64,
        ) {
            let mut path = vec![Vector3::new(0.01, -0.02, 0.03)];
            for (d, repeat) in steps {
                let last = path[path.len() - 1];
                path.push(if repeat { last } else { last + Vector3::from(d) * 1e-3 });
            }
            let poly = Polyline::new(path.clone());
            if path.len() < 2 {
                return Ok(());
            }
            for pick in picks {
                same_bits(&poly, &query(&path, pick, near))?;
            }
        }
    }

    /// The helix distance as it was before [`Helix`] kept its constants and end points
    /// and reused the last Newton step's `h(phi) − p`: the reference for the bits.
    fn distance_helix_reference(s: &PaperPath, p: &Vector3<f64>) -> f64 {
        let (r, d0) = (f64::from(s.helix_radius_m), f64::from(s.line_length_m));
        let c = f64::from(s.helix_pitch_m) / std::f64::consts::TAU;
        let phi_end = f64::from(s.helix_turns) * std::f64::consts::TAU;
        let h = |phi: f64| Vector3::new(r - r * phi.cos(), d0 + c * phi, r * phi.sin());
        let dh = |phi: f64| Vector3::new(r * phi.sin(), c, r * phi.cos());
        let ddh = |phi: f64| Vector3::new(r * phi.cos(), 0.0, -r * phi.sin());
        let angle = p.z.atan2(r - p.x);
        let turns = ((p.y - d0) / c - angle) / std::f64::consts::TAU;
        let mut best = f64::INFINITY;
        for k in [turns.floor(), turns.ceil()] {
            let mut phi = (angle + k * std::f64::consts::TAU).clamp(0.0, phi_end);
            for _ in 0..20 {
                let diff = h(phi) - p;
                let g = diff.dot(&dh(phi));
                let gp = dh(phi).norm_squared() + diff.dot(&ddh(phi));
                if gp <= 0.0 {
                    break;
                }
                let next = (phi - g / gp).clamp(0.0, phi_end);
                if (next - phi).abs() < 1e-15 {
                    break;
                }
                phi = next;
            }
            best = best.min((h(phi) - p).norm());
        }
        best.min((h(0.0) - p).norm()).min((h(phi_end) - p).norm())
    }

    proptest! {
        /// The prepared helix gives the former function's bits, near the helix and far.
        #[test]
        fn helix_distance_keeps_its_bits(picks in picks(), near in prop::sample::select(vec![0.0, 1e-7, 1e-4, 3e-3, 2e-2])) {
            let spec = PaperPath::default();
            let prepared = Helix::new(&spec);
            let path = helix();
            for pick in picks {
                let p = query(&path, pick, near);
                prop_assert_eq!(prepared.distance(&p).to_bits(), distance_helix_reference(&spec, &p).to_bits(), "{:?}", p);
            }
        }
    }

    #[test]
    fn degenerate_polylines() {
        assert_eq!(Polyline::new(vec![]).distance(&Vector3::zeros()), f64::INFINITY);
        assert_eq!(Polyline::new(vec![Vector3::x()]).distance(&Vector3::zeros()), f64::INFINITY);
        let poly = Polyline::new(vec![Vector3::x(), Vector3::x(), Vector3::y()]);
        for p in [Vector3::zeros(), Vector3::new(f64::NAN, 0.0, 0.0), Vector3::new(1.0, 1.0, 1.0) * 1e300] {
            assert_eq!(poly.distance(&p).to_bits(), poly.distance_global(&p).to_bits(), "{p:?}");
        }
    }

    #[test]
    fn stats() {
        let mut s = Stats::default();
        for x in [1.0, 2.0, 3.0, 4.0] {
            s.push(x);
        }
        let m = s.summary(1.0);
        assert_eq!(m.mean, 2.5);
        assert!((m.std - 1.25f64.sqrt()).abs() < 1e-12);
        assert!((m.rms - 7.5f64.sqrt()).abs() < 1e-12);
        assert_eq!(m.max, 4.0);
    }

    #[test]
    fn helix_distance() {
        let spec = PaperPath::default();
        let path = spec.build::<512>().unwrap();
        let truth = PathTruth::new(Vector3::zeros(), Matrix3::identity(), path.points(), Continuous::LineHelix(spec));
        // Points on the curve: zero; sampled points are on it too (f32 rounding).
        for phi in [0.0, 1.0, 7.0, 18.0] {
            let r = f64::from(spec.helix_radius_m);
            let c = f64::from(spec.helix_pitch_m) / std::f64::consts::TAU;
            let d0 = f64::from(spec.line_length_m);
            let p = Vector3::new(r - r * f64::cos(phi), d0 + c * phi, r * f64::sin(phi));
            assert!(truth.distance_continuous(&p) < 1e-12);
            // A point 0.1 mm outwards radially is 0.1 mm away.
            let out = p + Vector3::new(-f64::cos(phi), 0.0, f64::sin(phi)) * 1e-4;
            assert!((truth.distance_continuous(&out) - 1e-4).abs() < 1e-8, "{}", truth.distance_continuous(&out));
        }
        for p in path.points() {
            assert!(truth.distance_continuous(&p.cast()) < 1e-8);
        }
        // Midpoint of a helix chord: the chord error Δs²/(8ρ) with ρ the radius of curvature.
        let pts: Vec<_> = path.points().collect();
        let mid = (pts[100] + pts[101]).cast::<f64>() / 2.0;
        let rho = (0.005f64.powi(2) + (0.002 / std::f64::consts::TAU).powi(2)) / 0.005;
        let chord = (pts[101] - pts[100]).cast::<f64>().norm();
        // Within the f32 rounding of the two points (~2e-9 m at 20 mm).
        assert!(
            (truth.distance_continuous(&mid) - chord * chord / (8.0 * rho)).abs() < 5e-9,
            "{} vs {}",
            truth.distance_continuous(&mid),
            chord * chord / (8.0 * rho)
        );
        assert!(truth.distance_sampled(&mid) < 1e-9);
    }
}
