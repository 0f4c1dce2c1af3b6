//! Path generators: a straight line, a helix, and the paper's line-then-helix. Each
//! piece is sampled evenly: `n = ⌈length/Δs⌉` segments of `length/n` each, so no
//! segment is longer than `sample_step_m` and there is no short last one (a short last
//! segment made the projection window's speed check depend on a rounding, and gave the
//! curve an uneven knot). Points are in the insertion frame (origin R, axes x_r, y_r,
//! z_r).
//!
//! These run once, when a path is made, never in the control step: they use libm's
//! `sinf`/`cosf`, which are exact to the bit on every target but slow on a
//! single-precision FPU.

use crate::math::HwNorm;
use heapless::Vec;
use nalgebra::Vector3;

use crate::path::{Path, PathError};

/// Appends points from `from` (excluded when `skip_first`) to `to`, evenly, at most
/// `step_m` apart.
///
/// # Errors
/// [`PathError::CapacityExceeded`] when `out` is full.
pub fn line_points<const N: usize>(
    out: &mut Vec<Vector3<f32>, N>,
    from: Vector3<f32>,
    to: Vector3<f32>,
    step_m: f32,
    skip_first: bool,
) -> Result<(), PathError> {
    let delta = to - from;
    let length = delta.hw_norm();
    let count = pieces(length, step_m);
    let first = usize::from(skip_first);
    for k in first..count {
        push(out, from + delta * (k as f32 / count as f32))?;
    }
    push(out, to)
}

/// A helix about an axis through `axis_start` along the unit `axis`, starting at
/// `axis_start − radius·x_ref`, going deeper along `axis` by `pitch_m` per turn:
/// `H(φ) = axis_start + (p/2π)·φ·axis + r·(−cos φ·x_ref + sin φ·(x_ref × axis))`.
/// `x_ref` must be a unit vector perpendicular to `axis`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Helix {
    /// Point of the axis at φ = 0, m.
    pub axis_start: Vector3<f32>,
    /// Unit vector of the axis (direction of advance).
    pub axis: Vector3<f32>,
    /// Unit vector ⟂ axis: the start point is `axis_start − radius·x_ref`.
    pub x_ref: Vector3<f32>,
    /// Radius, m.
    pub radius_m: f32,
    /// Advance along the axis per turn, m.
    pub pitch_m: f32,
    /// Number of turns.
    pub turns: f32,
}

impl Helix {
    /// Point at angle `phi` (rad).
    #[must_use]
    pub fn point(&self, phi: f32) -> Vector3<f32> {
        let z_ref = self.x_ref.cross(&self.axis);
        let c = self.pitch_m / (2.0 * core::f32::consts::PI);
        self.axis_start
            + self.axis * (c * phi)
            + (self.x_ref * -libm::cosf(phi) + z_ref * libm::sinf(phi)) * self.radius_m
    }

    /// Arc length per radian, m/rad: `√(r² + (p/2π)²)`.
    #[must_use]
    pub fn speed_m_per_rad(&self) -> f32 {
        let c = self.pitch_m / (2.0 * core::f32::consts::PI);
        crate::math::sqrtf(self.radius_m * self.radius_m + c * c)
    }

    /// Total arc length, m.
    #[must_use]
    pub fn length_m(&self) -> f32 {
        self.speed_m_per_rad() * self.turns * 2.0 * core::f32::consts::PI
    }

    /// Appends the helix points evenly in arc length, at most `step_m` apart.
    ///
    /// # Errors
    /// [`PathError::CapacityExceeded`] when `out` is full.
    pub fn append_points<const N: usize>(
        &self,
        out: &mut Vec<Vector3<f32>, N>,
        step_m: f32,
        skip_first: bool,
    ) -> Result<(), PathError> {
        let phi_end = self.turns * 2.0 * core::f32::consts::PI;
        let count = pieces(self.length_m(), step_m);
        for k in usize::from(skip_first)..count {
            push(out, self.point(phi_end * (k as f32 / count as f32)))?;
        }
        push(out, self.point(phi_end))
    }
}

/// The paper's path (Section 3.2, and issue 2's default scenario), in the insertion
/// frame: a straight line from R along `y_r`, then a helix whose axis is parallel to
/// `y_r` through `radius·x_r`, starting at the line's end.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperPath {
    /// Length of the straight part, m.
    pub line_length_m: f32,
    /// Helix radius, m.
    pub helix_radius_m: f32,
    /// Helix pitch (advance per turn along y_r), m.
    pub helix_pitch_m: f32,
    /// Helix turns.
    pub helix_turns: f32,
    /// Arc length between samples, m.
    pub sample_step_m: f32,
}

impl Default for PaperPath {
    /// 15 mm line, helix of radius 5 mm, pitch 2 mm, 3 turns, sampled every 0.5 mm.
    fn default() -> Self {
        Self {
            line_length_m: 0.015,
            helix_radius_m: 0.005,
            helix_pitch_m: 0.002,
            helix_turns: 3.0,
            sample_step_m: 0.0005,
        }
    }
}

impl PaperPath {
    /// The helix part.
    #[must_use]
    pub fn helix(&self) -> Helix {
        Helix {
            axis_start: Vector3::new(self.helix_radius_m, self.line_length_m, 0.0),
            axis: Vector3::y(),
            x_ref: Vector3::x(),
            radius_m: self.helix_radius_m,
            pitch_m: self.helix_pitch_m,
            turns: self.helix_turns,
        }
    }

    /// Samples the path into a validated [`Path`].
    ///
    /// # Errors
    /// [`PathError`] when a parameter makes a degenerate path or `N` is too small.
    pub fn build<const N: usize>(&self) -> Result<Path<N>, PathError> {
        let mut points: Vec<Vector3<f32>, N> = Vec::new();
        // An empty part adds no point (two equal points would be a zero segment).
        if self.line_length_m > 0.0 {
            let line_end = Vector3::new(0.0, self.line_length_m, 0.0);
            line_points(&mut points, Vector3::zeros(), line_end, self.sample_step_m, false)?;
        } else {
            push(&mut points, Vector3::zeros())?;
        }
        if self.helix().length_m() > 0.0 {
            self.helix().append_points(&mut points, self.sample_step_m, true)?;
        }
        Path::from_points(&points)
    }
}

/// Number of whole steps that fit before the end (a remainder shorter than a
/// thousandth of a step is merged into the last segment, never left as a sliver).
fn pieces(length: f32, step: f32) -> usize {
    if !(length > 0.0 && step > 0.0) {
        return 1;
    }
    // A length within 1e-3 of a step above a whole number of steps is that number:
    // its rounding, not a piece.
    let n = libm::ceilf(length / step - 1e-3);
    if n.is_finite() && n >= 1.0 { n as usize } else { 1 }
}

fn push<const N: usize>(out: &mut Vec<Vector3<f32>, N>, p: Vector3<f32>) -> Result<(), PathError> {
    out.push(p).map_err(|_| PathError::CapacityExceeded { len: N.saturating_add(1), capacity: N })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An empty part adds no point: no line (the helix starts at R), or no helix.
    #[test]
    fn an_empty_line_or_helix_builds() {
        let no_line = PaperPath { line_length_m: 0.0, ..PaperPath::default() }.build::<512>().unwrap();
        assert_eq!(no_line.start(), Vector3::zeros());
        assert_eq!(no_line.len(), 1 + 189);
        let no_helix = PaperPath { helix_turns: 0.0, ..PaperPath::default() }.build::<512>().unwrap();
        assert_eq!(no_helix.len(), 31);
        assert!((no_helix.end() - Vector3::new(0.0, 0.015, 0.0)).norm() < 1e-7);
    }

    #[test]
    fn paper_path_shape() {
        let spec = PaperPath::default();
        let path = spec.build::<512>().unwrap();
        // 30 line segments + 189 helix segments (⌈94.4 mm / 0.5 mm⌉, all 0.4995 mm).
        assert_eq!(path.len(), 31 + 189);
        // Chords are shorter than the arc by l³κ²/24 each (κ ≈ 199 /m on the helix).
        let chord_loss = 189.0 * 0.0005f32.powi(3) * 199.2f32.powi(2) / 24.0;
        let expected = 0.015 + spec.helix().length_m() - chord_loss;
        assert!((path.length_m() - expected).abs() < 2e-6, "{} vs {expected}", path.length_m());
        assert_eq!(path.start(), Vector3::zeros());
        // Ends 3 turns deeper: at depth D + 3·pitch, back at angle 0 (x = 0).
        assert!((path.end() - Vector3::new(0.0, 0.021, 0.0)).norm() < 1e-6, "{}", path.end());
        let pts: std::vec::Vec<_> = path.points().collect();
        assert!((pts[30] - Vector3::new(0.0, 0.015, 0.0)).norm() < 1e-7, "line end = helix start");
        for w in pts.windows(2) {
            let l = (w[1] - w[0]).norm();
            assert!(l > 1e-4 && l <= 0.0005 + 1e-6, "{l}");
        }
        // The helix stays at its radius from the axis.
        for p in &pts[31..] {
            let r = ((p.x - 0.005).powi(2) + p.z * p.z).sqrt();
            assert!((r - 0.005).abs() < 1e-7);
        }
    }

    /// Even sampling: within each piece every segment has the same length, at most the
    /// step, whatever the step (0.4995 mm used to leave a 0.05 µm last segment).
    #[test]
    fn sampling_is_even_within_each_piece() {
        for step in [0.0005_f32, 0.0004995, 0.0007, 0.00031] {
            let spec = PaperPath { sample_step_m: step, ..PaperPath::default() };
            let pts: std::vec::Vec<_> = spec.build::<1024>().unwrap().points().collect();
            let lines = pieces(spec.line_length_m, step);
            let lengths: std::vec::Vec<f32> = pts.windows(2).map(|w| (w[1] - w[0]).norm()).collect();
            for piece in [&lengths[..lines], &lengths[lines..]] {
                let (lo, hi) = piece.iter().fold((f32::INFINITY, 0.0_f32), |(lo, hi), &l| (lo.min(l), hi.max(l)));
                assert!(hi <= step * (1.0 + 1e-5) && lo >= hi * (1.0 - 1e-3), "step {step}: {lo} .. {hi}");
            }
        }
    }

    /// Helix curvature: κ = r / (r² + c²) (1/r for a flat circle).
    #[test]
    fn helix_curvature() {
        let spec = PaperPath::default();
        let path = spec.build::<512>().unwrap();
        let c = spec.helix_pitch_m / (2.0 * core::f32::consts::PI);
        let kappa = spec.helix_radius_m / (spec.helix_radius_m.powi(2) + c * c);
        let turn = 0.0005 * kappa; // angle turned per vertex
        for k in [60usize, 120, 200] {
            let got = path.curvature(k).norm();
            assert!((got - kappa * (0.5 * turn).cos()).abs() < 1e-3 * kappa, "{got} vs {kappa}");
        }
        // On the straight part, zero.
        assert!(path.curvature(10).norm() < 1e-3);
        let flat = PaperPath { helix_pitch_m: 1e-9, ..spec }.build::<512>().unwrap();
        assert!((flat.curvature(100).norm() * 0.005 - (0.05f32).cos()).abs() < 1e-4);
    }

    #[test]
    fn generator_reports_capacity() {
        assert!(matches!(PaperPath::default().build::<64>(), Err(PathError::CapacityExceeded { capacity: 64, .. })));
        let bad = PaperPath { sample_step_m: 0.0, ..PaperPath::default() };
        assert!(bad.build::<512>().is_ok(), "a zero step degrades to one segment per piece, still valid");
    }
}
