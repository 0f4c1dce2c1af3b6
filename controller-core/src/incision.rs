//! The incision point R when it moves (the abdominal wall breathes): what the controller
//! believes R is at a control instant, from the tracker's observations of it.
//!
//! Model. R moves; the path is attached to the tissue around it in a frame that
//! *translates* with R and keeps the insertion frame's orientation (the wall's motion
//! is mostly a translation of a few mm; its rotation is not observed). So the path
//! point at arc length s is `R(t) + A·p(s)`, with `A` the insertion frame, and the RCM
//! constraint is "the tool axis passes through R(t)".
//!
//! Estimate. Each observation is a position of R (world frame, m) with its age. A
//! constant-acceleration Kalman filter runs on the observations' acquisition times:
//! state (position, velocity, acceleration) per axis, process noise a
//! piecewise-constant white jerk of RMS [`IncisionConfig::jerk_rms_m_s3`], observation
//! noise [`IncisionConfig::observation_noise_m`] per coordinate. The three axes share
//! one 3×3 covariance (same noise, same times), so the filter is a few dozen
//! multiplies. At a control instant the estimate is predicted forward to it: the
//! newest observation is 15–30 ms old on an optical tracker, and R moves ~8 mm/s at
//! the peak of a 10 mm, 0.25 Hz breath, so using it as it is misses R by ~0.2 mm. The
//! velocity is also fed forward: the tool translates with R during the period.
//!
//! Why a filter and not the newest observation plus a finite-difference velocity: the
//! tracker's noise (0.026 mm per coordinate) differentiated over one 60 Hz frame is
//! 2 mm/s of velocity noise. Why constant acceleration and not constant velocity: a
//! breath is a sinusoid, and a constant-velocity filter quiet enough to average the
//! noise lags its acceleration (measured on a 5 mm, 0.25 Hz breath at 60 Hz with 15 ms
//! latency: 3D error 4.2e-5 m at best, against 3.2e-5 m here, in the test below's
//! set-up). Why not a periodic model: it would need the period to be learnt first,
//! and a breath is only roughly periodic.
//!
//! Gating. An observation whose innovation is beyond [`GATE_SIGMAS`] standard deviations
//! on some axis is refused (a mismatched marker). Without an accepted observation for
//! [`IncisionConfig::max_prediction_s`] the controller refuses to step
//! ([`crate::StepError::IncisionLost`]): R is never dead-reckoned for long.
//!
//! Positions are kept relative to the configured (nominal) incision point, so the
//! numbers are small and f32 round-off stays near 1e-9 m.

use nalgebra::Vector3;

/// An innovation beyond this many standard deviations (of the innovation, on any axis)
/// refuses the observation as an outlier. The gate never falls below
/// [`MIN_GATE_M`].
pub const GATE_SIGMAS: f32 = 6.0;
/// The smallest outlier gate, m: an innovation within it is never refused.
pub const MIN_GATE_M: f32 = 2e-4;
/// This many outliers in a row restart the filter at the last of them: a filter that
/// fell behind R would otherwise refuse every observation from then on.
pub const RESTART_AFTER_REFUSED: u8 = 3;
/// Prior RMS of R's velocity when the first observation arrives, m/s.
pub const PRIOR_VELOCITY_RMS_M_S: f32 = 0.02;
/// Prior RMS of R's acceleration when the first observation arrives, m/s².
pub const PRIOR_ACCELERATION_RMS_M_S2: f32 = 0.05;

/// How the controller treats the incision point. All SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IncisionConfig {
    /// RMS error of each coordinate of an observation of R, m, in [1e-7, 0.01].
    pub observation_noise_m: f32,
    /// RMS jerk (rate of change of acceleration) of R the filter allows for, m/s³, in
    /// [1e-6, 100] (a 10 mm peak-to-peak breath at 0.25 Hz: 1.4e-2).
    pub jerk_rms_m_s3: f32,
    /// Longest time without an accepted observation before the step fails, s, in
    /// [Ts, 10].
    pub max_prediction_s: f32,
    /// `true`: filter, predict to the control instant, feed the velocity forward.
    /// `false`: the newest observation as it is, no feed-forward (a controller that
    /// assumes R still, re-pointed at each observation; kept to measure the gain).
    pub predict: bool,
}

impl IncisionConfig {
    /// For an optical tracker of the Polaris class watching a breathing patient.
    pub const DEFAULT: Self =
        Self { observation_noise_m: 2.6e-5, jerk_rms_m_s3: 0.05, max_prediction_s: 0.5, predict: true };
}

impl Default for IncisionConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

/// One observation of R.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IncisionObservation {
    /// R, world frame, m.
    pub position_world_m: Vector3<f32>,
    /// How long before the control instant it was acquired, µs.
    pub age_us: u32,
}

/// R and its velocity at a control instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IncisionState {
    /// R minus the configured incision point, world frame, m.
    pub offset_world_m: Vector3<f32>,
    /// dR/dt, world frame, m/s (zero without prediction).
    pub velocity_world_m_s: Vector3<f32>,
}

/// The filter. See the module docs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IncisionEstimator {
    /// Acquisition time of the last accepted observation, µs (`None`: no estimate).
    at_us: Option<u64>,
    /// Acquisition time of the newest observation seen (accepted or not), µs.
    seen_us: u64,
    offset_world_m: Vector3<f32>,
    velocity_world_m_s: Vector3<f32>,
    acceleration_world_m_s2: Vector3<f32>,
    /// Covariance of (position, velocity, acceleration), shared by the three axes.
    p: Covariance,
    /// Observations refused as outliers since the last accepted one.
    refused_in_a_row: u8,
}

impl Default for IncisionEstimator {
    fn default() -> Self {
        Self::new()
    }
}

impl IncisionEstimator {
    /// No estimate yet.
    #[must_use]
    pub const fn new() -> Self {
        Self {
            at_us: None,
            seen_us: 0,
            offset_world_m: Vector3::new(0.0, 0.0, 0.0),
            velocity_world_m_s: Vector3::new(0.0, 0.0, 0.0),
            acceleration_world_m_s2: Vector3::new(0.0, 0.0, 0.0),
            p: Covariance::ZERO,
            refused_in_a_row: 0,
        }
    }

    /// Forgets everything: the next observation starts the estimate again.
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// Takes an observation acquired at `acquired_us` (µs, the control clock), R in the
    /// world frame relative to the configured point (`offset_world_m`, m). An
    /// observation not newer than the newest one seen is the tracker repeating its last
    /// frame and is ignored. Returns whether it was accepted.
    pub fn observe(&mut self, config: &IncisionConfig, offset_world_m: &Vector3<f32>, acquired_us: u64) -> bool {
        let Some(at_us) = self.at_us else {
            self.restart_at(config, offset_world_m, acquired_us);
            return true;
        };
        if acquired_us <= self.seen_us {
            return false;
        }
        self.seen_us = acquired_us;
        if !config.predict {
            self.at_us = Some(acquired_us);
            self.offset_world_m = *offset_world_m;
            return true;
        }
        let dt = seconds_between(at_us, acquired_us);
        // Predict: x += v·dt + a·dt²/2, v += a·dt; P = F P Fᵀ + Q (piecewise-constant
        // white jerk of RMS j: Q = j²·g gᵀ, g = [dt³/6, dt²/2, dt]), F = [1 dt dt²/2;
        // 0 1 dt; 0 0 1], written out for the symmetric P (no matrix code on the target).
        let p = self.p.predicted(dt, config.jerk_rms_m_s3);
        let predicted_velocity = self.velocity_world_m_s + self.acceleration_world_m_s2 * dt;
        let predicted = self.offset_world_m + (self.velocity_world_m_s + predicted_velocity) * (0.5 * dt);
        // Update (an observation of the position), gated.
        let s = p.p00 + config.observation_noise_m * config.observation_noise_m;
        let innovation = offset_world_m - predicted;
        let gate = crate::math::max(GATE_SIGMAS * crate::math::sqrtf(s), MIN_GATE_M);
        if innovation.iter().any(|c| !(c.abs() <= gate)) {
            self.refused_in_a_row = self.refused_in_a_row.saturating_add(1);
            if self.refused_in_a_row < RESTART_AFTER_REFUSED {
                return false;
            }
            // Consistently far from the prediction: the filter is what is wrong (R
            // moved in a way it did not allow for), not the tracker. Start again here.
            self.restart_at(config, offset_world_m, acquired_us);
            return true;
        }
        self.refused_in_a_row = 0;
        let k = [p.p00 / s, p.p01 / s, p.p02 / s];
        self.offset_world_m = predicted + innovation * k[0];
        self.velocity_world_m_s = predicted_velocity + innovation * k[1];
        self.acceleration_world_m_s2 += innovation * k[2];
        self.p = p.updated(k);
        self.at_us = Some(acquired_us);
        true
    }

    fn restart_at(&mut self, config: &IncisionConfig, offset_world_m: &Vector3<f32>, acquired_us: u64) {
        *self = Self {
            at_us: Some(acquired_us),
            seen_us: acquired_us,
            offset_world_m: *offset_world_m,
            velocity_world_m_s: Vector3::zeros(),
            acceleration_world_m_s2: Vector3::zeros(),
            p: Covariance {
                p00: config.observation_noise_m * config.observation_noise_m,
                p11: PRIOR_VELOCITY_RMS_M_S * PRIOR_VELOCITY_RMS_M_S,
                p22: PRIOR_ACCELERATION_RMS_M_S2 * PRIOR_ACCELERATION_RMS_M_S2,
                ..Covariance::ZERO
            },
            refused_in_a_row: 0,
        };
    }

    /// R at `t_us` (µs): predicted from the last accepted observation at constant
    /// velocity (`predict`), or that observation as it is.
    ///
    /// # Errors
    /// `Err(since_us)`: no observation has been accepted, or none for longer than
    /// `max_prediction_s` (`since_us` is `u64::MAX` when there was none).
    pub fn at(&self, config: &IncisionConfig, t_us: u64) -> Result<IncisionState, u64> {
        let Some(at_us) = self.at_us else { return Err(u64::MAX) };
        let since_us = t_us.saturating_sub(at_us);
        if since_us as f32 * 1e-6 > config.max_prediction_s {
            return Err(since_us);
        }
        if !config.predict {
            return Ok(IncisionState { offset_world_m: self.offset_world_m, velocity_world_m_s: Vector3::zeros() });
        }
        let dt = seconds_between(at_us, t_us);
        let velocity_world_m_s = self.velocity_world_m_s + self.acceleration_world_m_s2 * dt;
        Ok(IncisionState {
            offset_world_m: self.offset_world_m + (self.velocity_world_m_s + velocity_world_m_s) * (0.5 * dt),
            velocity_world_m_s,
        })
    }
}

/// The symmetric 3×3 covariance of (position, velocity, acceleration).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Covariance {
    p00: f32,
    p01: f32,
    p02: f32,
    p11: f32,
    p12: f32,
    p22: f32,
}

impl Covariance {
    const ZERO: Self = Self { p00: 0.0, p01: 0.0, p02: 0.0, p11: 0.0, p12: 0.0, p22: 0.0 };

    /// `F P Fᵀ + j²·g gᵀ` over `dt` (s) with jerk RMS `j` (m/s³).
    fn predicted(&self, dt: f32, j: f32) -> Self {
        let (a, b) = (dt, 0.5 * dt * dt);
        let Self { p00, p01, p02, p11, p12, p22 } = *self;
        // Q = F P (its first two rows; the third is P's).
        let (q00, q01, q02) = (p00 + a * p01 + b * p02, p01 + a * p11 + b * p12, p02 + a * p12 + b * p22);
        let (q11, q12) = (p11 + a * p12, p12 + a * p22);
        let g = [dt * dt * dt / 6.0, b, dt];
        let j2 = j * j;
        Self {
            p00: q00 + a * q01 + b * q02 + j2 * g[0] * g[0],
            p01: q01 + a * q02 + j2 * g[0] * g[1],
            p02: q02 + j2 * g[0] * g[2],
            p11: q11 + a * q12 + j2 * g[1] * g[1],
            p12: q12 + j2 * g[1] * g[2],
            p22: p22 + j2 * g[2] * g[2],
        }
    }

    /// `(I − k H) P` for the gain `k` of a position observation (`H = [1 0 0]`).
    fn updated(&self, k: [f32; 3]) -> Self {
        let Self { p00, p01, p02, p11, p12, p22 } = *self;
        Self {
            p00: p00 - k[0] * p00,
            p01: p01 - k[0] * p01,
            p02: p02 - k[0] * p02,
            p11: p11 - k[1] * p01,
            p12: p12 - k[1] * p02,
            p22: p22 - k[2] * p02,
        }
    }
}

/// `to − from` in seconds, 0 if `to` is not after `from`. Through `u32` (a difference of
/// at most 71 minutes): no 64-bit float conversion on the target.
fn seconds_between(from_us: u64, to_us: u64) -> f32 {
    let d = to_us.saturating_sub(from_us);
    u32::try_from(d).map_or(4294.967, |d| d as f32 * 1e-6)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::uniform;

    /// A 10 mm peak-to-peak, 0.25 Hz breath seen at 60 Hz with the tracker's noise and
    /// 15 ms of latency, predicted to 100 Hz control instants: the prediction is much
    /// closer to the true R than the newest observation.
    #[test]
    fn prediction_beats_the_newest_observation_on_a_breath() {
        let truth = |t: f64| Vector3::new(0.005 * libm::sin(core::f64::consts::TAU * 0.25 * t), 0.0, 0.0);
        let config = IncisionConfig::DEFAULT;
        let raw = IncisionConfig { predict: false, ..config };
        let (mut filtered, mut newest) = (IncisionEstimator::new(), IncisionEstimator::new());
        let mut noise = uniform(7);
        let (mut err_f, mut err_n, mut n) = (0.0f64, 0.0f64, 0u32);
        let frame_us = 16_667u64;
        let latency_us = 15_000u64;
        for k in 0..2_000u64 {
            let t_us = k * 10_000;
            // Frames acquired up to t − latency have arrived.
            let newest_frame = t_us.saturating_sub(latency_us) / frame_us;
            let acquired = newest_frame * frame_us;
            // Noise: uniform with the tracker's 0.026 mm RMS per coordinate.
            let sigma = 2.6e-5f32 * 3f32.sqrt();
            let z = truth(acquired as f64 * 1e-6).cast::<f32>()
                + Vector3::new(noise() * sigma, noise() * sigma, noise() * sigma);
            filtered.observe(&config, &z, acquired);
            newest.observe(&raw, &z, acquired);
            if k < 200 {
                continue;
            }
            let want = truth(t_us as f64 * 1e-6);
            let f = filtered.at(&config, t_us).map(|s| s.offset_world_m).unwrap_or_default().cast::<f64>();
            let r = newest.at(&raw, t_us).unwrap().offset_world_m.cast::<f64>();
            err_f += (f - want).norm_squared();
            err_n += (r - want).norm_squared();
            n += 1;
        }
        let (rms_f, rms_n) = ((err_f / f64::from(n)).sqrt(), (err_n / f64::from(n)).sqrt());
        // Measured 3.3e-5 (3D; 0.045 mm of noise).
        assert!(rms_f < 4e-5, "filtered {rms_f}");
        assert!(rms_n > 1e-4, "newest {rms_n}");
    }

    #[test]
    fn repeated_frames_outliers_and_silence() {
        let c = IncisionConfig::DEFAULT;
        let mut e = IncisionEstimator::new();
        assert_eq!(e.at(&c, 0), Err(u64::MAX));
        assert!(e.observe(&c, &Vector3::zeros(), 1_000));
        assert!(!e.observe(&c, &Vector3::new(1e-3, 0.0, 0.0), 1_000), "the same frame again");
        assert!(e.observe(&c, &Vector3::new(1e-6, 0.0, 0.0), 20_000));
        assert!(!e.observe(&c, &Vector3::new(0.0, 3e-3, 0.0), 40_000), "a 3 mm jump is an outlier");
        let s = e.at(&c, 30_000).unwrap();
        assert!(s.offset_world_m.norm() < 1e-5 && s.velocity_world_m_s.norm() < 1e-3, "{s:?}");
        assert_eq!(e.at(&c, 20_000 + 500_001), Err(500_001));
        e.reset();
        assert_eq!(e.at(&c, 30_000), Err(u64::MAX));
    }
}
