//! Ground-truth metrics, in f64, against the true robot pose.
//!
//! - RCM error: distance from R to the tool-axis line.
//! - Path error to the sampled path: distance from the tip to the nearest segment of
//!   the polyline the controller follows (searched over the whole path).
//! - Path error to the continuous curve: distance from the tip to the analytic line and
//!   helix the polyline samples (it adds the chord error `Δs²/(8·radius)`), to a user
//!   polyline itself, or to the densely sampled smooth curve through waypoints.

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
    let d = b - a;
    let t = ((p - a).dot(&d) / d.norm_squared()).clamp(0.0, 1.0);
    (p - (a + d * t)).norm()
}

/// The continuous curve a path samples (insertion frame).
#[derive(Debug, Clone, PartialEq)]
pub enum Continuous {
    /// The paper's line then helix, in closed form.
    LineHelix(PaperPath),
    /// A polyline (a user polyline itself, or a smooth curve sampled densely), m.
    Polyline(Vec<Vector3<f64>>),
}

/// The desired path in the world, as the metrics see it: the sampled polyline the
/// controller follows and the continuous curve it samples, both placed by the
/// insertion frame (origin R, world ← insertion rotation `frame`).
#[derive(Debug, Clone)]
pub struct PathTruth {
    origin: Vector3<f64>,
    frame: Matrix3<f64>,
    polyline_insertion: Vec<Vector3<f64>>,
    spec: Continuous,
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
        Self { origin, frame, polyline_insertion: points.map(|p| p.cast()).collect(), spec }
    }

    /// The controller's path points in the world frame, m.
    #[must_use]
    pub fn path_world(&self) -> Vec<Vector3<f64>> {
        self.polyline_insertion.iter().map(|p| self.origin + self.frame * p).collect()
    }

    /// A world point in the insertion frame.
    #[must_use]
    pub fn to_insertion(&self, p_world: &Vector3<f64>) -> Vector3<f64> {
        self.frame.transpose() * (p_world - self.origin)
    }

    /// Depth of a world point past R along the insertion axis y_r, m.
    #[must_use]
    pub fn depth(&self, p_world: &Vector3<f64>) -> f64 {
        self.to_insertion(p_world).y
    }

    /// Distance to the sampled polyline, m.
    #[must_use]
    pub fn distance_sampled(&self, p_world: &Vector3<f64>) -> f64 {
        let p = self.to_insertion(p_world);
        self.polyline_insertion.windows(2).map(|w| distance_to_segment(&p, &w[0], &w[1])).fold(f64::INFINITY, f64::min)
    }

    /// Distance to the continuous curve, m.
    #[must_use]
    pub fn distance_continuous(&self, p_world: &Vector3<f64>) -> f64 {
        let p = self.to_insertion(p_world);
        match &self.spec {
            Continuous::LineHelix(s) => {
                let d_line = f64::from(s.line_length_m);
                let line = distance_to_segment(&p, &Vector3::zeros(), &Vector3::new(0.0, d_line, 0.0));
                line.min(distance_helix(s, &p))
            }
            Continuous::Polyline(points) => {
                points.windows(2).map(|w| distance_to_segment(&p, &w[0], &w[1])).fold(f64::INFINITY, f64::min)
            }
        }
    }
}

fn distance_helix(s: &PaperPath, p: &Vector3<f64>) -> f64 {
    let (r, d0) = (f64::from(s.helix_radius_m), f64::from(s.line_length_m));
    let c = f64::from(s.helix_pitch_m) / std::f64::consts::TAU;
    let phi_end = f64::from(s.helix_turns) * std::f64::consts::TAU;
    let h = |phi: f64| Vector3::new(r - r * phi.cos(), d0 + c * phi, r * phi.sin());
    let dh = |phi: f64| Vector3::new(r * phi.sin(), c, r * phi.cos());
    let ddh = |phi: f64| Vector3::new(r * phi.cos(), 0.0, -r * phi.sin());
    // Start from the point's angle about the helix axis, on the turn nearest in depth.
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

#[cfg(test)]
mod tests {
    use super::*;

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
        let chord = 0.0005f64;
        assert!((truth.distance_continuous(&mid) - chord * chord / (8.0 * rho)).abs() < 2e-9);
        assert!(truth.distance_sampled(&mid) < 1e-9);
    }
}
