//! The incision point's true motion, and how the tracker sees it.
//!
//! R(t) = R₀ + offset(t), world frame: a sum of one sinusoid per axis,
//! `offset_i(t) = amplitude_i · sin(2π·frequency_i·t + phase_i)` (so a zero phase starts
//! at R₀), plus, if given, a recorded trajectory (CSV `t_s,x_m,y_m,z_m` of offsets,
//! linearly interpolated, held constant outside its time span).
//!
//! The tracker observes R in the frames it takes of the tool (one camera: the same
//! instants and the same dropouts) with its own noise, and with a latency of its own
//! that is at least the tracker's: the R reading in a frame acquired at t is R at
//! `t − (latency_s − tracker latency)`, so its age is the frame's plus that difference.

use nalgebra::Vector3;

/// The true motion of R and its observation.
#[derive(Debug, Clone, PartialEq)]
pub struct IncisionMotion {
    /// Per-axis sinusoid amplitude, world frame, m.
    pub amplitude_m: [f64; 3],
    /// Per-axis frequency, Hz.
    pub frequency_hz: [f64; 3],
    /// Per-axis phase, rad.
    pub phase_rad: [f64; 3],
    /// A recorded offset trajectory `(t_s, offset_world_m)`, times increasing, added to
    /// the sinusoids.
    pub trajectory: Vec<(f64, Vector3<f64>)>,
    /// Where `trajectory` came from (a file path), for `scenario print`.
    pub trajectory_source: Option<String>,
    /// RMS of the 3D error of an observation of R, m (each axis: this / √3).
    pub observation_noise_rms_m: f64,
    /// From an observation's acquisition to its arrival at the host, s (at least the
    /// tracker's latency).
    pub latency_s: f64,
}

impl IncisionMotion {
    /// The `breathing` scenario's: 10 mm peak-to-peak at 0.25 Hz (15 breaths a minute)
    /// along `(0, 1, 1)/√2` in the world (up and towards the head, at 45°), seen with
    /// the optical tracker's noise and latency.
    #[must_use]
    pub fn breathing() -> Self {
        let a = 0.005 / std::f64::consts::SQRT_2;
        Self {
            amplitude_m: [0.0, a, a],
            frequency_hz: [0.25; 3],
            phase_rad: [0.0; 3],
            trajectory: Vec::new(),
            trajectory_source: None,
            observation_noise_rms_m: 0.045e-3,
            latency_s: 0.015,
        }
    }

    /// R − R₀ at `t_s`, world frame, m.
    #[must_use]
    pub fn offset_at(&self, t_s: f64) -> Vector3<f64> {
        let mut o = Vector3::zeros();
        for i in 0..3 {
            o[i] = self.amplitude_m[i] * (std::f64::consts::TAU * self.frequency_hz[i] * t_s + self.phase_rad[i]).sin();
        }
        o + self.recorded_at(t_s)
    }

    fn recorded_at(&self, t_s: f64) -> Vector3<f64> {
        let tr = &self.trajectory;
        let (Some(first), Some(last)) = (tr.first(), tr.last()) else { return Vector3::zeros() };
        if t_s <= first.0 {
            return first.1;
        }
        if t_s >= last.0 {
            return last.1;
        }
        let i = tr.partition_point(|(t, _)| *t <= t_s);
        let ((t0, p0), (t1, p1)) = (tr[i - 1], tr[i]);
        p0 + (p1 - p0) * ((t_s - t0) / (t1 - t0))
    }

    /// How much older than the tool's the R reading of a frame is, s.
    #[must_use]
    pub fn extra_latency_s(&self, tracker_latency_s: f64) -> f64 {
        (self.latency_s - tracker_latency_s).max(0.0)
    }

    /// Checks every field; the error names it (relative to the section).
    ///
    /// # Errors
    /// `(field, what is wrong)`.
    pub fn validate(&self, tracker_latency_s: f64) -> Result<(), (&'static str, String)> {
        for (name, v) in [("amplitude_m", self.amplitude_m), ("frequency_hz", self.frequency_hz)] {
            if !v.iter().all(|c| c.is_finite() && *c >= 0.0) {
                return Err((name, "every component must be a finite number >= 0".into()));
            }
        }
        if !self.amplitude_m.iter().all(|a| *a <= 0.05) {
            return Err(("amplitude_m", "each component must be at most 0.05 m".into()));
        }
        if !self.frequency_hz.iter().all(|f| *f <= 5.0) {
            return Err(("frequency_hz", "each component must be at most 5 Hz".into()));
        }
        if !self.phase_rad.iter().all(|c| c.is_finite()) {
            return Err(("phase_rad", "must be finite".into()));
        }
        if !(self.observation_noise_rms_m.is_finite() && (0.0..=0.01).contains(&self.observation_noise_rms_m)) {
            return Err(("observation_noise_rms_m", "must lie in [0, 0.01] m".into()));
        }
        if !(self.latency_s.is_finite() && self.latency_s >= tracker_latency_s && self.latency_s <= 1.0) {
            return Err(("latency_s", format!("must lie in [{tracker_latency_s}, 1] s (at least the tracker's)")));
        }
        let mut last = f64::NEG_INFINITY;
        for (t, p) in &self.trajectory {
            if !(t.is_finite() && *t > last && p.iter().all(|c| c.is_finite() && c.abs() <= 0.05)) {
                return Err((
                    "file",
                    format!("at t = {t} s: times must increase and offsets be finite and within 0.05 m"),
                ));
            }
            last = *t;
        }
        Ok(())
    }
}

/// The controller's per-coordinate observation noise for a 3D RMS `rms_3d_m`: `/√3`,
/// at least the controller's smallest accepted value (1e-7 m) for an exact tracker.
#[must_use]
pub fn per_axis_noise_m(rms_3d_m: f64) -> f32 {
    ((rms_3d_m / 3f64.sqrt()) as f32).max(1e-7)
}

/// Why a recorded trajectory was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TrajectoryError {
    /// A line that is not four numbers (nor a header first line).
    #[error("line {line}: expected t_s,x_m,y_m,z_m, got {text:?}")]
    Line {
        /// 1-based.
        line: usize,
        /// The line as read, comment removed.
        text: String,
    },
    /// Fewer than two samples.
    #[error("a trajectory needs at least 2 lines")]
    TooShort,
}

/// Reads a recorded trajectory: one `t_s,x_m,y_m,z_m` per line (offsets from R₀, world
/// frame); a first line that does not parse as numbers is a header only if it has a
/// letter in it; `#` starts a comment.
///
/// # Errors
/// The line and what is wrong.
pub fn parse_trajectory_csv(text: &str) -> Result<Vec<(f64, Vector3<f64>)>, TrajectoryError> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields: Result<Vec<f64>, _> = line.split(',').map(|f| f.trim().parse::<f64>()).collect();
        match fields {
            Ok(v) if v.len() == 4 => out.push((v[0], Vector3::new(v[1], v[2], v[3]))),
            Err(_) if out.is_empty() && n == 0 && line.chars().any(char::is_alphabetic) => {}
            _ => return Err(TrajectoryError::Line { line: n + 1, text: line.to_string() }),
        }
    }
    if out.len() < 2 {
        return Err(TrajectoryError::TooShort);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn breathing_is_10_mm_peak_to_peak_at_a_quarter_hertz() {
        let m = IncisionMotion::breathing();
        assert!(m.offset_at(0.0).norm() < 1e-15);
        assert!((m.offset_at(1.0).norm() - 0.005).abs() < 1e-12);
        assert!((m.offset_at(3.0) + m.offset_at(1.0)).norm() < 1e-12);
        assert!((m.offset_at(4.0)).norm() < 1e-12);
        assert_eq!(m.validate(0.015), Ok(()));
        assert!(m.validate(0.02).is_err(), "latency below the tracker's");
    }

    #[test]
    fn recorded_trajectory_interpolates_and_holds() {
        let tr = parse_trajectory_csv("t_s,x_m,y_m,z_m\n0,0,0,0\n1,0.002,0,0 # a comment\n").unwrap();
        let m = IncisionMotion { amplitude_m: [0.0; 3], trajectory: tr, ..IncisionMotion::breathing() };
        assert!((m.offset_at(0.5).x - 0.001).abs() < 1e-15);
        assert_eq!(m.offset_at(7.0).x, 0.002);
        assert_eq!(m.offset_at(-1.0).x, 0.0);
        assert!(parse_trajectory_csv("0,0,0\n1,0,0,0\n").unwrap_err().to_string().contains("line 1"));
        assert!(parse_trajectory_csv("0,0,0,0\nbad\n").unwrap_err().to_string().contains("line 2"));
        let back = IncisionMotion {
            trajectory: vec![(1.0, Vector3::zeros()), (0.5, Vector3::zeros())],
            ..IncisionMotion::breathing()
        };
        assert_eq!(back.validate(0.0).unwrap_err().0, "file");
    }
}
