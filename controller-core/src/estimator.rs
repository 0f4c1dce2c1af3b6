//! The pose estimator: what the controller believes the end-effector pose is, when the
//! tracker is noisy, late, drops samples or now and then reports a wild one.
//!
//! Why it exists. The precise method is dead-beat: each period it commands the exact
//! increment from the pose it is given to the pose it wants. Given the raw measurement,
//! every bit of tracker noise becomes commanded motion, and the tool pivots about a
//! point that jitters with the tracker (0.045 mm RMS of position noise gives about that
//! much RCM error). But the controller knows something the tracker does not: the twist
//! it commanded. So it *predicts* the pose from the last estimate and the twist held
//! since (exact SE(3) exponential), and *corrects* the prediction by a small fraction
//! `gain` of the measurement's innovation. This is a fixed-gain predictor–corrector (the
//! steady state of a Kalman filter with an exact motion model): white measurement noise
//! of variance σ² leaves an estimate error of variance `gain/(2 − gain)·σ²`, and a robot
//! that does not do exactly what it was told is pulled back with time constant
//! `Ts/gain`.
//!
//! Latency. A measurement carries its age (µs from acquisition to the control step). It
//! is compared with the estimate *at its acquisition time*, rebuilt from the last
//! [`HISTORY`] periods' estimates and twists, so a 15 ms old pose does not look like a
//! 15 ms lag of the robot. A measurement older than the history is not used.
//!
//! Dropouts and outliers. A measurement acquired no later than the last one used is not
//! new (a tracker repeats its last frame when it has none): the step predicts only. An
//! innovation beyond `gate_position_m` or `gate_rotation_rad` is refused as an outlier.
//! Without an accepted measurement for `max_prediction_s` the step fails with
//! [`crate::StepError::TrackingLost`]: dead reckoning is never trusted for long.
//!
//! Everything is f32 through `libm`, positions relative to R, so host and target compute
//! the same bits.

use heapless::Deque;
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::geometry::{Twist, skew};

/// Periods of estimates and twists kept to place a late measurement in time, and to
/// know the commands the robot is still executing through its latency.
pub const HISTORY: usize = 16;

/// A rotation innovation below this (rad) is the rounding of an f32 quaternion (four
/// components, each within 2⁻²⁴, turn it by up to ~4·2⁻²⁴ rad), doubled.
pub const ROTATION_ROUNDING_RAD: f32 = 8.0 / 16_777_216.0;

/// Estimator settings. All SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatorConfig {
    /// Fraction of each accepted measurement's innovation taken into the estimate, in
    /// (0, 1]. 1 follows the tracker; 0.02 averages about 100 measurements.
    pub gain: f32,
    /// A position innovation longer than this is an outlier, m.
    pub gate_position_m: f32,
    /// A rotation innovation larger than this is an outlier, rad.
    pub gate_rotation_rad: f32,
    /// Longest time without an accepted measurement before the step fails, s.
    pub max_prediction_s: f32,
    /// The robot's command latency: a twist takes effect this long after it is
    /// commanded, s (0: at once). The prediction uses it.
    pub robot_latency_s: f32,
    /// The time constant of the robot's first-order lag from the command (after the
    /// latency) to the executed twist, s (0: none). The prediction uses it.
    pub robot_lag_s: f32,
}

impl EstimatorConfig {
    /// Settings for an optical tracker of the Polaris class at a 0.1 s period: averages
    /// about 100 measurements, refuses jumps over 1 mm or 10 mrad, gives up after 1 s
    /// without one.
    pub const OPTICAL_TRACKER: Self = Self {
        gain: 0.02,
        gate_position_m: 1e-3,
        gate_rotation_rad: 1e-2,
        max_prediction_s: 1.0,
        robot_latency_s: 0.0,
        robot_lag_s: 0.0,
    };
}

/// What the estimator did with this step's measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MeasurementUse {
    /// No estimator: the measurement is the pose.
    Direct,
    /// The first measurement: the estimate starts from it.
    Initialised,
    /// Taken into the estimate with the configured gain.
    Accepted,
    /// Its innovation was beyond a gate: not used.
    Outlier,
    /// Acquired no later than the last one used: not used.
    NotNew,
    /// Older than the history: not used.
    TooOld,
}

/// The pose used by a control step: E relative to R (world frame) and the orientation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseRelative {
    /// E − R, world frame, m.
    pub e_rel_world_m: Vector3<f32>,
    /// world ← E.
    pub orientation_world: UnitQuaternion<f32>,
}

/// The estimate of one step, before it is committed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The pose the step works from.
    pub pose: PoseRelative,
    /// What happened to the measurement.
    pub used: MeasurementUse,
    /// Measurement minus estimate at the measurement's time: position, m (world frame).
    /// Zero when the measurement was not compared.
    pub innovation_m: Vector3<f32>,
    /// Acquisition time of the measurement, µs (control clock).
    measured_at_us: u64,
    /// The twist the robot executes at the step's time, by the robot model (E frame).
    executed_ee: Twist,
    /// The pose predicted for when this step's command takes effect: `pose` carried
    /// through the robot's latency by the commands already sent (which alone act then),
    /// so the controller commands from where the robot will be, not from where it is.
    /// Equal to `pose` without latency.
    pub lead_pose: PoseRelative,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Knot {
    t_us: u64,
    pose: PoseRelative,
    /// The twist commanded from `t_us` on (E frame).
    twist_ee: Twist,
    /// The twist the robot executes at `t_us`, by the robot model (E frame).
    executed_ee: Twist,
}

/// The robot model of the prediction, in the controller's time unit.
#[derive(Debug, Clone, Copy)]
struct RobotModel {
    latency_us: u64,
    lag_s: f32,
}

impl EstimatorConfig {
    /// [`EstimatorConfig::robot_latency_s`] in whole µs (0 if negative).
    #[must_use]
    pub fn latency_us(&self) -> u64 {
        RobotModel::of(self).latency_us
    }
}

impl RobotModel {
    fn of(config: &EstimatorConfig) -> Self {
        // Validated: in [0, 1] s, so the conversion is exact to the µs and cannot wrap.
        let latency_us = libm::roundf(crate::math::max(config.robot_latency_s, 0.0) * 1e6) as u64;
        Self { latency_us, lag_s: crate::math::max(config.robot_lag_s, 0.0) }
    }
}

/// The predictor–corrector. See the module docs.
#[derive(Debug, Clone)]
pub struct PoseEstimator {
    history: Deque<Knot, HISTORY>,
    /// The command before the oldest knot (what the robot may still execute through
    /// its latency after the history has moved on); zero after a reset.
    before_history_ee: Twist,
    last_measured_at_us: u64,
    last_accepted_us: u64,
}

impl Default for PoseEstimator {
    fn default() -> Self {
        Self::new()
    }
}

impl PoseEstimator {
    /// An estimator with no estimate yet: the next measurement starts it.
    #[must_use]
    pub const fn new() -> Self {
        Self { history: Deque::new(), before_history_ee: Twist::ZERO, last_measured_at_us: 0, last_accepted_us: 0 }
    }

    /// Forgets the estimate (the robot holds still from then on).
    pub fn reset(&mut self) {
        self.history.clear();
        self.before_history_ee = Twist::ZERO;
    }

    /// The command in effect at the robot at time `t_us`: the one commanded
    /// `latency_us` before.
    fn input_at(&self, model: &RobotModel, t_us: u64) -> Twist {
        let Some(commanded_at) = t_us.checked_sub(model.latency_us) else { return self.before_history_ee };
        self.history.iter().rev().find(|k| k.t_us <= commanded_at).map_or(self.before_history_ee, |k| k.twist_ee)
    }

    /// The pose and executed twist at `to_us` from those of `knot`: the executed twist
    /// follows the delayed command through the first-order lag, piecewise exactly
    /// (`w(t) = u + (w₀ − u)e^(−t/τ)` between the instants the delayed command
    /// changes), and the pose advances by each piece's mean twist (exact SE(3)
    /// exponential). Without latency and lag this is one exponential of the commanded
    /// twist: the prediction of an ideal robot, bit for bit.
    fn propagate(&self, model: &RobotModel, knot: &Knot, to_us: u64) -> (PoseRelative, Twist) {
        let (mut pose, mut w, mut t) = (knot.pose, knot.executed_ee, knot.t_us);
        if model.latency_us == 0 && !(model.lag_s > 0.0) {
            return (advance(&knot.pose, &knot.twist_ee, to_us.saturating_sub(knot.t_us)), knot.twist_ee);
        }
        // At most one piece per knot (the delayed command changes at each knot's time
        // plus the latency) and one more.
        for _ in 0..=HISTORY {
            if t >= to_us {
                break;
            }
            let u = self.input_at(model, t);
            let next_change = self
                .history
                .iter()
                .map(|k| k.t_us.saturating_add(model.latency_us))
                .find(|&c| c > t)
                .unwrap_or(u64::MAX);
            let end = if next_change < to_us { next_change } else { to_us };
            let h_us = end - t;
            let (mean, last) = if model.lag_s > 0.0 {
                let h = h_us as f32 * 1e-6;
                let decay = libm::expf(-h / model.lag_s);
                let kept = model.lag_s / h * (1.0 - decay);
                (lerp(&u, &w, kept), lerp(&u, &w, decay))
            } else {
                (u, u)
            };
            pose = advance(&pose, &mean, h_us);
            w = last;
            t = end;
        }
        (pose, w)
    }

    /// The estimate at control time `t_us` from a measurement `age_us` old. Pure: the
    /// estimator changes only on [`PoseEstimator::commit`]. `t_us` must be after the
    /// last committed step (the controller checks it).
    ///
    /// # Errors
    /// `Err(since_us)`: no measurement accepted for longer than `max_prediction_s`.
    ///
    /// `rounding_m` is the position rounding of the measurement (see
    /// [`crate::controller::rounding_floor_m`]). An innovation within it (and a rotation
    /// within [`ROTATION_ROUNDING_RAD`]) is taken whole: measurement and estimate agree
    /// to their rounding, so the estimate is re-anchored to the measurement. Otherwise
    /// each prediction's own f32 rounding (~1e-8 m, partly systematic) would accumulate
    /// for ~1/gain periods before the gain pulled it back: with exact poses the
    /// estimator cost RCM RMS 7e-4 mm instead of 8e-6 mm. A noisy tracker's innovations
    /// are thousands of times larger, so the gain averages them as before.
    ///
    /// # Errors
    /// `Err(since_us)`: no measurement accepted for longer than `max_prediction_s`.
    pub fn estimate(
        &self,
        config: &EstimatorConfig,
        measured: &PoseRelative,
        t_us: u64,
        age_us: u32,
        rounding_m: f32,
    ) -> Result<Estimate, u64> {
        let measured_at_us = t_us.saturating_sub(u64::from(age_us));
        let model = RobotModel::of(config);
        let Some(last) = self.history.back() else {
            return Ok(Estimate {
                pose: *measured,
                used: MeasurementUse::Initialised,
                innovation_m: Vector3::zeros(),
                measured_at_us,
                executed_ee: self.before_history_ee,
                lead_pose: *measured,
            });
        };
        let (predicted, executed_ee) = self.propagate(&model, last, t_us);
        let mut estimate = Estimate {
            pose: predicted,
            used: MeasurementUse::NotNew,
            innovation_m: Vector3::zeros(),
            measured_at_us,
            executed_ee,
            lead_pose: predicted,
        };
        if measured_at_us > self.last_measured_at_us {
            estimate.used = MeasurementUse::TooOld;
            if let Some(knot) = self.history.iter().rev().find(|k| k.t_us <= measured_at_us) {
                let (then, _) = self.propagate(&model, knot, measured_at_us);
                let dp = measured.e_rel_world_m - then.e_rel_world_m;
                let dq = then.orientation_world.inverse() * measured.orientation_world;
                let dphi = rotation_vector_of(&dq);
                estimate.innovation_m = dp;
                let (gp, gr) = (config.gate_position_m, config.gate_rotation_rad);
                if dp.norm_squared() > gp * gp || dphi.norm_squared() > gr * gr {
                    estimate.used = MeasurementUse::Outlier;
                } else {
                    estimate.used = MeasurementUse::Accepted;
                    let within_rounding = dp.norm_squared() <= rounding_m * rounding_m
                        && dphi.norm_squared() <= ROTATION_ROUNDING_RAD * ROTATION_ROUNDING_RAD;
                    let gain = if within_rounding { 1.0 } else { config.gain };
                    estimate.pose = PoseRelative {
                        e_rel_world_m: predicted.e_rel_world_m + dp * gain,
                        orientation_world: compose(&predicted.orientation_world, &(dphi * gain)),
                    };
                }
            }
        } else {
            estimate.measured_at_us = self.last_measured_at_us;
        }
        if model.latency_us > 0 {
            let now = Knot { t_us, pose: estimate.pose, twist_ee: Twist::ZERO, executed_ee: estimate.executed_ee };
            estimate.lead_pose = self.propagate(&model, &now, t_us.saturating_add(model.latency_us)).0;
        } else {
            estimate.lead_pose = estimate.pose;
        }
        let since_us = t_us.saturating_sub(self.last_accepted_us);
        if estimate.used != MeasurementUse::Accepted && since_us as f32 * 1e-6 > config.max_prediction_s {
            return Err(since_us);
        }
        Ok(estimate)
    }

    /// Records the step: its estimate at `t_us` and the twist commanded from then on.
    pub fn commit(&mut self, estimate: &Estimate, t_us: u64, twist_ee: Twist) {
        if matches!(estimate.used, MeasurementUse::Initialised | MeasurementUse::Accepted) {
            self.last_accepted_us = t_us;
        }
        self.last_measured_at_us = estimate.measured_at_us;
        if self.history.is_full() {
            // Copied from the slot, then popped: a copy of the popped value was a
            // `memmove` (LLVM could not tell the slot from the field), 1.5 KB of flash.
            if let Some(oldest) = self.history.front() {
                self.before_history_ee = oldest.twist_ee;
            }
            let _ = self.history.pop_front();
        }
        // Cannot fail: a slot was just freed if there was none.
        let _ = self.history.push_back(Knot { t_us, pose: estimate.pose, twist_ee, executed_ee: estimate.executed_ee });
    }
}

/// The pose after holding the body twist `twist_ee` for `dt_us` µs: the exact SE(3)
/// exponential, `p += R·V(φ)·v·dt`, `q = q·exp(φ)`, `φ = ω·dt`.
#[must_use]
pub fn advance(pose: &PoseRelative, twist_ee: &Twist, dt_us: u64) -> PoseRelative {
    let dt = dt_us as f32 * 1e-6;
    let phi = twist_ee.w_ee * dt;
    let rho = twist_ee.v_ee * dt;
    let theta2 = phi.norm_squared();
    // (1 − cos θ)/θ² and (θ − sin θ)/θ³. Below 0.1 rad (every step in practice) by
    // their series, exact in f32 (the next term is below 3e-15), which also avoid the
    // cancellation of θ − sin θ; above, `trig`'s f32 sine.
    let (b1, b2) = if theta2 < SERIES_THETA2 {
        let t2 = theta2;
        (
            0.5 - t2 * (1.0 / 24.0 - t2 * (1.0 / 720.0 - t2 / 40_320.0)),
            1.0 / 6.0 - t2 * (1.0 / 120.0 - t2 * (1.0 / 5040.0 - t2 / 362_880.0)),
        )
    } else {
        let theta = crate::math::sqrtf(theta2);
        let half = crate::trig::sin(0.5 * theta);
        (2.0 * half * half / theta2, (theta - crate::trig::sin(theta)) / (theta2 * theta))
    };
    let k = skew(&phi);
    let translation_ee = rho + k * rho * b1 + k * (k * rho) * b2;
    let rot = pose.orientation_world.to_rotation_matrix().into_inner();
    PoseRelative {
        e_rel_world_m: pose.e_rel_world_m + rot * translation_ee,
        orientation_world: compose(&pose.orientation_world, &phi),
    }
}

/// `u + (w − u)·k`, per component.
fn lerp(u: &Twist, w: &Twist, k: f32) -> Twist {
    Twist { v_ee: u.v_ee + (w.v_ee - u.v_ee) * k, w_ee: u.w_ee + (w.w_ee - u.w_ee) * k }
}

/// Below this θ² (θ < 0.1 rad) the exponential and logarithm use their series.
const SERIES_THETA2: f32 = 1e-2;

/// `q · exp(φ)` for a body rotation vector φ, renormalised.
fn compose(q: &UnitQuaternion<f32>, phi: &Vector3<f32>) -> UnitQuaternion<f32> {
    let theta2 = phi.norm_squared();
    // cos(θ/2) and sin(θ/2)/θ; series below 0.1 rad (next term below 1e-15).
    let (c, s) = if theta2 < SERIES_THETA2 {
        let x2 = 0.25 * theta2;
        (
            1.0 - x2 * (0.5 - x2 * (1.0 / 24.0 - x2 / 720.0)),
            0.5 * (1.0 - x2 * (1.0 / 6.0 - x2 * (1.0 / 120.0 - x2 / 5040.0))),
        )
    } else {
        let theta = crate::math::sqrtf(theta2);
        let (sin_half, cos_half) = crate::trig::sin_cos(0.5 * theta);
        (cos_half, sin_half / theta)
    };
    let inc = Quaternion::new(c, phi.x * s, phi.y * s, phi.z * s);
    let r = q.quaternion() * inc;
    let n2 = r.coords.norm_squared();
    // 1/√n² by its series when n² is within 1e-4 of 1 (always, for unit factors): no
    // software square root.
    let e = n2 - 1.0;
    let inv = if e.abs() < 1e-4 { 1.0 - e * (0.5 - e * 0.375) } else { 1.0 / crate::math::sqrtf(n2) };
    UnitQuaternion::new_unchecked(r * inv)
}

/// The rotation vector of a unit quaternion (the shorter way round).
fn rotation_vector_of(q: &UnitQuaternion<f32>) -> Vector3<f32> {
    let q = q.quaternion();
    let (w, v) = if q.w < 0.0 { (-q.w, -q.imag()) } else { (q.w, q.imag()) };
    let s2 = v.norm_squared();
    // θ/s with θ = 2·atan2(s, w), s = ‖v‖: for s < 0.05 (θ < 0.1 rad) by the series of
    // atan in x = s/w, (2/w)(1 − x²/3 + x⁴/5 − x⁶/7), with no square root or atan.
    let ratio = if s2 < 0.25 * SERIES_THETA2 && w > 0.5 {
        let x2 = s2 / (w * w);
        (2.0 / w) * (1.0 - x2 * (1.0 / 3.0 - x2 * (1.0 / 5.0 - x2 / 7.0)))
    } else {
        let s = crate::math::sqrtf(s2);
        if s > 0.0 { 2.0 * libm::atan2f(s, w) / s } else { 2.0 }
    };
    v * ratio
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(x: f32, angle: f32) -> PoseRelative {
        PoseRelative {
            e_rel_world_m: Vector3::new(x, 0.1, -0.2),
            orientation_world: compose(&UnitQuaternion::identity(), &Vector3::new(0.0, 0.0, angle)),
        }
    }

    fn close(a: &PoseRelative, b: &PoseRelative, tol_m: f32, tol_rad: f32) -> bool {
        (a.e_rel_world_m - b.e_rel_world_m).norm() < tol_m
            && rotation_vector_of(&(a.orientation_world.inverse() * b.orientation_world)).norm() < tol_rad
    }

    #[test]
    fn advance_is_the_exponential() {
        // A pure rotation about E's z axis for 1 s at 0.5 rad/s with v = ω × r: E moves
        // on a circle of radius 0.2 m about a point 0.2 m along its x axis.
        let start = pose(0.0, 0.0);
        let twist = Twist { v_ee: Vector3::new(0.0, -0.1, 0.0), w_ee: Vector3::new(0.0, 0.0, 0.5) };
        let end = advance(&start, &twist, 1_000_000);
        let centre = start.e_rel_world_m + Vector3::new(0.2, 0.0, 0.0);
        assert!(((end.e_rel_world_m - centre).norm() - 0.2).abs() < 1e-6);
        let turned = rotation_vector_of(&(start.orientation_world.inverse() * end.orientation_world));
        assert!((turned - Vector3::new(0.0, 0.0, 0.5)).norm() < 1e-6);
        // Ten tenths make one whole.
        let mut stepped = start;
        for _ in 0..10 {
            stepped = advance(&stepped, &twist, 100_000);
        }
        assert!(close(&stepped, &end, 1e-6, 1e-6));
    }

    #[test]
    fn rotation_vector_round_trips() {
        for phi in [
            Vector3::new(1e-6, 0.0, 0.0),
            Vector3::new(0.05, -0.07, 0.03),
            Vector3::new(0.06, -0.06, 0.05), // just past the series
            Vector3::new(0.3, -0.2, 0.1),
            Vector3::new(0.0, 2.5, 0.0),
        ] {
            let q = compose(&UnitQuaternion::identity(), &phi);
            assert!((rotation_vector_of(&q) - phi).norm() < 1e-6 * (1.0 + phi.norm()), "{phi}");
        }
    }

    const CONFIG: EstimatorConfig = EstimatorConfig::OPTICAL_TRACKER;

    fn run(estimator: &mut PoseEstimator, measured: &PoseRelative, t_us: u64, age_us: u32) -> Estimate {
        let e = estimator.estimate(&CONFIG, measured, t_us, age_us, 0.0).unwrap();
        estimator.commit(&e, t_us, Twist::ZERO);
        e
    }

    /// The series agree with the closed forms where they meet and below.
    #[test]
    fn series_match_the_closed_forms() {
        for theta in [1e-3_f32, 0.03, 0.0999] {
            let phi = Vector3::new(theta, 0.0, 0.0);
            let q = compose(&UnitQuaternion::identity(), &phi);
            let half = 0.5 * f64::from(theta);
            assert!((f64::from(q.w) - half.cos()).abs() < 1e-7, "{theta}");
            assert!((f64::from(q.i) - half.sin()).abs() < 1e-7, "{theta}");
            // The exponential of a screw: a rotation about z with v = (0, 1, 0) for 1 s.
            let twist = Twist { v_ee: Vector3::new(0.0, 1.0, 0.0), w_ee: Vector3::new(0.0, 0.0, theta) };
            let p = advance(&pose(0.0, 0.0), &twist, 1_000_000).e_rel_world_m - pose(0.0, 0.0).e_rel_world_m;
            let t = f64::from(theta);
            let exact = [-(1.0 - t.cos()) / t, t.sin() / t];
            assert!((f64::from(p.x) - exact[0]).abs() < 1e-7 && (f64::from(p.y) - exact[1]).abs() < 1e-7, "{theta}");
        }
    }

    #[test]
    fn first_measurement_starts_it_and_a_gain_pulls_towards_the_next() {
        let mut est = PoseEstimator::new();
        let start = run(&mut est, &pose(0.0, 0.0), 100_000, 0);
        assert_eq!(start.used, MeasurementUse::Initialised);
        assert_eq!(start.pose, pose(0.0, 0.0));
        let next = run(&mut est, &pose(1e-4, 0.0), 200_000, 0);
        assert_eq!(next.used, MeasurementUse::Accepted);
        assert!((next.pose.e_rel_world_m.x - CONFIG.gain * 1e-4).abs() < 1e-9);
    }

    #[test]
    fn a_repeated_frame_is_not_new_and_an_outlier_is_refused() {
        let mut est = PoseEstimator::new();
        run(&mut est, &pose(0.0, 0.0), 100_000, 0);
        // The same frame, 0.1 s later (its age grew by as much).
        let e = run(&mut est, &pose(5e-4, 0.0), 200_000, 100_000);
        assert_eq!(e.used, MeasurementUse::NotNew);
        assert_eq!(e.pose, pose(0.0, 0.0));
        let e = run(&mut est, &pose(2e-3, 0.0), 300_000, 0);
        assert_eq!(e.used, MeasurementUse::Outlier);
        assert_eq!(e.pose, pose(0.0, 0.0));
        let e = run(&mut est, &pose(0.0, 0.02), 400_000, 0);
        assert_eq!(e.used, MeasurementUse::Outlier, "rotation gate");
    }

    #[test]
    fn a_late_measurement_is_compared_with_the_estimate_of_its_time() {
        // Moving at 1 mm/s along world x (E frame = world frame here).
        let twist = Twist { v_ee: Vector3::new(1e-3, 0.0, 0.0), w_ee: Vector3::zeros() };
        let mut est = PoseEstimator::new();
        // Started from a frame acquired at 40 ms.
        let e = est.estimate(&CONFIG, &pose(0.0, 0.0), 100_000, 60_000, 0.0).unwrap();
        est.commit(&e, 100_000, twist);
        // At 0.2 s the tracker reports the true pose of 0.185 s (15 ms old): no innovation.
        let measured = pose(0.085e-3, 0.0);
        let e = est.estimate(&CONFIG, &measured, 200_000, 15_000, 0.0).unwrap();
        assert_eq!(e.used, MeasurementUse::Accepted);
        assert!(e.innovation_m.norm() < 1e-8, "{}", e.innovation_m);
        assert!((e.pose.e_rel_world_m.x - 0.1e-3).abs() < 1e-8);
        // Newer than the last frame used (40 ms) but older than the history (100 ms).
        let e = est.estimate(&CONFIG, &measured, 200_000, 150_000, 0.0).unwrap();
        assert_eq!(e.used, MeasurementUse::TooOld);
    }

    #[test]
    fn noise_is_averaged_down() {
        // White noise of ±0.1 mm (uniform, σ = 0.0577 mm) on a still pose.
        let mut next = crate::test_rng::uniform(0x9E37_79B9_u32);
        let mut est = PoseEstimator::new();
        let (mut sum2, mut n) = (0.0_f64, 0);
        for k in 0..3000_u64 {
            let e = run(&mut est, &pose(1e-4 * next(), 0.0), 100_000 * (k + 1), 0);
            if k > 500 {
                sum2 += f64::from(e.pose.e_rel_world_m.x).powi(2);
                n += 1;
            }
        }
        let rms = (sum2 / f64::from(n)).sqrt();
        let expected = 0.0577e-3 * (f64::from(CONFIG.gain) / (2.0 - f64::from(CONFIG.gain))).sqrt();
        assert!(rms < 1.5 * expected && rms > 0.5 * expected, "rms {rms} expected {expected}");
    }

    #[test]
    fn dead_reckoning_gives_up() {
        let mut est = PoseEstimator::new();
        run(&mut est, &pose(0.0, 0.0), 100_000, 0);
        // The same frame over and over.
        for k in 2..=10_u64 {
            let e = run(&mut est, &pose(0.0, 0.0), 100_000 * k, (100_000 * (k - 1)) as u32);
            assert_eq!(e.used, MeasurementUse::NotNew);
        }
        assert_eq!(est.estimate(&CONFIG, &pose(0.0, 0.0), 1_100_001, 1_000_001, 0.0), Err(1_000_001));
        // A fresh measurement brings it back.
        assert_eq!(
            est.estimate(&CONFIG, &pose(0.0, 0.0), 1_100_001, 0, 0.0).map(|e| e.used),
            Ok(MeasurementUse::Accepted)
        );
    }
}
