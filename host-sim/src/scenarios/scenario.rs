//! Scenarios: everything a closed-loop run needs, and the built-in ones.
//!
//! - `paper` (the default), exactly as in Section 3.2:
//!   - World = robot base. R = (0.45, 0.05, 0.10) m. Tool length 0.20 m along +y of E.
//!   - Initial pose: `u0 = normalize(0.3, −0.2, −1)` is the direction E→R and
//!     `E = R − 0.26·u0`; the tool axis `y0` is `u0` rotated by 25° about
//!     `normalize(u0 × x_world)`; `x0 = normalize(x_world − (x_world·y0) y0)`,
//!     `z0 = x0 × y0`.
//!   - The path (in the insertion frame): 15 mm line from R, then a helix of radius
//!     5 mm, pitch 2 mm, 3 turns, sampled every 0.5 mm.
//!   - λ = 0.3, γ = 0.3, β = −10 s⁻¹, v_tissue = 1 mm/s, Ts = 0.1 s.
//!   - Ideal tracker and robot.
//! - `noisy-tracker`: the paper's, seen by an optical tracker of the Polaris class
//!   ([`TrackerModel::OPTICAL`]), with the controller's pose estimator on.
//! - `fast`: the paper's at 10 mm/s.
//! - `polyline`: a path with corners, read from the shipped `scenarios/polyline.csv`.
//! - `breathing`: `noisy-tracker` at Ts = 0.01 s with the incision point moving 10 mm
//!   peak-to-peak at 0.25 Hz ([`IncisionMotion::breathing`]), seen by the same tracker;
//!   the controller filters and predicts R and feeds its velocity forward
//!   ([`controller_core::incision`]).
//!
//! Files: see [`crate::scenarios::scenario_file`].

use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3};

use controller_core::{Config, EstimatorConfig, IncisionConfig, Method, PaperPath};

use crate::plant::incision_motion::IncisionMotion;
use crate::plant::robot::{RobotModel, RobotPose};
use crate::plant::tracker::TrackerModel;
use crate::scenarios::paths::{PathSpec, parse_csv_points};
use rcm_host::faults::LinkFaults;
use rcm_host::session::{DeviceClock, LinkKind};

/// The shipped polyline of the `polyline` scenario.
pub const POLYLINE_CSV: &str = include_str!("../../../scenarios/polyline.csv");

/// Where the shipped polyline is in the source tree (for `scenario print polyline`).
pub const POLYLINE_CSV_PATH: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/polyline.csv");

/// The names of the built-in scenarios, the default first.
pub const BUILT_IN: [&str; 5] = ["paper", "noisy-tracker", "fast", "polyline", "breathing"];

/// Everything a closed-loop run needs.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    /// Name shown in reports.
    pub name: String,
    /// Controller configuration (its incision point and tool length are the scene's).
    pub config: Config,
    /// The path, in the insertion frame.
    pub path: PathSpec,
    /// Where the robot starts.
    pub initial_pose: RobotPose,
    /// The run stops after this much simulated time, s.
    pub max_duration_s: f64,
    /// The run ends as stalled after this much simulated time without progress
    /// (`sim::StallWatch`), s.
    pub stall_after_s: f64,
    /// The tracker that measures the pose.
    pub tracker: TrackerModel,
    /// How the robot executes commands.
    pub robot: RobotModel,
    /// How the host reaches the controller.
    pub link: LinkKind,
    /// What the link does to pose frames (not for `Direct`).
    pub link_faults: LinkFaults,
    /// Seed of the tracker's noise.
    pub seed: u64,
    /// The in-process device's clock against the host's (links other than `Direct`).
    pub device_clock: DeviceClock,
    /// The link key of the in-process firmware and its host (links other than
    /// `Direct`); `None`: a fresh random key for each run. Never read from a scenario
    /// file (`--key-file`, `RCM_LINK_KEY`).
    pub link_key: Option<protocol::LinkKey>,
    /// How the incision point moves and is seen (`None`: R stands still at
    /// `config.incision_point_world_m` and is not observed).
    pub incision_motion: Option<IncisionMotion>,
    /// Ask for the retraction at this simulated time, s (or at the end of the path if
    /// that comes first); the run ends when it is done. `None`: the run ends at the end
    /// of the path.
    pub retract_at_s: Option<f64>,
    /// `(at_s, duration_s)`: the host stops the run at `at_s` (the robot holds still,
    /// no pose is sent) and starts it again `duration_s` later: a resume from the arc
    /// length reached.
    pub pause: Option<(f64, f64)>,
    /// `(at_s, duration_s)`: the tracker sees nothing then (every sample lost; the host
    /// sends its last frame, older each period).
    pub tracking_gap: Option<(f64, f64)>,
    /// `(at_s, duration_s)`: the host says nothing to the device then (no pose, no
    /// request) and the robot holds still; the device's clock goes on, so its link
    /// timeout and failsafe ladder act. Only with the in-process firmware (a link other
    /// than `Direct`, not a remote device).
    pub link_silence: Option<(f64, f64)>,
    /// The device's supervisor limits and failsafe ladder (links other than `Direct`).
    pub supervision: rcm_host::session::Supervision,
}

/// The default [`Scenario::stall_after_s`], s: longer than any hold a failsafe or a
/// tracker dropout makes in the built-in scenarios.
pub const DEFAULT_STALL_AFTER_S: f64 = 20.0;

impl Scenario {
    /// The paper's scenario with the default (precise) method.
    #[must_use]
    pub fn paper() -> Self {
        let config = Config::default();
        let r = config.incision_point_world_m.cast::<f64>();
        Self {
            name: "paper".into(),
            config,
            path: PathSpec::LineHelix(PaperPath::default()),
            initial_pose: paper_initial_pose(&r),
            max_duration_s: 1000.0,
            stall_after_s: DEFAULT_STALL_AFTER_S,
            tracker: TrackerModel::IDEAL,
            robot: RobotModel::IDEAL,
            link: LinkKind::Direct,
            link_faults: LinkFaults::NONE,
            seed: 1,
            device_clock: DeviceClock::default(),
            link_key: None,
            incision_motion: None,
            retract_at_s: None,
            pause: None,
            tracking_gap: None,
            link_silence: None,
            supervision: rcm_host::session::Supervision::default(),
        }
    }

    /// A built-in scenario by name ([`BUILT_IN`]).
    #[must_use]
    pub fn built_in(name: &str) -> Option<Self> {
        let paper = Self::paper();
        let named = |mut s: Self| {
            s.name = name.into();
            s
        };
        match name {
            "paper" => Some(paper),
            "noisy-tracker" => Some(named(Self {
                config: Config { estimator: Some(EstimatorConfig::OPTICAL_TRACKER), ..paper.config },
                tracker: TrackerModel::OPTICAL,
                ..paper
            })),
            "fast" => Some(named(paper.with(None, None, Some(0.01)))),
            "breathing" => {
                let motion = IncisionMotion::breathing();
                let incision = IncisionConfig {
                    observation_noise_m: crate::plant::incision_motion::per_axis_noise_m(
                        motion.observation_noise_rms_m,
                    ),
                    ..IncisionConfig::DEFAULT
                };
                let config = Config {
                    estimator: Some(EstimatorConfig::OPTICAL_TRACKER),
                    incision: Some(incision),
                    period_s: 0.01,
                    ..paper.config
                };
                Some(named(Self {
                    config,
                    tracker: TrackerModel::OPTICAL,
                    incision_motion: Some(motion),
                    max_duration_s: 600.0,
                    ..paper
                }))
            }
            "polyline" => {
                let points_m = parse_csv_points(POLYLINE_CSV).ok()?;
                Some(named(Self { path: PathSpec::Polyline { source: POLYLINE_CSV_PATH.into(), points_m }, ..paper }))
            }
            _ => None,
        }
    }

    /// The same scenario with another method, period or tissue speed.
    #[must_use]
    pub fn with(mut self, method: Option<Method>, period_s: Option<f32>, v_tissue_m_s: Option<f32>) -> Self {
        if let Some(m) = method {
            self.config.method = m;
        }
        if let Some(ts) = period_s {
            self.config.period_s = ts;
        }
        if let Some(v) = v_tissue_m_s {
            self.config.v_tissue_m_s = v;
        }
        self
    }

    /// Incision point R in f64, world, m (its nominal place when it moves).
    #[must_use]
    pub fn incision_point(&self) -> Vector3<f64> {
        self.config.incision_point_world_m.cast()
    }

    /// The true incision point at `t_s`, world, m.
    #[must_use]
    pub fn incision_at(&self, t_s: f64) -> Vector3<f64> {
        let r = self.incision_point();
        self.incision_motion.as_ref().map_or(r, |m| r + m.offset_at(t_s))
    }

    /// What the tracker sees of R in a frame acquired at `t_s` (see
    /// [`crate::plant::incision_motion`]): nothing when R does not move.
    #[must_use]
    pub fn incision_seen(&self, t_s: f64) -> crate::plant::tracker::IncisionSeen {
        let m = self.incision_motion.as_ref()?;
        let extra = m.extra_latency_s(self.tracker.latency_s);
        Some((self.incision_at(t_s - extra), m.observation_noise_rms_m))
    }

    /// How much older than the pose the R reading of a frame is, µs.
    #[must_use]
    pub fn incision_extra_age_us(&self) -> u32 {
        self.incision_motion.as_ref().map_or(0, |m| (m.extra_latency_s(self.tracker.latency_s) * 1e6).round() as u32)
    }
}

/// The paper scenario's initial pose for the incision point `r`.
#[must_use]
pub fn paper_initial_pose(r: &Vector3<f64>) -> RobotPose {
    let x_world = Vector3::x();
    let u0 = Vector3::new(0.3, -0.2, -1.0).normalize();
    let e = r - u0 * 0.26;
    let axis = Unit::new_normalize(u0.cross(&x_world));
    let y0 = Rotation3::from_axis_angle(&axis, 25f64.to_radians()) * u0;
    let x0 = (x_world - y0 * x_world.dot(&y0)).normalize();
    let z0 = x0.cross(&y0);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x0, y0, z0]));
    RobotPose { position_world_m: e, orientation_world: UnitQuaternion::from_rotation_matrix(&rot) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_built_in_exists_and_its_path_is_valid() {
        for name in BUILT_IN {
            let s = Scenario::built_in(name).unwrap();
            assert_eq!(s.name, name);
            assert!(s.path.points().is_ok(), "{name}");
        }
        assert!(Scenario::built_in("nope").is_none());
        assert_eq!(Scenario::built_in("paper"), Some(Scenario::paper()));
    }

    #[test]
    fn initial_pose_is_as_specified() {
        let s = Scenario::paper();
        let p = s.initial_pose;
        let r = s.incision_point();
        let u0 = Vector3::new(0.3, -0.2, -1.0).normalize();
        assert!(((r - p.position_world_m).normalize() - u0).norm() < 1e-12);
        assert!(((r - p.position_world_m).norm() - 0.26).abs() < 1e-12);
        let y = p.tool_axis_world();
        assert!((y.dot(&u0).acos().to_degrees() - 25.0).abs() < 1e-9);
        let m = p.rotation();
        assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-12);
        assert!((m.determinant() - 1.0).abs() < 1e-12);
        assert!(m.column(0).dot(&Vector3::x()) > 0.0);
    }
}
