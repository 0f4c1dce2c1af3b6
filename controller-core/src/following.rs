//! The path-following law (Section 2.3, Algorithm 2): the tip velocity that advances
//! along the path at the tissue speed while it shrinks the distance to the path.
//!
//! `v_t = α K_s + β d` (eq. 31) with `α = √(v² − (β‖d‖)²)` (eq. 36 corrected, erratum
//! 14), and `α = 0` when `(β‖d‖)² > v²`. With `d ⟂ K_s` the tip moves at exactly the
//! tissue speed; β < 0 (1/s) shrinks `d` (erratum 10).

use crate::math::HwNorm;
use nalgebra::Vector3;

use crate::path::{Path, Projection};

/// Output of Algorithm 2.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TipCommand {
    /// The along-path speed α, m/s.
    pub alpha_m_s: f32,
    /// Tip velocity in the path's frame (insertion frame), m/s.
    pub tip_velocity: Vector3<f32>,
}

/// Algorithm 2 at a projection: `beta` in 1/s (negative), `v_tissue` in m/s.
#[must_use]
pub fn tip_command(proj: &Projection, beta: f32, v_tissue_m_s: f32) -> TipCommand {
    let bd = beta * proj.offset.hw_norm();
    let v2 = v_tissue_m_s * v_tissue_m_s;
    let alpha = if bd * bd > v2 { 0.0 } else { crate::math::sqrtf(v2 - bd * bd) };
    TipCommand { alpha_m_s: alpha, tip_velocity: proj.tangent * alpha + proj.offset * beta }
}

/// The exact discrete counterpart of Algorithm 2 (the precise method): how far the tip
/// should move in one period (insertion frame, m) — along the polyline by `α·Ts`,
/// through its vertices, plus `β·Ts·d`, which shrinks the offset by `1 + β·Ts` per
/// period (dead-beat at `β·Ts = −1`). Following the polyline removes the overshoot
/// that holding `α K_s` for a whole period leaves at every vertex; returning a small
/// displacement rather than a target point keeps it free of the round-off of the
/// path's coordinates.
#[must_use]
pub fn tip_increment<const N: usize>(
    path: &Path<N>,
    proj: &Projection,
    cmd: &TipCommand,
    beta: f32,
    period_s: f32,
) -> Vector3<f32> {
    path.displacement_along(proj, cmd.alpha_m_s * period_s) + proj.offset * (beta * period_s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight() -> Path<8> {
        Path::from_points(&[Vector3::zeros(), Vector3::new(0.0, 0.01, 0.0), Vector3::new(0.0, 0.02, 0.0)]).unwrap()
    }

    /// Erratum 14: with the corrected α the tip moves at exactly v_tissue; the printed
    /// `√((β‖d‖)² + v²)` is faster (up to √2 at the switching point).
    #[test]
    fn erratum_14_tissue_speed() {
        let path = straight();
        let (beta, v) = (-10.0_f32, 1e-3_f32);
        for lateral in [0.0_f32, 2e-5, 7e-5, 9.9e-5] {
            let proj = path.project_global(&Vector3::new(lateral, 0.005, 0.0));
            let cmd = tip_command(&proj, beta, v);
            assert!((cmd.tip_velocity.norm() - v).abs() < 1e-9, "{}", cmd.tip_velocity.norm());
            let printed_alpha = ((beta * lateral).powi(2) + v * v).sqrt();
            let printed = (proj.tangent * printed_alpha + proj.offset * beta).norm();
            if lateral > 0.0 {
                assert!(printed > v * 1.0001);
            }
        }
        // Beyond β‖d‖ = v: no advance, straight back to the path.
        let proj = path.project_global(&Vector3::new(2e-4, 0.005, 0.0));
        let cmd = tip_command(&proj, beta, v);
        assert_eq!(cmd.alpha_m_s, 0.0);
        assert!(cmd.tip_velocity.y == 0.0 && cmd.tip_velocity.x < 0.0);
        // α is continuous where Algorithm 2 switches.
        let edge = path.project_global(&Vector3::new(1e-4, 0.005, 0.0));
        assert!(tip_command(&edge, beta, v).alpha_m_s < 1e-6);
    }

    #[test]
    fn increment_follows_the_polyline_through_a_vertex() {
        let path =
            Path::<8>::from_points(&[Vector3::zeros(), Vector3::new(0.0, 0.01, 0.0), Vector3::new(0.01, 0.01, 0.0)])
                .unwrap();
        let proj = path.project_global(&Vector3::new(0.0, 0.0095, 0.0));
        let cmd = tip_command(&proj, -10.0, 0.01);
        let step = tip_increment(&path, &proj, &cmd, -10.0, 0.1);
        assert!((step - Vector3::new(0.0005, 0.0005, 0.0)).norm() < 1e-7, "{step}");
        // Clamped at the end of the path.
        let proj = path.project_global(&Vector3::new(0.0095, 0.01, 0.0));
        let step = tip_increment(&path, &proj, &cmd, -10.0, 0.1);
        assert!((step - Vector3::new(0.0005, 0.0, 0.0)).norm() < 1e-7, "{step}");
    }

    /// Erratum 10: the sampled loop `d ← (1 + β·Ts)·d` (tip moved by `v_t·Ts`) is stable
    /// only for −2/Ts < β < 0: at Ts = 0.1 s, β = −21 diverges, −19 converges, −10 is
    /// dead-beat.
    #[test]
    fn erratum_10_beta_stability() {
        let path = Path::<8>::from_points(&[Vector3::zeros(), Vector3::new(0.0, 0.5, 0.0)]).unwrap();
        let lateral_after = |beta: f32| {
            let mut tip = Vector3::new(1e-5_f32, 0.01, 0.0);
            for _ in 0..50 {
                let cmd = tip_command(&path.project_global(&tip), beta, 1e-3);
                tip += cmd.tip_velocity * 0.1;
            }
            tip.x.abs()
        };
        assert!(lateral_after(-21.0) > 1e-4, "diverges: {}", lateral_after(-21.0));
        assert!(lateral_after(-19.0) < 1e-7, "converges: {}", lateral_after(-19.0));
        assert!(lateral_after(-10.0) < 1e-11, "dead-beat: {}", lateral_after(-10.0));
    }
}
