//! Paths and configurations: arbitrary points into `Path::from_points`,
//! `Controller::new`/`load`/`set_config`, arbitrary numbers into `Config::validate` and
//! `firmware::wire::configure`, then control steps on poses near the paper's scenario.
//!
//! Checks, besides "never panics":
//! - `Path::from_points` and `Path::check_points` agree; a path that builds has the
//!   points it was given, finite positive segment lengths and a finite total length;
//! - a configuration that validates is finite and inside the ranges docs/PROTOCOL.md
//!   lists (λ, γ ∈ [1e-3, 100], β ∈ [−1e4, −1e-3] ∩ (−2/Ts, 0), …);
//! - `wire::configure` accepts exactly what `Config::validate` and the supervisor ranges
//!   accept, names the same error, and `configure_message` inverts it;
//! - `Controller::load` accepts exactly what validate + check_points + the window check
//!   accept, and on an error changes nothing (path, configuration, phase);
//! - every step that returns `Ok` gives a finite twist within the configured speed
//!   limits and finite telemetry; the phase never goes back to the approach; in `Done`
//!   the twist is zero.
#![no_main]

use arbitrary::Arbitrary;
use controller_core::{Config, Controller, ControllerError, EstimatorConfig, Method, Path, Phase, Pose};
use firmware::wire::{self, Supervision};
use libfuzzer_sys::fuzz_target;
use nalgebra::Vector3;
use protocol::Mode;
use rcm_fuzz::{aligned_pose, paper_initial_pose, straight_path, within_limit};

const N: usize = 16;

/// `RCM_FUZZ_TRACE=1`: print what each step returned (to read what an input does).
fn trace() -> bool {
    static TRACE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *TRACE.get_or_init(|| std::env::var_os("RCM_FUZZ_TRACE").is_some_and(|v| v == "1"))
}

/// A number: the default, the default scaled by 2^(k/8), or any bits.
#[derive(Arbitrary, Debug, Clone, Copy)]
enum Num {
    Default,
    Scale(i8),
    Raw(f32),
}

impl Num {
    fn of(self, default: f32) -> f32 {
        match self {
            Self::Default => default,
            Self::Scale(k) => default * 2f32.powf(f32::from(k) / 8.0),
            Self::Raw(x) => x,
        }
    }
}

#[derive(Arbitrary, Debug)]
struct ConfigIn {
    paper: bool,
    fields: [Num; 13],
    estimator: Option<[Num; 4]>,
}

#[derive(Arbitrary, Debug)]
struct SupIn {
    rcm: Num,
    pose_timeout_us: Option<u32>,
    link_timeout_us: Option<u32>,
    free_running: bool,
    telemetry_every: u16,
}

#[derive(Arbitrary, Debug)]
enum PointsIn {
    Straight { n: u8, spacing: Num, bend: Num },
    Jittered { n: u8, spacing: Num, jitter: Vec<[i8; 3]> },
    Raw(Vec<[f32; 3]>),
}

#[derive(Arbitrary, Debug)]
enum PoseSrc {
    Initial,
    Aligned { depth: i16, tilt: i8 },
    Raw { position: [f32; 3], q: [f32; 4] },
}

#[derive(Arbitrary, Debug)]
struct PoseIn {
    src: PoseSrc,
    /// Position offsets (10 µm each) and quaternion offsets (1e-3 each, renormalised).
    jitter: Option<[i8; 7]>,
    dt_us: u32,
    age_us: u32,
}

#[derive(Arbitrary, Debug)]
struct Input {
    config: ConfigIn,
    sup: SupIn,
    points: PointsIn,
    poses: Vec<PoseIn>,
    /// Replace the configuration half-way (`set_config`) with this one.
    second: Option<ConfigIn>,
}

fn build_config(c: &ConfigIn) -> Config {
    let d = Config::default();
    let f = |i: usize, x: f32| c.fields[i].of(x);
    let e = EstimatorConfig::OPTICAL_TRACKER;
    Config {
        method: if c.paper { Method::Paper } else { Method::Precise },
        lambda_per_s: f(0, d.lambda_per_s),
        gamma: f(1, d.gamma),
        beta_per_s: f(2, d.beta_per_s),
        v_tissue_m_s: f(3, d.v_tissue_m_s),
        period_s: f(4, d.period_s),
        tool_length_m: f(5, d.tool_length_m),
        incision_point_world_m: Vector3::new(
            f(6, d.incision_point_world_m.x),
            f(7, d.incision_point_world_m.y),
            f(8, d.incision_point_world_m.z),
        ),
        phase_switch_tolerance_m: f(9, d.phase_switch_tolerance_m),
        max_linear_speed_m_s: f(10, d.max_linear_speed_m_s),
        max_angular_speed_rad_s: f(11, d.max_angular_speed_rad_s),
        min_lever_arm_m: f(12, d.min_lever_arm_m),
        estimator: c.estimator.map(|n| EstimatorConfig {
            gain: n[0].of(e.gain),
            gate_position_m: n[1].of(e.gate_position_m),
            gate_rotation_rad: n[2].of(e.gate_rotation_rad),
            max_prediction_s: n[3].of(e.max_prediction_s),
            ..e
        }),
        path_shape: d.path_shape,
        incision: None,
        retract_speed_m_s: d.retract_speed_m_s,
        retract_clearance_m: d.retract_clearance_m,
        resume_tolerance_m: d.resume_tolerance_m,
    }
}

fn build_points(p: &PointsIn) -> Vec<Vector3<f32>> {
    let raw: Vec<[f32; 3]> = match p {
        PointsIn::Straight { n, spacing, bend } => straight_path(usize::from(*n % 24), spacing.of(5e-4), bend.of(0.0)),
        PointsIn::Jittered { n, spacing, jitter } => {
            let mut pts = straight_path(usize::from(*n % 24), spacing.of(5e-4), 0.0);
            for (p, j) in pts.iter_mut().zip(jitter) {
                for k in 0..3 {
                    p[k] += f32::from(j[k]) * 1e-5;
                }
            }
            pts
        }
        PointsIn::Raw(v) => v.iter().take(24).copied().collect(),
    };
    raw.into_iter().map(Vector3::from).collect()
}

fn in_range(x: f32, lo: f32, hi: f32) -> bool {
    (lo..=hi).contains(&x)
}

/// The ranges docs/PROTOCOL.md gives for a valid configuration.
fn check_documented_ranges(c: &Config) {
    let ts = c.period_s;
    assert!(in_range(c.lambda_per_s, 1e-3, 100.0), "λ {}", c.lambda_per_s);
    assert!(in_range(c.gamma, 1e-3, 100.0), "γ {}", c.gamma);
    assert!(
        in_range(c.beta_per_s, -1e4, -1e-3) && c.beta_per_s > -2.0 / ts && c.beta_per_s < 0.0,
        "β {}",
        c.beta_per_s
    );
    assert!(in_range(c.v_tissue_m_s, 1e-6, 0.1), "v_tissue {}", c.v_tissue_m_s);
    assert!(in_range(ts, 1e-4, 1.0), "Ts {ts}");
    assert!(in_range(c.tool_length_m, 1e-3, 2.0), "tool {}", c.tool_length_m);
    assert!(c.incision_point_world_m.iter().all(|x| in_range(*x, -10.0, 10.0)), "R {:?}", c.incision_point_world_m);
    assert!(in_range(c.phase_switch_tolerance_m, 1e-7, 0.01), "tol {}", c.phase_switch_tolerance_m);
    assert!(in_range(c.max_linear_speed_m_s, 1e-6, 1.0), "vmax {}", c.max_linear_speed_m_s);
    assert!(in_range(c.max_angular_speed_rad_s, 1e-6, 10.0), "wmax {}", c.max_angular_speed_rad_s);
    assert!(in_range(c.min_lever_arm_m, 0.0, 0.05), "lever {}", c.min_lever_arm_m);
    // λ·Ts < 2 and λγ·Ts < 2, as the code computes them (against 2/Ts).
    assert!(
        c.lambda_per_s < 2.0 / ts && c.lambda_per_s * c.gamma < 2.0 / ts,
        "λ {} γ {} Ts {ts}",
        c.lambda_per_s,
        c.gamma
    );
    assert!(c.phase_switch_tolerance_m < c.tool_length_m && c.min_lever_arm_m < c.tool_length_m);
    if let Some(e) = &c.estimator {
        assert!(e.gain > 0.0 && e.gain <= 1.0, "gain {}", e.gain);
        assert!(in_range(e.gate_position_m, 1e-6, 0.1), "gate {}", e.gate_position_m);
        assert!(in_range(e.gate_rotation_rad, 1e-6, 1.0), "gate {}", e.gate_rotation_rad);
        assert!(in_range(e.max_prediction_s, ts, 10.0), "prediction {}", e.max_prediction_s);
    }
}

fn build_pose(p: &PoseIn) -> Option<Pose> {
    let (mut position, mut q) = match p.src {
        PoseSrc::Initial => paper_initial_pose(),
        PoseSrc::Aligned { depth, tilt } => aligned_pose(f32::from(depth) * 1e-5, f32::from(tilt) * 1e-3),
        PoseSrc::Raw { position, q } => (position, q),
    };
    if let Some(j) = p.jitter {
        for k in 0..3 {
            position[k] += f32::from(j[k]) * 1e-5;
        }
        for k in 0..4 {
            q[k] += f32::from(j[3 + k]) * 1e-3;
        }
        let n = (q.iter().map(|x| x * x).sum::<f32>()).sqrt();
        if n > 0.0 {
            q.iter_mut().for_each(|x| *x /= n);
        }
    }
    let pose = Pose::from_raw(position, q).ok()?;
    assert!(pose.position_world_m.iter().all(|x| x.is_finite()));
    Some(pose)
}

fn step_all(ctl: &mut Controller<N>, poses: &[PoseIn], t: &mut u64) {
    let c = *ctl.config();
    let len = ctl.path().length_m();
    let mut left_approach = ctl.phase() != Phase::Approach;
    for p in poses {
        *t = t.saturating_add(u64::from(p.dt_us));
        let Some(pose) = build_pose(p) else { continue };
        let result = ctl.step_measured(&pose, *t, p.age_us);
        if trace() {
            eprintln!("step at {t}: {:?}", result.as_ref().map(|o| (o.phase, o.twist_ee)));
        }
        let Ok(o) = result else { continue };
        let tw = &o.twist_ee;
        assert!(tw.is_finite(), "non-finite twist {tw:?}");
        assert!(
            within_limit(tw.v_ee.norm(), c.max_linear_speed_m_s),
            "v {} > {}",
            tw.v_ee.norm(),
            c.max_linear_speed_m_s
        );
        assert!(
            within_limit(tw.w_ee.norm(), c.max_angular_speed_rad_s),
            "w {} > {}",
            tw.w_ee.norm(),
            c.max_angular_speed_rad_s
        );
        let tm = &o.telemetry;
        assert!(tm.e1.iter().chain(tm.e2_m.iter()).all(|x| x.is_finite()), "{tm:?}");
        assert!(tm.rcm_error_m.is_finite() && tm.rcm_error_m >= 0.0, "{tm:?}");
        assert!(tm.path_error_m.is_finite() && tm.arc_length_m.is_finite(), "{tm:?}");
        assert!(
            tm.arc_length_m >= 0.0 && tm.arc_length_m <= len * (1.0 + 1e-5) + 1e-6,
            "s {} of {len}",
            tm.arc_length_m
        );
        if left_approach {
            assert_ne!(o.phase, Phase::Approach, "back to the approach without a restart");
        }
        left_approach |= o.phase != Phase::Approach;
        if o.phase == Phase::Done {
            assert_eq!(*tw, controller_core::Twist::ZERO, "a twist in Done");
        }
        assert_eq!(o.phase, ctl.phase());
    }
}

fuzz_target!(|input: Input| {
    let config = build_config(&input.config);
    let points = build_points(&input.points);

    // Config::validate and the documented ranges.
    let valid = config.validate();
    if valid.is_ok() {
        check_documented_ranges(&config);
    }

    // wire::configure against validate, and its inverse.
    let sup = Supervision {
        rcm_fault_limit_m: input.sup.rcm.of(1e-3),
        pose_timeout_us: input.sup.pose_timeout_us.unwrap_or(1_000_000),
        link_timeout_us: input.sup.link_timeout_us.unwrap_or(1_000_000),
        mode: if input.sup.free_running { Mode::FreeRunning } else { Mode::Lockstep },
        telemetry_every: input.sup.telemetry_every,
        failsafe: protocol::Failsafe::DEFAULT,
    };
    let msg = wire::configure_message(&config, &sup);
    match (wire::configure(&msg), valid) {
        (Ok((c, s)), Ok(())) => {
            assert_eq!(c, config);
            assert_eq!(s, sup);
            assert_eq!(wire::configure_message(&c, &s), msg);
            assert!(in_range(s.rcm_fault_limit_m, 1e-6, 0.01));
            assert!(in_range(s.pose_timeout_us as f32, 1e3, 1e7) && in_range(s.link_timeout_us as f32, 1e3, 1e7));
        }
        (Ok(_), Err(e)) => panic!("wire::configure accepted a configuration validate refuses: {e:?}"),
        (Err(r), Err(e)) => assert_eq!(r, wire::config_error(e)),
        (Err(r), Ok(())) => assert!(
            matches!(
                r,
                protocol::NackReason::InvalidConfig {
                    field: protocol::ConfigField::RcmFaultLimit
                        | protocol::ConfigField::PoseTimeout
                        | protocol::ConfigField::LinkTimeout,
                    ..
                }
            ),
            "wire::configure refused a valid controller configuration: {r:?}"
        ),
    }

    // Path::from_points and check_points.
    let checked = Path::<N>::check_points(&points);
    let path = Path::<N>::from_points(&points);
    match (&path, &checked) {
        (Ok(p), Ok(shortest)) => {
            assert_eq!(p.len(), points.len());
            assert!(p.points().eq(points.iter().copied()), "the path's points differ from its input");
            assert!(p.length_m().is_finite() && p.length_m() > 0.0, "length {}", p.length_m());
            assert!(shortest.is_finite() && *shortest >= controller_core::path::MIN_SEGMENT_LENGTH_M);
            assert_eq!(*shortest, p.shortest_inner_segment_m());
            assert_eq!(p.start(), points[0]);
            assert_eq!(p.end(), points[points.len() - 1]);
        }
        (Err(a), Err(b)) => assert_eq!(a, b),
        _ => panic!("from_points {path:?} and check_points {checked:?} disagree"),
    }

    // Controller::new, then steps.
    let mut t = 0u64;
    if let Ok(p) = path.clone() {
        let made = Controller::<N>::new(config, p.clone());
        let check = Controller::<N>::check(&config, &p);
        assert_eq!(made.is_ok(), check.is_ok(), "new and check disagree: {check:?}");
        if let Ok(mut ctl) = made {
            assert!(valid.is_ok());
            let half = input.poses.len() / 2;
            step_all(&mut ctl, &input.poses[..half], &mut t);
            if let Some(second) = &input.second {
                let c2 = build_config(second);
                let before = (*ctl.config(), ctl.phase());
                match ctl.set_config(c2) {
                    Ok(()) => {
                        assert!(c2.validate().is_ok());
                        assert_eq!(*ctl.config(), c2);
                        assert_eq!(ctl.phase(), Phase::Approach);
                    }
                    Err(_) => {
                        assert_eq!((*ctl.config(), ctl.phase()), before, "a refused set_config changed the controller")
                    }
                }
            }
            step_all(&mut ctl, &input.poses[half..], &mut t);
        }
    }

    // Controller::load into a controller holding the default path: all or nothing.
    let mut ctl = Controller::<N>::unarmed();
    let default_points: Vec<Vector3<f32>> = straight_path(8, 5e-4, 0.0).into_iter().map(Vector3::from).collect();
    if let Err(e) = ctl.load(Config::default(), &default_points) {
        panic!("the default configuration and path were refused: {e:?}");
    }
    let before_path = ctl.path().clone();
    let loaded = ctl.load(config, &points);
    let expected_ok =
        valid.is_ok() && checked.is_ok() && path.as_ref().is_ok_and(|p| Controller::<N>::check(&config, p).is_ok());
    assert_eq!(loaded.is_ok(), expected_ok, "load gave {loaded:?}");
    match loaded {
        Ok(()) => {
            assert_eq!(*ctl.config(), config);
            assert!(ctl.path().points().eq(points.iter().copied()));
            assert_eq!(ctl.phase(), Phase::Approach);
            step_all(&mut ctl, &input.poses, &mut t);
        }
        Err(e) => {
            assert_eq!(*ctl.path(), before_path, "a refused load ({e:?}) changed the path");
            assert_eq!(*ctl.config(), Config::default(), "a refused load ({e:?}) changed the configuration");
            if let ControllerError::Config(ce) = e {
                assert_eq!(valid, Err(ce));
            }
        }
    }
});
