//! The emulated pose tracker: samples the true end-effector pose at its own rate, adds
//! Gaussian noise, delivers each sample after a latency, now and then loses a run of
//! samples (a dropout: line of sight lost) or reports a wild one (an outlier: a marker
//! mismatched). Seeded: the same seed gives the same samples.
//!
//! At a control instant the host sends the newest sample that has arrived, with its age
//! (latency plus the time since it was taken). During a dropout that is the last good
//! sample again, older each period, as a real tracker's "last frame" API returns it.
//!
//! The default model is the paper's ideal measurement: a sample at every control
//! instant, exact (rounded to f32 like any pose on the wire), no latency.

use std::collections::VecDeque;

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::plant::robot::RobotPose;

/// The tracker's parameters. SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerModel {
    /// Samples per second; `None`: one sample at each control instant.
    pub rate_hz: Option<f64>,
    /// From a sample's acquisition to its arrival at the host, s.
    pub latency_s: f64,
    /// RMS of the 3D position error, m (each axis: this / √3).
    pub position_noise_rms_m: f64,
    /// RMS of the 3D orientation error (rotation vector, body frame), rad.
    pub orientation_noise_rms_rad: f64,
    /// Probability that a dropout starts at a sample.
    pub dropout_probability: f64,
    /// A dropout loses from 1 to this many samples (uniform).
    pub dropout_max_samples: u32,
    /// Probability that a sample is an outlier.
    pub outlier_probability: f64,
    /// An outlier's position is off by this much, in a random direction, m.
    pub outlier_offset_m: f64,
}

impl TrackerModel {
    /// The exact measurement of the paper's simulation.
    pub const IDEAL: Self = Self {
        rate_hz: None,
        latency_s: 0.0,
        position_noise_rms_m: 0.0,
        orientation_noise_rms_rad: 0.0,
        dropout_probability: 0.0,
        dropout_max_samples: 1,
        outlier_probability: 0.0,
        outlier_offset_m: 0.0,
    };

    /// An optical tracker of the Polaris class: 60 Hz, 15 ms latency, 0.045 mm RMS
    /// position noise, 0.15 mrad RMS orientation noise (a marker of ~50 mm span), a
    /// dropout of up to 5 frames every ~500 frames, an outlier of 3 mm every ~2000.
    pub const OPTICAL: Self = Self {
        rate_hz: Some(60.0),
        latency_s: 0.015,
        position_noise_rms_m: 0.045e-3,
        orientation_noise_rms_rad: 0.15e-3,
        dropout_probability: 0.002,
        dropout_max_samples: 5,
        outlier_probability: 0.0005,
        outlier_offset_m: 3e-3,
    };

    /// Checks every field; the error names it.
    ///
    /// # Errors
    /// `(field, what is wrong)`.
    pub fn validate(&self) -> Result<(), (&'static str, &'static str)> {
        if let Some(r) = self.rate_hz
            && !(r.is_finite() && r > 0.0 && r <= 10_000.0)
        {
            return Err(("rate_hz", "must be in (0, 10000] samples per second"));
        }
        let non_negative = [
            ("latency_s", self.latency_s),
            ("position_noise_rms_m", self.position_noise_rms_m),
            ("orientation_noise_rms_rad", self.orientation_noise_rms_rad),
            ("outlier_offset_m", self.outlier_offset_m),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err((name, "must be a finite number >= 0"));
            }
        }
        if self.latency_s > 1.0 {
            return Err(("latency_s", "must be at most 1 s"));
        }
        for (name, p) in
            [("dropout_probability", self.dropout_probability), ("outlier_probability", self.outlier_probability)]
        {
            if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
                return Err((name, "must be a probability in [0, 1]"));
            }
        }
        if self.dropout_max_samples == 0 {
            return Err(("dropout_max_samples", "must be at least 1"));
        }
        Ok(())
    }
}

/// A sample the tracker took.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    /// Acquisition time, s.
    pub t_s: f64,
    /// Position of E (world, m) and quaternion `[w, x, y, z]`, rounded to f32 for the wire.
    pub position_m: [f32; 3],
    /// See `position_m`.
    pub orientation_wxyz: [f32; 4],
    /// The incision point R seen in the same frame (world, m, rounded to f32), if the
    /// scenario's R moves ([`crate::plant::incision_motion`]).
    pub incision_m: Option<[f32; 3]>,
}

/// What the tracker sees of the incision point in a frame: its true position then
/// (world, m) and the RMS of the 3D observation error, m.
pub type IncisionSeen = Option<(Vector3<f64>, f64)>;

/// The running tracker.
#[derive(Debug, Clone)]
pub struct Tracker {
    model: TrackerModel,
    rng: ChaCha8Rng,
    /// Samples taken and not lost, oldest first (only the newest few are kept).
    delivered: VecDeque<Sample>,
    next_index: i64,
    dropout_left: u32,
    /// Samples lost to dropouts and reported as outliers so far.
    pub lost: u64,
    /// See `lost`.
    pub outliers: u64,
    /// `(from_s, to_s)`: every sample acquired in it is lost (line of sight blocked).
    pub blackout_s: Option<(f64, f64)>,
}

impl Tracker {
    /// A tracker with `model`, its noise drawn from `seed`.
    #[must_use]
    pub fn new(model: TrackerModel, seed: u64) -> Self {
        Self {
            model,
            rng: ChaCha8Rng::seed_from_u64(seed),
            delivered: VecDeque::new(),
            next_index: 0,
            dropout_left: 0,
            lost: 0,
            outliers: 0,
            blackout_s: None,
        }
    }

    /// Takes the samples of the time before the run (the robot standing at `pose`), so
    /// that samples have arrived by the first control instant.
    pub fn prime(&mut self, pose: &RobotPose, incision: impl Fn(f64) -> IncisionSeen) {
        if let Some(rate) = self.model.rate_hz {
            self.next_index = -((self.model.latency_s * rate).ceil() as i64) - 1;
            for t in self.due_in(f64::NEG_INFINITY, 0.0) {
                self.take(t, pose, incision(t));
            }
        }
    }

    /// The model.
    #[must_use]
    pub fn model(&self) -> &TrackerModel {
        &self.model
    }

    /// Acquisition times of the samples due in `[from_s, to_s)` (a sample grid at the
    /// tracker's rate, from time 0; before the run the robot stands at its initial pose,
    /// so the first period already has samples that arrived).
    pub fn due_in(&mut self, from_s: f64, to_s: f64) -> Vec<f64> {
        let Some(rate) = self.model.rate_hz else {
            return Vec::new();
        };
        let mut due = Vec::new();
        loop {
            let t = self.next_index as f64 / rate;
            if t >= to_s {
                break;
            }
            if t >= from_s {
                due.push(t);
            }
            self.next_index += 1;
        }
        due
    }

    /// Takes a sample of `pose` at `t_s` (the true pose at that instant), and of the
    /// incision point if it is seen.
    pub fn take(&mut self, t_s: f64, pose: &RobotPose, incision: IncisionSeen) {
        let m = self.model;
        if self.blackout_s.is_some_and(|(from, to)| t_s >= from && t_s < to) {
            self.lost += 1;
            return;
        }
        if self.dropout_left > 0 {
            self.dropout_left -= 1;
            self.lost += 1;
            return;
        }
        if m.dropout_probability > 0.0 && self.rng.random_bool(m.dropout_probability) {
            self.dropout_left = self.rng.random_range(1..=m.dropout_max_samples) - 1;
            self.lost += 1;
            return;
        }
        let mut position = pose.position_world_m;
        let mut orientation = pose.orientation_world;
        if m.position_noise_rms_m > 0.0 {
            position += self.normal3() * (m.position_noise_rms_m / 3f64.sqrt());
        }
        if m.orientation_noise_rms_rad > 0.0 {
            let phi = self.normal3() * (m.orientation_noise_rms_rad / 3f64.sqrt());
            orientation *= UnitQuaternion::from_scaled_axis(phi);
        }
        if m.outlier_probability > 0.0 && self.rng.random_bool(m.outlier_probability) {
            let dir = self.normal3();
            position += dir / dir.norm().max(1e-12) * m.outlier_offset_m;
            self.outliers += 1;
        }
        let measured = RobotPose { position_world_m: position, orientation_world: orientation };
        let (position_m, orientation_wxyz) = measured.measured_raw();
        let incision_m = incision.map(|(r, noise_rms_m)| {
            let seen = if noise_rms_m > 0.0 { r + self.normal3() * (noise_rms_m / 3f64.sqrt()) } else { r };
            seen.map(|c| c as f32).into()
        });
        self.delivered.push_back(Sample { t_s, position_m, orientation_wxyz, incision_m });
        // `newest` drops every sample superseded by one that has arrived, so this holds
        // only the samples still in flight (latency × rate, at most 10^4); the bound is
        // a backstop.
        while self.delivered.len() > 16_384 {
            self.delivered.pop_front();
        }
    }

    /// The newest sample that has arrived by `now_s`, and the samples it supersedes are
    /// dropped. With the ideal (synchronous) model: the pose at `now_s` itself.
    pub fn newest(&mut self, now_s: f64, pose_now: &RobotPose, incision_now: IncisionSeen) -> Option<Sample> {
        if self.model.rate_hz.is_none() {
            self.take(now_s, pose_now, incision_now);
        }
        let arrived = |s: &Sample| s.t_s + self.model.latency_s <= now_s + 1e-9;
        while self.delivered.len() > 1 && self.delivered.get(1).is_some_and(arrived) {
            self.delivered.pop_front();
        }
        self.delivered.front().copied().filter(arrived)
    }

    fn normal3(&mut self) -> Vector3<f64> {
        let mut n = || -> f64 { StandardNormal.sample(&mut self.rng) };
        Vector3::new(n(), n(), n())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn still() -> RobotPose {
        RobotPose { position_world_m: Vector3::new(0.3, 0.1, 0.2), orientation_world: UnitQuaternion::identity() }
    }

    #[test]
    fn ideal_tracker_is_the_pose_rounded() {
        let mut t = Tracker::new(TrackerModel::IDEAL, 1);
        let s = t.newest(0.3, &still(), None).unwrap();
        assert_eq!((s.position_m, s.orientation_wxyz), still().measured_raw());
        assert_eq!(s.t_s, 0.3);
    }

    #[test]
    fn noise_has_the_stated_rms_and_the_seed_repeats() {
        let model = TrackerModel { dropout_probability: 0.0, outlier_probability: 0.0, ..TrackerModel::OPTICAL };
        let run = |seed| {
            let mut t = Tracker::new(model, seed);
            let (mut sum2, mut n) = (0.0, 0);
            let mut first = None;
            for k in 0..20 {
                for ts in t.due_in(f64::from(k) * 0.1, f64::from(k + 1) * 0.1) {
                    t.take(ts, &still(), None);
                }
                let s = t.newest(f64::from(k + 1) * 0.1, &still(), None).unwrap();
                first.get_or_insert(s);
            }
            for _ in 0..20_000 {
                t.take(0.0, &still(), None);
                let s = *t.delivered.back().unwrap();
                let d = Vector3::from(s.position_m).cast::<f64>() - still().position_world_m;
                sum2 += d.norm_squared();
                n += 1;
            }
            ((sum2 / f64::from(n)).sqrt(), first)
        };
        let (rms, a) = run(7);
        assert!((rms - 0.045e-3).abs() < 0.002e-3, "{rms}");
        assert_eq!(run(7).1, a);
        assert_ne!(run(8).1, a);
    }

    #[test]
    fn latency_and_dropouts() {
        let model = TrackerModel {
            position_noise_rms_m: 0.0,
            orientation_noise_rms_rad: 0.0,
            dropout_probability: 1.0,
            dropout_max_samples: 3,
            ..TrackerModel::OPTICAL
        };
        let mut t = Tracker::new(TrackerModel { dropout_probability: 0.0, ..model }, 1);
        t.prime(&still(), |_| None);
        assert!(t.newest(0.0, &still(), None).is_some_and(|s| s.t_s < 0.0), "a sample has arrived at 0");
        for ts in t.due_in(0.0, 0.1) {
            t.take(ts, &still(), None);
        }
        // At 0.1 s the newest sample that has arrived was taken at 5/60 s (arrived 98.3 ms).
        let s = t.newest(0.1, &still(), None).unwrap();
        assert!((s.t_s - 5.0 / 60.0).abs() < 1e-12, "{}", s.t_s);
        // Every sample starts a dropout: none is ever delivered.
        let mut t = Tracker::new(model, 1);
        for ts in t.due_in(0.0, 1.0) {
            t.take(ts, &still(), None);
        }
        assert_eq!(t.newest(1.0, &still(), None), None);
        assert_eq!(t.lost, 60);
    }
}
