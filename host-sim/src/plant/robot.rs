//! The emulated robot: an end-effector pose in f64 that moves by the commanded body
//! twist.
//!
//! The ideal robot ([`RobotModel::IDEAL`], the paper's plant) does exactly what it is
//! told: it holds the twist for one period, `X ← X · exp(Ts·[v; ω])`, and every error the
//! metrics see comes from the controller. A real robot does not, and [`RobotModel`] says
//! how: the command takes effect after a latency, the executed twist follows it through
//! a first-order lag, its change is limited by acceleration limits and its size by speed
//! limits (linear and angular separately, each as a norm). A non-ideal robot is
//! integrated in sub-steps of at most [`SUBSTEP_S`], each an exact exponential of the
//! twist executed during it.

use std::collections::VecDeque;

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

    /// The tool tip, world frame, m: E plus `tool_length_m` along the tool axis.
    #[must_use]
    pub fn tip_world(&self, tool_length_m: f64) -> Vector3<f64> {
        self.position_world_m + self.tool_axis_world() * tool_length_m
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

/// Longest integration sub-step of a non-ideal robot, s.
pub const SUBSTEP_S: f64 = 1e-3;

/// How the robot executes a commanded twist. SI units; `None` is no limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotModel {
    /// From the command to its taking effect, s.
    pub command_latency_s: f64,
    /// Time constant of the first-order lag from command to executed twist, s (0: none).
    pub lag_time_constant_s: f64,
    /// Largest ‖v‖ executed, m/s.
    pub max_linear_speed_m_s: Option<f64>,
    /// Largest ‖ω‖ executed, rad/s.
    pub max_angular_speed_rad_s: Option<f64>,
    /// Largest ‖dv/dt‖, m/s².
    pub max_linear_accel_m_s2: Option<f64>,
    /// Largest ‖dω/dt‖, rad/s².
    pub max_angular_accel_rad_s2: Option<f64>,
}

impl RobotModel {
    /// The paper's robot: executes every twist exactly and at once.
    pub const IDEAL: Self = Self {
        command_latency_s: 0.0,
        lag_time_constant_s: 0.0,
        max_linear_speed_m_s: None,
        max_angular_speed_rad_s: None,
        max_linear_accel_m_s2: None,
        max_angular_accel_rad_s2: None,
    };

    /// Whether this is [`RobotModel::IDEAL`].
    #[must_use]
    pub fn is_ideal(&self) -> bool {
        *self == Self::IDEAL
    }

    /// Checks every field; the error names it.
    ///
    /// # Errors
    /// `(field, what is wrong)`.
    pub fn validate(&self) -> Result<(), (&'static str, &'static str)> {
        for (name, v) in
            [("command_latency_s", self.command_latency_s), ("lag_time_constant_s", self.lag_time_constant_s)]
        {
            if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                return Err((name, "must be a number of seconds in [0, 10]"));
            }
        }
        for (name, v) in [
            ("max_linear_speed_m_s", self.max_linear_speed_m_s),
            ("max_angular_speed_rad_s", self.max_angular_speed_rad_s),
            ("max_linear_accel_m_s2", self.max_linear_accel_m_s2),
            ("max_angular_accel_rad_s2", self.max_angular_accel_rad_s2),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                return Err((name, "must be a finite number > 0 (leave it out for no limit)"));
            }
        }
        Ok(())
    }
}

/// The emulated robot.
#[derive(Debug, Clone)]
pub struct Robot {
    pose: RobotPose,
    model: RobotModel,
    /// Simulated time, s.
    t_s: f64,
    /// Commands not yet in effect: (time they take effect, v, ω), in order.
    pending: VecDeque<(f64, Vector3<f64>, Vector3<f64>)>,
    /// The command in effect.
    command: (Vector3<f64>, Vector3<f64>),
    /// The twist executed (non-ideal robot).
    executed: (Vector3<f64>, Vector3<f64>),
    /// Exact f32 twist last commanded (ideal robot).
    exact: Twist,
}

impl Robot {
    /// The ideal robot at `pose`.
    #[must_use]
    pub fn new(pose: RobotPose) -> Self {
        Self::with_model(pose, RobotModel::IDEAL)
    }

    /// A robot at `pose` executing commands as `model` says, at rest.
    #[must_use]
    pub fn with_model(pose: RobotPose, model: RobotModel) -> Self {
        let zero = (Vector3::zeros(), Vector3::zeros());
        Self { pose, model, t_s: 0.0, pending: VecDeque::new(), command: zero, executed: zero, exact: Twist::ZERO }
    }

    /// The true pose.
    #[must_use]
    pub fn pose(&self) -> &RobotPose {
        &self.pose
    }

    /// The twist being executed now (E frame): v in m/s, ω in rad/s.
    #[must_use]
    pub fn executed_twist(&self) -> (Vector3<f64>, Vector3<f64>) {
        if self.model.is_ideal() { (self.exact.v_ee.cast(), self.exact.w_ee.cast()) } else { self.executed }
    }

    /// Commands `twist` (E frame) now; it takes effect after the command latency.
    pub fn command(&mut self, twist: &Twist) {
        if self.model.is_ideal() {
            self.exact = *twist;
        } else {
            let at = self.t_s + self.model.command_latency_s;
            self.pending.push_back((at, twist.v_ee.cast(), twist.w_ee.cast()));
        }
    }

    /// Moves on by `dt_s`.
    pub fn advance(&mut self, dt_s: f64) {
        if self.model.is_ideal() {
            let twist = self.exact;
            self.apply(&twist, dt_s);
            self.t_s += dt_s;
            return;
        }
        let end = self.t_s + dt_s;
        while self.t_s < end - 1e-12 {
            while let Some(&(at, v, w)) = self.pending.front()
                && at <= self.t_s + 1e-12
            {
                self.command = (v, w);
                self.pending.pop_front();
            }
            let mut h = (end - self.t_s).min(SUBSTEP_S);
            if let Some(&(at, _, _)) = self.pending.front()
                && at < self.t_s + h
            {
                h = at - self.t_s;
            }
            self.executed = self.dynamics(h);
            let (v, w) = self.executed;
            self.apply_f64(&v, &w, h);
            self.t_s += h;
        }
        self.t_s = end;
    }

    /// The twist executed over the next `h` seconds: lag, then acceleration, then speed
    /// limits.
    fn dynamics(&self, h: f64) -> (Vector3<f64>, Vector3<f64>) {
        let m = &self.model;
        let blend = if m.lag_time_constant_s > 0.0 { 1.0 - (-h / m.lag_time_constant_s).exp() } else { 1.0 };
        let limit = |from: Vector3<f64>, to: Vector3<f64>, accel: Option<f64>, speed: Option<f64>| {
            let mut next = from + (to - from) * blend;
            if let Some(a) = accel {
                let d = next - from;
                if d.norm() > a * h {
                    next = from + d * (a * h / d.norm());
                }
            }
            if let Some(s) = speed
                && next.norm() > s
            {
                next *= s / next.norm();
            }
            next
        };
        (
            limit(self.executed.0, self.command.0, m.max_linear_accel_m_s2, m.max_linear_speed_m_s),
            limit(self.executed.1, self.command.1, m.max_angular_accel_rad_s2, m.max_angular_speed_rad_s),
        )
    }

    /// Holds `twist` (E frame, f32 as commanded) for `dt_s`.
    pub fn apply(&mut self, twist: &Twist, dt_s: f64) {
        let v = twist.v_ee.cast::<f64>();
        let w = twist.w_ee.cast::<f64>();
        self.apply_f64(&v, &w, dt_s);
    }

    fn apply_f64(&mut self, v: &Vector3<f64>, w: &Vector3<f64>, dt_s: f64) {
        let (dq, dp) = se3_exp(v, w, dt_s);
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

    fn start() -> RobotPose {
        RobotPose { position_world_m: Vector3::new(0.4, 0.1, 0.3), orientation_world: UnitQuaternion::identity() }
    }

    #[test]
    fn the_ideal_robot_moves_at_once_and_exactly() {
        let twist = Twist { v_ee: Vector3::new(0.01, 0.0, 0.0), w_ee: Vector3::new(0.0, 0.0, 0.1) };
        let mut a = Robot::new(start());
        a.command(&twist);
        a.advance(0.1);
        let mut b = Robot::new(start());
        b.apply(&twist, 0.1);
        assert_eq!(a.pose(), b.pose());
    }

    #[test]
    fn latency_lag_and_limits() {
        let v = |x| Twist { v_ee: Vector3::new(x, 0.0, 0.0), w_ee: Vector3::zeros() };
        let x = |r: &Robot| r.pose().position_world_m.x - 0.4;
        // 20 ms latency: nothing moves for 20 ms, then 10 mm/s.
        let mut r = Robot::with_model(start(), RobotModel { command_latency_s: 0.02, ..RobotModel::IDEAL });
        r.command(&v(0.01));
        r.advance(0.02);
        assert_eq!(x(&r), 0.0);
        r.advance(0.1);
        assert!((x(&r) - 0.001).abs() < 1e-9);
        // A 50 ms lag: after one time constant the speed is 1 − 1/e of the command.
        let mut r = Robot::with_model(start(), RobotModel { lag_time_constant_s: 0.05, ..RobotModel::IDEAL });
        r.command(&v(0.01));
        r.advance(0.05);
        assert!((r.executed_twist().0.x - 0.01 * (1.0 - (-1.0f64).exp())).abs() < 1e-9);
        // Speed and acceleration limits.
        let model =
            RobotModel { max_linear_speed_m_s: Some(0.005), max_linear_accel_m_s2: Some(0.1), ..RobotModel::IDEAL };
        let mut r = Robot::with_model(start(), model);
        r.command(&v(0.01));
        r.advance(0.01);
        assert!((r.executed_twist().0.x - 0.001).abs() < 1e-9, "0.1 m/s² for 10 ms");
        r.advance(0.5);
        assert!((r.executed_twist().0.x - 0.005).abs() < 1e-9, "capped at 5 mm/s");
        assert!(model.validate().is_ok());
        assert_eq!(
            RobotModel { max_linear_speed_m_s: Some(-1.0), ..RobotModel::IDEAL }.validate().unwrap_err().0,
            "max_linear_speed_m_s"
        );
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
