//! The emulated robot: an end-effector pose in f64 that moves by exactly the commanded
//! body twist, held for one period: `X ← X · exp(Ts·[v; ω])`.
//!
//! This is the ideal plant of the paper's simulation (no latency, no limits): every
//! error the metrics see comes from the controller, not from the integration.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use controller_core::{Pose, PoseError, Twist};

/// End-effector pose in the world frame, f64.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotPose {
    /// Position of E, world, m.
    pub position_world_m: Vector3<f64>,
    /// Orientation world ← E.
    pub orientation_world: UnitQuaternion<f64>,
}

impl RobotPose {
    /// Tool axis (+y of E) in the world frame.
    #[must_use]
    pub fn tool_axis_world(&self) -> Vector3<f64> {
        self.orientation_world * Vector3::y()
    }

    /// Rotation matrix world ← E.
    #[must_use]
    pub fn rotation(&self) -> Matrix3<f64> {
        self.orientation_world.to_rotation_matrix().into_inner()
    }

    /// The pose as the controller receives it: rounded to f32 and validated, exactly as
    /// it would arrive from a tracker over a link.
    ///
    /// # Errors
    /// Never for a pose this robot produced; kept typed for honesty.
    pub fn measured(&self) -> Result<Pose, PoseError> {
        let (p, q) = self.measured_raw();
        Pose::from_raw(p, q)
    }

    /// The pose rounded to f32, as it goes on the wire: position (world, m) and the
    /// quaternion `[w, x, y, z]`.
    #[must_use]
    pub fn measured_raw(&self) -> ([f32; 3], [f32; 4]) {
        let p = self.position_world_m;
        let q = self.orientation_world.quaternion();
        ([p.x as f32, p.y as f32, p.z as f32], [q.w as f32, q.i as f32, q.j as f32, q.k as f32])
    }
}

/// The SE(3) exponential of a body twist held for `dt_s`: the rotation and the
/// translation (in the body frame at the start) it produces.
#[must_use]
pub fn se3_exp(
    v_body_m_s: &Vector3<f64>,
    w_body_rad_s: &Vector3<f64>,
    dt_s: f64,
) -> (UnitQuaternion<f64>, Vector3<f64>) {
    let phi = w_body_rad_s * dt_s;
    let theta = phi.norm();
    // V = I + a [φ]× + b [φ]×², a = (1 − cos θ)/θ², b = (θ − sin θ)/θ³.
    let (a, b) = if theta < 1e-4 {
        let t2 = theta * theta;
        (0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0)
    } else {
        let half = (0.5 * theta).sin();
        (2.0 * half * half / (theta * theta), (theta - theta.sin()) / (theta * theta * theta))
    };
    let p = v_body_m_s * dt_s;
    let phi_x_p = phi.cross(&p);
    let translation = p + phi_x_p * a + phi.cross(&phi_x_p) * b;
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::new(phi));
    (rotation, translation)
}

/// The ideal robot.
#[derive(Debug, Clone)]
pub struct Robot {
    pose: RobotPose,
}

impl Robot {
    /// A robot at `pose`.
    #[must_use]
    pub fn new(pose: RobotPose) -> Self {
        Self { pose }
    }

    /// The true pose.
    #[must_use]
    pub fn pose(&self) -> &RobotPose {
        &self.pose
    }

    /// Holds `twist` (E frame, f32 as commanded) for `dt_s`.
    pub fn apply(&mut self, twist: &Twist, dt_s: f64) {
        let v = twist.v_ee.cast::<f64>();
        let w = twist.w_ee.cast::<f64>();
        let (dq, dp) = se3_exp(&v, &w, dt_s);
        self.pose.position_world_m += self.pose.orientation_world * dp;
        let q = self.pose.orientation_world * dq;
        self.pose.orientation_world = UnitQuaternion::new_normalize(q.into_inner());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exponential equals the limit of many tiny steps of the same body twist.
    #[test]
    fn exp_matches_fine_integration() {
        let v = Vector3::new(0.01, -0.02, 0.005);
        let w = Vector3::new(0.3, -0.1, 0.2);
        let start =
            RobotPose { position_world_m: Vector3::new(0.4, 0.1, 0.3), orientation_world: UnitQuaternion::identity() };
        let mut one = Robot::new(start);
        one.apply(&Twist { v_ee: v.cast(), w_ee: w.cast() }, 0.5);
        let mut fine = start;
        let n = 200_000;
        let dt = 0.5 / f64::from(n);
        let (vf, wf) = (v.cast::<f32>().cast::<f64>(), w.cast::<f32>().cast::<f64>());
        for _ in 0..n {
            fine.position_world_m += fine.orientation_world * (vf * dt);
            fine.orientation_world *= UnitQuaternion::from_scaled_axis(wf * dt);
        }
        assert!((one.pose().position_world_m - fine.position_world_m).norm() < 1e-8);
        assert!(one.pose().orientation_world.angle_to(&fine.orientation_world) < 1e-9);
    }

    #[test]
    fn small_angle_series_is_continuous() {
        let v = Vector3::new(0.01, 0.02, -0.03);
        for theta in [0.99e-4, 1.01e-4] {
            let w = Vector3::new(theta, 0.0, 0.0);
            let (_, p) = se3_exp(&v, &w, 1.0);
            let exact = {
                let a = (1.0 - theta.cos()) / (theta * theta);
                let b = (theta - theta.sin()) / theta.powi(3);
                let px = w.cross(&v);
                v + px * a + w.cross(&px) * b
            };
            assert!((p - exact).norm() < 1e-12);
        }
    }
}
