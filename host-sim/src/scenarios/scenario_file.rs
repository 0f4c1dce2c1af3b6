//! Scenario files: TOML, every field in SI units with the unit in its name.
//!
//! `host-sim scenario print NAME` writes any built-in scenario in this format, with a
//! comment on every field; that is the reference to start a file from. Sections:
//!
//! | section | what it holds | optional |
//! |---|---|---|
//! | top level | `name`, `seed` (tracker noise), `max_duration_s`, `stall_after_s` (end a run that makes no progress this long; default 20 s), `retract_at_s` (ask for the retraction then, or at the end of the path), `pause_at_s` and `pause_duration_s` | all but `name` and `max_duration_s` |
//! | `[geometry]` | `incision_point_m` (world), `tool_length_m` | no |
//! | `[initial_pose]` | `offset_from_incision_m` (E − R, world axes: the start follows an edited R) or `position_m` (E, world), one of them; `orientation_wxyz` (world ← E) | no |
//! | `[path]` | `kind` = `line-helix`, `polyline` (`file`, CSV) or `waypoints` | no |
//! | `[controller]` | method, gains, period, tissue speed, limits | no |
//! | `[controller.estimator]` | the pose estimator | yes: none |
//! | `[controller.incision]` | how the controller follows a moving R (filter, prediction) | yes: defaults when `[incision_motion]` is given |
//! | `[incision_motion]` | how R moves (sinusoid per axis, a recorded CSV) and how the tracker sees it | yes: R still |
//! | `[tracker]` | rate, latency, noise, dropouts, outliers | yes: ideal |
//! | `[robot]` | command latency, lag, speed and acceleration limits | yes: ideal |
//! | `[link]` | `kind` = `direct`, `serial`, `can` or `canfd`; `retries` | yes: direct |
//! | `[link.host_to_device]`, `[link.device_to_host]` | `loss_probability`, `corrupt_probability`, `duplicate_probability` per message | yes: none |
//!
//! Unknown fields are errors (a typo must not silently fall back to a default). Every
//! error names the field: a TOML or type error by its line and key, a bad value by its
//! dotted path (`controller.beta_per_s: must lie in ...`).

use std::f64::consts::TAU;
use std::path::{Path as FsPath, PathBuf};

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use controller_core::{Config, EstimatorConfig, Method, PaperPath, PathShape};

use crate::plant::robot::{RobotModel, RobotPose};
use crate::plant::tracker::TrackerModel;
use crate::scenarios::names::{Named, by_name};
use crate::scenarios::paths::{PathSpec, read_csv_points};
use crate::scenarios::scenario::Scenario;
use rcm_host::faults::{DirectionFaults, LinkFaults};
use rcm_host::session::LinkKind;

/// Why a scenario file was refused. The message names the field.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioError(pub String);

impl std::fmt::Display for ScenarioError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for ScenarioError {}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    name: String,
    #[serde(default = "default_seed")]
    seed: u64,
    max_duration_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    stall_after_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    retract_at_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pause_at_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pause_duration_s: Option<f64>,
    geometry: Geometry,
    initial_pose: InitialPose,
    path: PathFile,
    controller: Controller,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    tracker: Option<Tracker>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    robot: Option<Robot>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    link: Option<Link>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    incision_motion: Option<Motion>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Motion {
    #[serde(default)]
    amplitude_m: [f64; 3],
    #[serde(default)]
    frequency_hz: [f64; 3],
    #[serde(default)]
    phase_rad: [f64; 3],
    #[serde(default, skip_serializing_if = "Option::is_none")]
    file: Option<PathBuf>,
    /// Default: the tracker's position noise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    observation_noise_rms_m: Option<f64>,
    /// Default: the tracker's latency.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    latency_s: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct IncisionFollow {
    #[serde(default = "yes")]
    predict: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    observation_noise_m: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    jerk_rms_m_s3: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    max_prediction_s: Option<f64>,
}

fn yes() -> bool {
    true
}

fn default_seed() -> u64 {
    1
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Geometry {
    incision_point_m: [f64; 3],
    tool_length_m: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct InitialPose {
    /// E, world frame (absolute; stays where it is when R is edited).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    position_m: Option<[f64; 3]>,
    /// E − R, world axes (E moves with an edited R).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    offset_from_incision_m: Option<[f64; 3]>,
    orientation_wxyz: [f64; 4],
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
enum PathFile {
    LineHelix { line_length_m: f64, helix_radius_m: f64, helix_pitch_m: f64, helix_turns: f64, sample_step_m: f64 },
    Polyline { file: PathBuf },
    Waypoints { waypoints_m: Vec<[f64; 3]>, step_m: f64 },
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Controller {
    #[serde(with = "by_name")]
    method: Method,
    /// How the precise method joins the path's points (default: smooth).
    #[serde(with = "by_name", default = "smooth")]
    path_shape: PathShape,
    lambda_per_s: f64,
    gamma: f64,
    beta_per_s: f64,
    v_tissue_m_s: f64,
    period_s: f64,
    phase_switch_tolerance_m: f64,
    max_linear_speed_m_s: f64,
    max_angular_speed_rad_s: f64,
    min_lever_arm_m: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    estimator: Option<Estimator>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    incision: Option<IncisionFollow>,
    #[serde(default = "default_retract_speed")]
    retract_speed_m_s: f64,
    #[serde(default = "default_retract_clearance")]
    retract_clearance_m: f64,
    #[serde(default = "default_resume_tolerance")]
    resume_tolerance_m: f64,
}

fn default_resume_tolerance() -> f64 {
    f64::from(Config::DEFAULT.resume_tolerance_m)
}

fn default_retract_speed() -> f64 {
    f64::from(Config::DEFAULT.retract_speed_m_s)
}

fn default_retract_clearance() -> f64 {
    f64::from(Config::DEFAULT.retract_clearance_m)
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Estimator {
    gain: f64,
    gate_position_m: f64,
    gate_rotation_rad: f64,
    max_prediction_s: f64,
    /// The robot's latency the prediction assumes, s (default: `[robot]`'s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    robot_latency_s: Option<f64>,
    /// The robot's lag time constant the prediction assumes, s (default: `[robot]`'s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    robot_lag_s: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Tracker {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    rate_hz: Option<f64>,
    #[serde(default)]
    latency_s: f64,
    #[serde(default)]
    position_noise_rms_m: f64,
    #[serde(default)]
    orientation_noise_rms_rad: f64,
    #[serde(default)]
    dropout_probability: f64,
    #[serde(default = "one")]
    dropout_max_samples: u32,
    #[serde(default)]
    outlier_probability: f64,
    #[serde(default)]
    outlier_offset_m: f64,
}

fn one() -> u32 {
    1
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Robot {
    #[serde(default)]
    command_latency_s: f64,
    #[serde(default)]
    lag_time_constant_s: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    max_linear_speed_m_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    max_angular_speed_rad_s: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    max_linear_accel_m_s2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    max_angular_accel_rad_s2: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Link {
    #[serde(with = "by_name")]
    kind: LinkKind,
    #[serde(default = "three")]
    retries: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    host_to_device: Option<Direction>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    device_to_host: Option<Direction>,
}

#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Direction {
    #[serde(default)]
    loss_probability: f64,
    #[serde(default)]
    corrupt_probability: f64,
    #[serde(default)]
    duplicate_probability: f64,
}

impl Direction {
    fn faults(d: Option<Self>) -> DirectionFaults {
        d.map_or(DirectionFaults::NONE, |d| DirectionFaults {
            loss_probability: d.loss_probability,
            corrupt_probability: d.corrupt_probability,
            duplicate_probability: d.duplicate_probability,
        })
    }
}

fn smooth() -> PathShape {
    PathShape::Smooth
}

fn three() -> u32 {
    3
}

fn err(field: &str, what: impl std::fmt::Display) -> ScenarioError {
    ScenarioError(format!("{field}: {what}"))
}

/// Parses a scenario from TOML text; `base` is the directory relative file names
/// (`path.file`) are read from.
///
/// # Errors
/// [`ScenarioError`], naming the field.
pub fn parse(text: &str, base: &FsPath) -> Result<Scenario, ScenarioError> {
    let f: File = toml::from_str(text).map_err(|e| ScenarioError(format!("scenario file: {e}")))?;
    let finite3 = |field: &str, v: [f64; 3]| {
        if v.iter().all(|c| c.is_finite()) { Ok(Vector3::from(v)) } else { Err(err(field, "NaN or infinite")) }
    };
    let r = finite3("geometry.incision_point_m", f.geometry.incision_point_m)?;
    let position = match (f.initial_pose.position_m, f.initial_pose.offset_from_incision_m) {
        (Some(p), None) => finite3("initial_pose.position_m", p)?,
        (None, Some(o)) => {
            let e = r + finite3("initial_pose.offset_from_incision_m", o)?;
            if !e.iter().all(|c| c.is_finite()) {
                return Err(err("initial_pose.offset_from_incision_m", "R + the offset is not finite"));
            }
            e
        }
        (Some(_), Some(_)) => {
            return Err(err(
                "initial_pose",
                "give E's start as offset_from_incision_m (E - R) or as position_m (world), not both",
            ));
        }
        (None, None) => {
            return Err(err(
                "initial_pose",
                "missing E's start: offset_from_incision_m (E - R, world axes) or position_m (world)",
            ));
        }
    };
    let [w, x, y, z] = f.initial_pose.orientation_wxyz;
    let q = Quaternion::new(w, x, y, z);
    if !(q.norm().is_finite() && (q.norm() - 1.0).abs() < 1e-6) {
        return Err(err(
            "initial_pose.orientation_wxyz",
            format!("must be a unit quaternion (its norm is {})", q.norm()),
        ));
    }
    let initial_pose = RobotPose { position_world_m: position, orientation_world: UnitQuaternion::new_normalize(q) };
    if !(f.max_duration_s.is_finite() && f.max_duration_s > 0.0 && f.max_duration_s <= 1e6) {
        return Err(err("max_duration_s", "must be a number of seconds in (0, 1e6]"));
    }
    let stall_after_s = f.stall_after_s.unwrap_or(crate::scenarios::scenario::DEFAULT_STALL_AFTER_S);
    if !(stall_after_s.is_finite() && stall_after_s > 0.0 && stall_after_s <= 1e6) {
        return Err(err("stall_after_s", format!("must be a number of seconds in (0, 1e6] (it is {stall_after_s})")));
    }

    let path = match f.path {
        PathFile::LineHelix { line_length_m, helix_radius_m, helix_pitch_m, helix_turns, sample_step_m } => {
            let within = |field: &str, v: f64, lo: f64, hi: f64, unit: &str| {
                if v.is_finite() && v >= lo && v <= hi {
                    Ok(())
                } else {
                    Err(err(&format!("path.{field}"), format!("must lie in [{lo}, {hi}] {unit} (it is {v})")))
                }
            };
            within("line_length_m", line_length_m, 0.0, 0.5, "m")?;
            within("helix_radius_m", helix_radius_m, 0.0, 0.1, "m")?;
            within("helix_pitch_m", helix_pitch_m, 0.0, 0.1, "m")?;
            within("helix_turns", helix_turns, 0.0, 100.0, "turns")?;
            within("sample_step_m", sample_step_m, 1e-6, 0.05, "m")?;
            if line_length_m == 0.0 && (helix_turns == 0.0 || (helix_radius_m == 0.0 && helix_pitch_m == 0.0)) {
                return Err(err("path", "line_length_m and the helix are both empty: the path has no length"));
            }
            // Counted before anything is sampled.
            let helix_m =
                helix_turns * (TAU * TAU * helix_radius_m * helix_radius_m + helix_pitch_m * helix_pitch_m).sqrt();
            let points = ((line_length_m + helix_m) / sample_step_m).ceil() + 2.0;
            let capacity = crate::scenarios::paths::PATH_CAPACITY;
            if points > capacity as f64 {
                return Err(err(
                    "path.sample_step_m",
                    format!(
                        "gives about {points} points; the device holds {capacity}: sample more coarsely \
                         (at least {:.3e} m)",
                        (line_length_m + helix_m) / (capacity as f64 - 2.0)
                    ),
                ));
            }
            PathSpec::LineHelix(PaperPath {
                line_length_m: line_length_m as f32,
                helix_radius_m: helix_radius_m as f32,
                helix_pitch_m: helix_pitch_m as f32,
                helix_turns: helix_turns as f32,
                sample_step_m: sample_step_m as f32,
            })
        }
        PathFile::Polyline { file } => {
            let full = if file.is_absolute() { file.clone() } else { base.join(&file) };
            let points_m = read_csv_points(&full).map_err(|e| err("path.file", e))?;
            PathSpec::Polyline { source: full.display().to_string(), points_m }
        }
        PathFile::Waypoints { waypoints_m, step_m } => {
            PathSpec::Waypoints { waypoints_m: waypoints_m.into_iter().map(Vector3::from).collect(), step_m }
        }
    };
    path.points().map_err(|e| err("path", e))?;

    let retract_at_s = f.retract_at_s;
    if let Some(t) = retract_at_s
        && !(t.is_finite() && t >= 0.0 && t <= f.max_duration_s)
    {
        return Err(err("retract_at_s", "must be a time in [0, max_duration_s] s"));
    }
    let pause = match (f.pause_at_s, f.pause_duration_s) {
        (None, None) => None,
        (Some(at), Some(d))
            if at.is_finite() && at >= 0.0 && d.is_finite() && d > 0.0 && at + d <= f.max_duration_s =>
        {
            Some((at, d))
        }
        (Some(_), Some(_)) => {
            return Err(err("pause_at_s", "and pause_duration_s must be >= 0 and > 0 s, ending within max_duration_s"));
        }
        _ => return Err(err("pause_at_s", "needs pause_duration_s, and the other way round")),
    };
    let tracker_latency_s = f.tracker.as_ref().map_or(0.0, |t| t.latency_s);
    let tracker_noise_m = f.tracker.as_ref().map_or(0.0, |t| t.position_noise_rms_m);
    let incision_motion = match &f.incision_motion {
        None => None,
        Some(m) => {
            let (trajectory, trajectory_source) = match &m.file {
                None => (Vec::new(), None),
                Some(file) => {
                    let full = if file.is_absolute() { file.clone() } else { base.join(file) };
                    let text = std::fs::read_to_string(&full)
                        .map_err(|e| err("incision_motion.file", format!("cannot read {}: {e}", full.display())))?;
                    let tr = crate::plant::incision_motion::parse_trajectory_csv(&text)
                        .map_err(|e| err("incision_motion.file", format!("{}: {e}", full.display())))?;
                    (tr, Some(file.display().to_string()))
                }
            };
            let motion = crate::plant::incision_motion::IncisionMotion {
                amplitude_m: m.amplitude_m,
                frequency_hz: m.frequency_hz,
                phase_rad: m.phase_rad,
                trajectory,
                trajectory_source,
                observation_noise_rms_m: m.observation_noise_rms_m.unwrap_or(tracker_noise_m),
                latency_s: m.latency_s.unwrap_or(tracker_latency_s),
            };
            motion
                .validate(tracker_latency_s)
                .map_err(|(field, what)| err(&format!("incision_motion.{field}"), what))?;
            Some(motion)
        }
    };
    if f.controller.incision.is_some() && incision_motion.is_none() {
        return Err(err("controller.incision", "needs an [incision_motion] section (R must be observed to follow it)"));
    }
    let incision = incision_motion.as_ref().map(|m| {
        let given = f.controller.incision.clone();
        let d = controller_core::IncisionConfig::DEFAULT;
        let default_noise = crate::plant::incision_motion::per_axis_noise_m(m.observation_noise_rms_m);
        controller_core::IncisionConfig {
            predict: given.as_ref().is_none_or(|g| g.predict),
            observation_noise_m: given.as_ref().and_then(|g| g.observation_noise_m).map_or(default_noise, |v| v as f32),
            jerk_rms_m_s3: given.as_ref().and_then(|g| g.jerk_rms_m_s3).map_or(d.jerk_rms_m_s3, |v| v as f32),
            max_prediction_s: given.as_ref().and_then(|g| g.max_prediction_s).map_or(d.max_prediction_s, |v| v as f32),
        }
    });

    let c = &f.controller;
    let config = Config {
        method: c.method,
        lambda_per_s: c.lambda_per_s as f32,
        gamma: c.gamma as f32,
        beta_per_s: c.beta_per_s as f32,
        v_tissue_m_s: c.v_tissue_m_s as f32,
        period_s: c.period_s as f32,
        tool_length_m: f.geometry.tool_length_m as f32,
        incision_point_world_m: r.cast(),
        phase_switch_tolerance_m: c.phase_switch_tolerance_m as f32,
        max_linear_speed_m_s: c.max_linear_speed_m_s as f32,
        max_angular_speed_rad_s: c.max_angular_speed_rad_s as f32,
        min_lever_arm_m: c.min_lever_arm_m as f32,
        path_shape: c.path_shape,
        estimator: c.estimator.as_ref().map(|e| EstimatorConfig {
            gain: e.gain as f32,
            gate_position_m: e.gate_position_m as f32,
            gate_rotation_rad: e.gate_rotation_rad as f32,
            max_prediction_s: e.max_prediction_s as f32,
            robot_latency_s: e.robot_latency_s.unwrap_or_else(|| f.robot.as_ref().map_or(0.0, |r| r.command_latency_s))
                as f32,
            robot_lag_s: e.robot_lag_s.unwrap_or_else(|| f.robot.as_ref().map_or(0.0, |r| r.lag_time_constant_s))
                as f32,
        }),
        incision,
        retract_speed_m_s: c.retract_speed_m_s as f32,
        retract_clearance_m: c.retract_clearance_m as f32,
        resume_tolerance_m: c.resume_tolerance_m as f32,
    };
    config.validate().map_err(|e| {
        let field = match e {
            controller_core::ConfigError::NonFinite { field }
            | controller_core::ConfigError::NotPositive { field }
            | controller_core::ConfigError::Negative { field }
            | controller_core::ConfigError::GainTooLarge { field, .. }
            | controller_core::ConfigError::ToleranceTooLarge { field }
            | controller_core::ConfigError::GainOutOfRange { field }
            | controller_core::ConfigError::ShorterThanPeriod { field }
            | controller_core::ConfigError::OutOfRange { field, .. } => field,
            controller_core::ConfigError::BetaOutOfRange { .. } => controller_core::Field::Beta,
        };
        let section = match field {
            controller_core::Field::ToolLength | controller_core::Field::IncisionPoint => "geometry",
            _ => "controller",
        };
        let field_name = field.name();
        let field_name = field_name.strip_prefix("incision.").unwrap_or(field_name);
        if field_name != field.name() {
            return err(&format!("controller.incision.{field_name}"), e);
        }
        let name = match field {
            controller_core::Field::IncisionPoint => "incision_point_m",
            other => other.name(),
        };
        err(&format!("{section}.{name}"), e)
    })?;

    let tracker = match f.tracker {
        None => TrackerModel::IDEAL,
        Some(t) => TrackerModel {
            rate_hz: t.rate_hz,
            latency_s: t.latency_s,
            position_noise_rms_m: t.position_noise_rms_m,
            orientation_noise_rms_rad: t.orientation_noise_rms_rad,
            dropout_probability: t.dropout_probability,
            dropout_max_samples: t.dropout_max_samples,
            outlier_probability: t.outlier_probability,
            outlier_offset_m: t.outlier_offset_m,
        },
    };
    tracker.validate().map_err(|(field, what)| err(&format!("tracker.{field}"), what))?;
    let robot = match f.robot {
        None => RobotModel::IDEAL,
        Some(r) => RobotModel {
            command_latency_s: r.command_latency_s,
            lag_time_constant_s: r.lag_time_constant_s,
            max_linear_speed_m_s: r.max_linear_speed_m_s,
            max_angular_speed_rad_s: r.max_angular_speed_rad_s,
            max_linear_accel_m_s2: r.max_linear_accel_m_s2,
            max_angular_accel_rad_s2: r.max_angular_accel_rad_s2,
        },
    };
    robot.validate().map_err(|(field, what)| err(&format!("robot.{field}"), what))?;
    let link = f.link.as_ref().map_or(LinkKind::Direct, |l| l.kind);
    let link_faults = f.link.as_ref().map_or(LinkFaults::NONE, |l| LinkFaults {
        host_to_device: Direction::faults(l.host_to_device),
        device_to_host: Direction::faults(l.device_to_host),
        retries: l.retries,
    });
    link_faults.validate().map_err(|(field, what)| err(&format!("link.{field}"), what))?;
    if link == LinkKind::Direct && !link_faults.is_none() {
        return Err(err("link.kind", "link faults need a link: serial, can or canfd"));
    }
    Ok(Scenario {
        name: f.name,
        config,
        path,
        initial_pose,
        max_duration_s: f.max_duration_s,
        stall_after_s,
        tracker,
        robot,
        link,
        link_faults,
        seed: f.seed,
        device_clock: rcm_host::session::DeviceClock::default(),
        link_key: None,
        incision_motion,
        retract_at_s,
        pause,
        tracking_gap: None,
        link_silence: None,
        supervision: rcm_host::session::Supervision::default(),
    })
}

/// Reads a scenario file.
///
/// # Errors
/// [`ScenarioError`]: the file cannot be read, or a field is wrong (named).
pub fn load(path: &FsPath) -> Result<Scenario, ScenarioError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| ScenarioError(format!("cannot read {}: {e}", path.display())))?;
    let base = path.parent().unwrap_or(FsPath::new("."));
    parse(&text, base).map_err(|e| ScenarioError(format!("{}: {e}", path.display())))
}

/// An f32 setting written as the shortest decimal that reads back to it (`0.3`, not
/// `0.30000001192092896`), with `{}` or `{:?}`.
fn short(x: f32) -> Short {
    Short(x)
}

struct Short(f32);

impl std::fmt::Display for Short {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.0)
    }
}

impl std::fmt::Debug for Short {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.0)
    }
}

/// The offset `o` from `r` whose sum `r + o` (in f64, as [`parse`] computes it) is `p`
/// exactly, per coordinate; the plain difference when no offset a few ulps from it is.
fn offset_from(r: &Vector3<f64>, p: &Vector3<f64>) -> Vector3<f64> {
    Vector3::from_fn(|i, _| {
        let d = p[i] - r[i];
        let (mut up, mut down) = (d, d);
        for _ in 0..8 {
            for o in [up, down] {
                if r[i] + o == p[i] {
                    return o;
                }
            }
            (up, down) = (up.next_up(), down.next_down());
        }
        d
    })
}

/// The scenario as a TOML file, with a comment on every field. A polyline is written
/// as a reference to its CSV file (its `source`, as it is: for a built-in, an absolute
/// path). For a file to be written somewhere, [`to_toml_at`].
#[must_use]
pub fn to_toml(s: &Scenario) -> String {
    write_toml(s, None)
}

/// As [`to_toml`], for a file to be written at `file`: a polyline's CSV is referred to
/// relative to the file's directory (when both paths are absolute, or can be made so).
#[must_use]
pub fn to_toml_at(s: &Scenario, file: &FsPath) -> String {
    write_toml(s, Some(file.parent().unwrap_or(FsPath::new("."))))
}

/// `target` relative to the directory `dir`, both made absolute and without `.` or
/// `..` first; `None` when that cannot be done (no current directory, another drive).
fn relative_to(target: &FsPath, dir: &FsPath) -> Option<PathBuf> {
    use std::path::Component;
    // The root (and on Windows the drive) first, then the names.
    let parts = |p: &FsPath| -> Option<(PathBuf, Vec<std::ffi::OsString>)> {
        let p = std::path::absolute(p).ok()?;
        let (mut anchor, mut names) = (PathBuf::new(), Vec::new());
        for c in p.components() {
            match c {
                Component::Prefix(_) | Component::RootDir => anchor.push(c.as_os_str()),
                Component::CurDir => {}
                Component::ParentDir => {
                    names.pop();
                }
                Component::Normal(n) => names.push(n.to_owned()),
            }
        }
        Some((anchor, names))
    };
    let ((ta, t), (da, d)) = (parts(target)?, parts(dir)?);
    if ta != da {
        return None;
    }
    let common = t.iter().zip(&d).take_while(|(a, b)| a == b).count();
    let mut rel: PathBuf = std::iter::repeat_n("..", d.len() - common).collect();
    rel.extend(&t[common..]);
    Some(rel)
}

fn write_toml(s: &Scenario, dir: Option<&FsPath>) -> String {
    let c = &s.config;
    let q = s.initial_pose.orientation_world.quaternion();
    let p = s.initial_pose.position_world_m;
    let r = c.incision_point_world_m;
    let mut out = String::new();
    let mut line = |l: String| {
        out.push_str(&l);
        out.push('\n');
    };
    line("# RCM path-following scenario (host-sim). SI units: m, s, rad.".into());
    line("# Frames: world = robot base; E = end-effector, tool axis +y, tip at E + tool_length_m * y;".into());
    line("# insertion frame = origin at R, axes of E when insertion begins (the path is given in it).".into());
    line(format!("name = {:?}", s.name));
    line(format!("seed = {}                 # seed of the tracker's noise", s.seed));
    line(format!("max_duration_s = {:?}     # the run stops after this much simulated time, s", s.max_duration_s));
    line(format!(
        "stall_after_s = {:?}     # the run ends as stalled after this long without progress, s",
        s.stall_after_s
    ));
    if let Some((at, d)) = s.pause {
        line(format!("pause_at_s = {at:?}   # Stop then, and Start again pause_duration_s later, s"));
        line(format!("pause_duration_s = {d:?}"));
    }
    match s.retract_at_s {
        Some(t) => line(format!("retract_at_s = {t:?}   # ask for the retraction then (or at the end of the path), s")),
        None => line("# retract_at_s absent: the run ends at the end of the path (no retraction)".into()),
    }
    line(String::new());
    line("[geometry]".into());
    line(format!("incision_point_m = [{:?}, {:?}, {:?}]   # R, world frame, m", short(r.x), short(r.y), short(r.z)));
    line(format!("tool_length_m = {:?}                      # E to the tip along +y of E, m", short(c.tool_length_m)));
    line(String::new());
    // Relative to R, so that an edited R takes the start with it; the offset is the one
    // that gives E's start bit for bit (R + offset, R as the file reads it: the f64 of
    // the decimal written).
    let r_read = Vector3::from_fn(|i, _| format!("{:?}", short(r[i])).parse::<f64>().unwrap_or(f64::from(r[i])));
    let o = offset_from(&r_read, &p);
    line("[initial_pose]   # E's start: offset_from_incision_m (moves with R) or position_m (world, fixed)".into());
    line(format!("offset_from_incision_m = [{:?}, {:?}, {:?}]   # E - R, world axes, m", o.x, o.y, o.z));
    line(format!("orientation_wxyz = [{:?}, {:?}, {:?}, {:?}]   # world <- E, unit quaternion", q.w, q.i, q.j, q.k));
    line(String::new());
    line("[path]   # insertion frame, m; it starts at R = (0, 0, 0) and goes into +y".into());
    match &s.path {
        PathSpec::LineHelix(pp) => {
            line("kind = \"line-helix\"   # or \"polyline\" (file = \"points.csv\") or \"waypoints\"".into());
            line(format!("line_length_m = {:?}    # straight part from R along +y", short(pp.line_length_m)));
            line(format!("helix_radius_m = {:?}", short(pp.helix_radius_m)));
            line(format!("helix_pitch_m = {:?}    # advance along +y per turn", short(pp.helix_pitch_m)));
            line(format!("helix_turns = {:?}", short(pp.helix_turns)));
            line(format!("sample_step_m = {:?}    # arc length between the path's points", short(pp.sample_step_m)));
        }
        PathSpec::Polyline { source, .. } => {
            line("kind = \"polyline\"".into());
            match dir.and_then(|d| relative_to(FsPath::new(source), d)) {
                Some(rel) => line(format!(
                    "file = {:?}   # CSV: x,y,z per line, m; relative to this file's directory",
                    rel.display().to_string()
                )),
                None => line(format!(
                    "file = {source:?}   # CSV: x,y,z per line, m; a relative name is read from this file's directory"
                )),
            }
        }
        PathSpec::Waypoints { waypoints_m, step_m } => {
            line("kind = \"waypoints\"   # a smooth (centripetal Catmull-Rom) curve through them".into());
            let pts: Vec<String> = waypoints_m.iter().map(|w| format!("[{:?}, {:?}, {:?}]", w.x, w.y, w.z)).collect();
            line(format!("waypoints_m = [{}]", pts.join(", ")));
            line(format!("step_m = {step_m:?}   # arc length between the path's points"));
        }
    }
    line(String::new());
    line("[controller]".into());
    let method = c.method.name();
    line(format!("method = \"{method}\"   # \"precise\" (ours) or \"paper\" (the paper's laws, errata fixed)"));
    let shape = c.path_shape.name();
    line(format!(
        "path_shape = \"{shape}\"   # precise method: \"smooth\" curve through the points or \"polyline\" (paper: always polyline)"
    ));
    line(format!("lambda_per_s = {:?}   # alignment gain, 1/s; lambda * Ts < 2", short(c.lambda_per_s)));
    line(format!("gamma = {:?}          # approach gain (rate lambda * gamma)", short(c.gamma)));
    line(format!("beta_per_s = {:?}     # path-distance gain, 1/s, in (-2/Ts, 0)", short(c.beta_per_s)));
    line(format!("v_tissue_m_s = {:?}   # tip speed along the path, m/s", short(c.v_tissue_m_s)));
    line(format!("period_s = {:?}       # control period Ts, s", short(c.period_s)));
    line(format!(
        "phase_switch_tolerance_m = {:?}   # approach ends at |TR| below this, m",
        short(c.phase_switch_tolerance_m)
    ));
    line(format!("max_linear_speed_m_s = {:?}", short(c.max_linear_speed_m_s)));
    line(format!("max_angular_speed_rad_s = {:?}", short(c.max_angular_speed_rad_s)));
    line(format!("min_lever_arm_m = {:?}   # no tool rotation while |TR| is below this, m", short(c.min_lever_arm_m)));
    line(format!(
        "retract_speed_m_s = {}   # retraction: tip back along the path, then E along the axis, m/s",
        short(c.retract_speed_m_s)
    ));
    line(format!(
        "retract_clearance_m = {}   # retraction ends with the tip this far outside R, m",
        short(c.retract_clearance_m)
    ));
    line(format!(
        "resume_tolerance_m = {}   # a paused insertion resumes only within this of the path and of R, m",
        short(c.resume_tolerance_m)
    ));
    match &c.estimator {
        Some(e) => {
            line(String::new());
            line(
                "[controller.estimator]   # predict by the commanded twist, correct by a fraction of each measurement"
                    .into(),
            );
            line(format!(
                "gain = {:?}                # fraction of each measurement's innovation, (0, 1]",
                short(e.gain)
            ));
            line(format!(
                "gate_position_m = {:?}     # a measurement further off is an outlier, m",
                short(e.gate_position_m)
            ));
            line(format!(
                "gate_rotation_rad = {:?}   # a measurement turned further is an outlier, rad",
                short(e.gate_rotation_rad)
            ));
            line(format!(
                "max_prediction_s = {:?}    # longest time without an accepted measurement, s",
                short(e.max_prediction_s)
            ));
            line(format!(
                "robot_latency_s = {:?}    # the robot's command latency the prediction assumes, s (default: [robot]'s)",
                short(e.robot_latency_s)
            ));
            line(format!(
                "robot_lag_s = {:?}    # the robot's lag time constant the prediction assumes, s (default: [robot]'s)",
                short(e.robot_lag_s)
            ));
        }
        None => line("# [controller.estimator] (absent: each measured pose is used as it is)".into()),
    }
    if let Some(i) = &c.incision {
        line(String::new());
        line("[controller.incision]   # follow a moving R: filter its observations, predict, feed forward".into());
        line(format!("predict = {}   # false: the newest observation as it is, no feed-forward", i.predict));
        line(format!(
            "observation_noise_m = {}   # RMS of each coordinate of an observation, m",
            short(i.observation_noise_m)
        ));
        line(format!("jerk_rms_m_s3 = {}   # RMS jerk of R the filter allows for, m/s^3", short(i.jerk_rms_m_s3)));
        line(format!(
            "max_prediction_s = {}   # longest time without an accepted observation of R, s",
            short(i.max_prediction_s)
        ));
    }
    line(String::new());
    let t = &s.tracker;
    if *t == TrackerModel::IDEAL {
        line("# [tracker] absent: exact measurement at each control instant (rate_hz, latency_s,".into());
        line("# position_noise_rms_m, orientation_noise_rms_rad, dropout_probability, dropout_max_samples,".into());
        line("# outlier_probability, outlier_offset_m).".into());
    } else {
        line("[tracker]".into());
        match t.rate_hz {
            Some(hz) => line(format!(
                "rate_hz = {hz:?}                     # samples per second (absent: one per control period)"
            )),
            None => line("# rate_hz absent: one sample per control period".into()),
        }
        line(format!("latency_s = {:?}                  # acquisition to arrival, s", t.latency_s));
        line(format!("position_noise_rms_m = {:?}       # RMS of the 3D position error, m", t.position_noise_rms_m));
        line(format!(
            "orientation_noise_rms_rad = {:?}  # RMS of the 3D rotation error, rad",
            t.orientation_noise_rms_rad
        ));
        line(format!("dropout_probability = {:?}        # chance a dropout starts at a sample", t.dropout_probability));
        line(format!(
            "dropout_max_samples = {}          # a dropout loses 1 to this many samples",
            t.dropout_max_samples
        ));
        line(format!("outlier_probability = {:?}        # chance a sample is an outlier", t.outlier_probability));
        line(format!("outlier_offset_m = {:?}           # an outlier's position error, m", t.outlier_offset_m));
    }
    line(String::new());
    let rb = &s.robot;
    if rb.is_ideal() {
        line("# [robot] absent: executes every twist exactly and at once (command_latency_s,".into());
        line("# lag_time_constant_s, max_linear_speed_m_s, max_angular_speed_rad_s, max_linear_accel_m_s2,".into());
        line("# max_angular_accel_rad_s2).".into());
    } else {
        line("[robot]".into());
        line(format!("command_latency_s = {:?}     # command to effect, s", rb.command_latency_s));
        line(format!(
            "lag_time_constant_s = {:?}   # first-order lag of the executed twist, s",
            rb.lag_time_constant_s
        ));
        let opt = |name: &str, v: Option<f64>, unit: &str| match v {
            Some(v) => format!("{name} = {v:?}   # {unit}"),
            None => format!("# {name} absent: no limit ({unit})"),
        };
        line(opt("max_linear_speed_m_s", rb.max_linear_speed_m_s, "m/s"));
        line(opt("max_angular_speed_rad_s", rb.max_angular_speed_rad_s, "rad/s"));
        line(opt("max_linear_accel_m_s2", rb.max_linear_accel_m_s2, "m/s^2"));
        line(opt("max_angular_accel_rad_s2", rb.max_angular_accel_rad_s2, "rad/s^2"));
    }
    if let Some(m) = &s.incision_motion {
        line(String::new());
        line(
            "[incision_motion]   # R(t) = R + amplitude * sin(2 pi frequency t + phase) per axis (+ a recorded file)"
                .into(),
        );
        let v3 = |v: [f64; 3]| format!("[{:?}, {:?}, {:?}]", v[0], v[1], v[2]);
        line(format!("amplitude_m = {}   # per world axis, m", v3(m.amplitude_m)));
        line(format!("frequency_hz = {}   # per world axis, Hz", v3(m.frequency_hz)));
        line(format!("phase_rad = {}   # per world axis, rad", v3(m.phase_rad)));
        match &m.trajectory_source {
            Some(f) => line(format!("file = {f:?}   # CSV t_s,x_m,y_m,z_m of offsets from R; relative to this file")),
            None => line("# file absent: no recorded trajectory (CSV t_s,x_m,y_m,z_m of offsets from R)".into()),
        }
        line(format!(
            "observation_noise_rms_m = {:?}   # RMS of the 3D error of the tracker's observation of R, m",
            m.observation_noise_rms_m
        ));
        line(format!("latency_s = {:?}   # the observation's latency, s (at least the tracker's)", m.latency_s));
    }
    line(String::new());
    line("[link]".into());
    line(format!(
        "kind = \"{}\"   # \"direct\" (in process), \"serial\", \"can\" or \"canfd\" (the firmware behind a virtual link)",
        s.link.name()
    ));
    let lf = &s.link_faults;
    line(format!("retries = {}   # times the host re-sends a request that got no final reply", lf.retries));
    for (name, d) in [("host_to_device", &lf.host_to_device), ("device_to_host", &lf.device_to_host)] {
        line(String::new());
        line(format!("[link.{name}]   # faults on every message of this direction (not for direct)"));
        line(format!("loss_probability = {:?}        # chance a message is lost", d.loss_probability));
        line(format!(
            "corrupt_probability = {:?}     # chance a message arrives with a bit flipped (CAN: dropped by the controller's CRC)",
            d.corrupt_probability
        ));
        line(format!("duplicate_probability = {:?}   # chance a message arrives twice", d.duplicate_probability));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_built_in_round_trips_through_its_file() {
        for name in crate::scenarios::scenario::BUILT_IN {
            let s = Scenario::built_in(name).unwrap();
            let text = to_toml(&s);
            let back = parse(&text, FsPath::new(".")).unwrap_or_else(|e| panic!("{name}: {e}\n{text}"));
            assert_eq!(back, s, "{name}");
        }
    }

    fn paper_with(from: &str, to: &str) -> Result<Scenario, ScenarioError> {
        let text = to_toml(&Scenario::paper());
        assert!(text.contains(from), "{from}");
        parse(&text.replacen(from, to, 1), FsPath::new("."))
    }

    #[test]
    fn a_bad_field_is_named() {
        let msg = |r: Result<Scenario, ScenarioError>| r.unwrap_err().to_string();
        let m = msg(paper_with("beta_per_s = -10.0", "beta_per_s = \"fast\""));
        assert!(m.contains("beta_per_s") && m.contains("invalid type"), "{m}");
        let m = msg(paper_with("beta_per_s = -10.0", "beta_per_s = 5.0"));
        assert!(m.starts_with("controller.beta_per_s:"), "{m}");
        let m = msg(paper_with("beta_per_s = -10.0", "beta_per_sec = -10.0"));
        assert!(m.contains("unknown field `beta_per_sec`"), "{m}");
        let m = msg(paper_with("gamma = 0.3", "# gamma"));
        assert!(m.contains("missing field `gamma`"), "{m}");
        let m = msg(paper_with("tool_length_m = 0.2", "tool_length_m = -0.2"));
        assert!(m.starts_with("geometry.tool_length_m:"), "{m}");
        let m = msg(paper_with("kind = \"line-helix\"", "kind = \"spiral\""));
        assert!(m.contains("spiral"), "{m}");
        let m = msg(paper_with("[link]", "[tracker]\nlatency_s = -1.0\n[link]"));
        assert!(m.starts_with("tracker.latency_s:"), "{m}");
        let m = msg(paper_with("[link]", "[robot]\nmax_linear_speed_m_s = 0.0\n[link]"));
        assert!(m.starts_with("robot.max_linear_speed_m_s:"), "{m}");
        let m = msg(paper_with("orientation_wxyz = [", "orientation_wxyz = [2.0, "));
        assert!(m.contains("initial_pose.orientation_wxyz"), "{m}");
        let m = msg(paper_with("loss_probability = 0.0", "loss_probability = 0.1"));
        assert!(m.starts_with("link.kind: link faults need a link"), "{m}");
        let m = msg(paper_with("loss_probability = 0.0", "loss_probability = 1.5"));
        assert!(m.starts_with("link.host_to_device.loss_probability:"), "{m}");
        let m = msg(paper_with("duplicate_probability = 0.0", "duplicate_probability = -0.1"));
        assert!(m.starts_with("link.host_to_device.duplicate_probability:"), "{m}");
        let m = msg(paper_with("[link.device_to_host]", "[link.device_to_host]\ndelay_s = 1.0"));
        assert!(m.contains("unknown field `delay_s`"), "{m}");
        for (from, to, named) in [
            ("sample_step_m = 0.0005", "sample_step_m = 0.0", "path.sample_step_m: must lie in"),
            ("sample_step_m = 0.0005", "sample_step_m = -0.0005", "path.sample_step_m: must lie in"),
            ("sample_step_m = 0.0005", "sample_step_m = 0.00001", "path.sample_step_m: gives about"),
            ("helix_turns = 3.0", "helix_turns = -3.0", "path.helix_turns: must lie in"),
            ("helix_turns = 3.0", "helix_turns = nan", "path.helix_turns: must lie in"),
            ("line_length_m = 0.015", "line_length_m = -0.015", "path.line_length_m: must lie in"),
            ("helix_radius_m = 0.005", "helix_radius_m = 1e30", "path.helix_radius_m: must lie in"),
            ("helix_pitch_m = 0.002", "helix_pitch_m = -1.0", "path.helix_pitch_m: must lie in"),
        ] {
            let text = to_toml(&Scenario::paper());
            assert_eq!(text.matches(from).count(), 1, "{from}");
            let m = msg(paper_with(from, to));
            assert!(m.starts_with(named), "{to}: {m}");
        }
    }

    #[test]
    fn a_polyline_file_is_read_relative_to_the_scenario() {
        let dir = std::env::temp_dir().join(format!("rcm-scenario-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("p.csv"), "0,0,0\n0,0.01,0\n0.001,0.02,0\n").unwrap();
        let text = to_toml(&Scenario::paper());
        let start = text.find("kind = \"line-helix\"").unwrap();
        let end = text.find("[controller]").unwrap();
        let edited = format!("{}kind = \"polyline\"\nfile = \"p.csv\"\n\n{}", &text[..start], &text[end..]);
        let s = load_text(&edited, &dir).unwrap();
        assert_eq!(s.path.points().unwrap().len(), 3);
        let missing = load_text(&edited.replace("p.csv", "nope.csv"), &dir).unwrap_err().to_string();
        assert!(missing.starts_with("path.file:") && missing.contains("nope.csv"), "{missing}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The printed start pose follows an edited R: E − R stays what it was (it used to
    /// be written as an absolute position, which stayed behind).
    #[test]
    fn the_printed_start_follows_an_edited_incision_point() {
        let s = Scenario::paper();
        let text = to_toml(&s);
        let from = "incision_point_m = [0.45, 0.05, 0.1]";
        assert_eq!(text.matches(from).count(), 1, "{text}");
        let moved = parse(&text.replacen(from, "incision_point_m = [0.46, 0.04, 0.12]", 1), FsPath::new(".")).unwrap();
        let (r0, r1) = (s.incision_point(), moved.incision_point());
        assert!((r1 - r0 - Vector3::new(0.01, -0.01, 0.02)).norm() < 1e-7, "{r0} {r1}");
        let (e0, e1) = (s.initial_pose.position_world_m, moved.initial_pose.position_world_m);
        assert!((e1 - e0 - Vector3::new(0.01, -0.01, 0.02)).norm() < 1e-12, "E moved by {}", e1 - e0);
        assert_eq!(moved.initial_pose.orientation_world, s.initial_pose.orientation_world);
    }

    /// `position_m` (world) still reads, instead of the offset and never with it.
    #[test]
    fn the_start_is_an_offset_from_r_or_a_world_position() {
        let s = Scenario::paper();
        let text = to_toml(&s);
        let start = text.find("offset_from_incision_m = ").unwrap();
        let end = start + text[start..].find('\n').unwrap();
        let p = s.initial_pose.position_world_m;
        let world = format!("position_m = [{:?}, {:?}, {:?}]", p.x, p.y, p.z);
        let absolute = format!("{}{world}{}", &text[..start], &text[end..]);
        assert_eq!(parse(&absolute, FsPath::new(".")).unwrap(), s);
        let both = format!("{}{world}\n{}", &text[..start], &text[start..]);
        let m = parse(&both, FsPath::new(".")).unwrap_err().to_string();
        assert!(m.starts_with("initial_pose:") && m.contains("not both"), "{m}");
        let neither = format!("{}{}", &text[..start], &text[end + 1..]);
        let m = parse(&neither, FsPath::new(".")).unwrap_err().to_string();
        assert!(m.starts_with("initial_pose:") && m.contains("missing"), "{m}");
        let nan = text.replacen("offset_from_incision_m = [", "offset_from_incision_m = [nan, ", 1);
        let nan = nan.replacen(", 0.24458742577973536]", "]", 1);
        let m = parse(&nan, FsPath::new(".")).unwrap_err().to_string();
        assert!(m.starts_with("initial_pose.offset_from_incision_m:"), "{m}");
    }

    /// A polyline printed for a file names its CSV relative to that file's directory (it
    /// used to be the build machine's absolute path under a comment saying "relative to
    /// this file"), and the file reads back to the same points from where it is.
    #[test]
    fn a_printed_polyline_is_relative_to_the_file() {
        let s = Scenario::built_in("polyline").unwrap();
        let dir = std::env::temp_dir().join(format!("rcm-print-{}", std::process::id())).join("sub");
        std::fs::create_dir_all(&dir).unwrap();
        let text = to_toml_at(&s, &dir.join("mine.toml"));
        let line = text.lines().find(|l| l.starts_with("file = ")).unwrap();
        let name: String = line["file = ".len()..].split('"').nth(1).unwrap().into();
        assert!(FsPath::new(&name).is_relative() && name.ends_with("polyline.csv"), "{line}");
        assert!(line.contains("relative to this file's directory"), "{line}");
        let back = parse(&text, &dir).unwrap();
        assert_eq!(back.path.points().unwrap(), s.path.points().unwrap());
        // To stdout, where the file will be is not known: the path as it is, and a
        // comment that says how a relative one would be read.
        let line = to_toml(&s).lines().find(|l| l.starts_with("file = ")).unwrap().to_owned();
        assert!(line.contains("a relative name is read from this file's directory"), "{line}");
        assert!(
            relative_to(FsPath::new("/a/b/c.csv"), FsPath::new("/a/d/./e/..")).unwrap() == FsPath::new("../b/c.csv")
        );
        std::fs::remove_dir_all(dir.parent().unwrap()).unwrap();
    }

    fn load_text(text: &str, dir: &FsPath) -> Result<Scenario, ScenarioError> {
        parse(text, dir)
    }
}
