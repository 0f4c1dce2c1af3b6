//! Errata whose check is a closed-loop property (ERRATA.md items 1, 7 and 10).

use controller_core::{Config, ConfigError, Controller, ControllerError, Method, PaperPath, Phase};
use host_sim::plant::robot::{Robot, RobotPose};
use nalgebra::{Rotation3, UnitQuaternion, Vector3};

fn controller(config: Config) -> Result<Controller<512>, ControllerError> {
    Controller::new(config, PaperPath::default().build().expect("the paper path is valid"))
}

/// A pose with its tool axis along `axis` (world) and its tip `tip_to_r_m` short of R.
fn pose_towards(r: &Vector3<f64>, axis: &Vector3<f64>, tip_to_r_m: f64, tool: f64) -> RobotPose {
    let y = axis.normalize();
    let q = UnitQuaternion::rotation_between(&Vector3::y(), &y).unwrap_or_else(UnitQuaternion::identity);
    RobotPose { position_world_m: r - y * (tool + tip_to_r_m), orientation_world: q }
}

/// Erratum 7: with the tool aligned, the approach contracts ‖e2‖ by exactly
/// `1 − λγ·Ts` per period (0.991 with the paper's gains), so it takes about 70 s.
#[test]
fn erratum_7_approach_contracts_by_one_minus_lambda_gamma_ts() {
    let config = Config { method: Method::Paper, ..Config::default() };
    let mut ctl = controller(config).unwrap();
    let r = config.incision_point_world_m.cast::<f64>();
    let mut robot = Robot::new(pose_towards(&r, &Vector3::new(0.3, -0.2, -1.0), 0.06, 0.2));
    let mut previous: Option<f32> = None;
    for k in 0..200u64 {
        let out = ctl.step(&robot.pose().measured().unwrap(), k * 100_000).unwrap();
        assert_eq!(out.phase, Phase::Approach);
        let e2 = out.telemetry.e2_m.norm();
        if let Some(p) = previous {
            let ratio = e2 / p;
            assert!((ratio - (1.0 - 0.09 * 0.1)).abs() < 1e-5, "step {k}: {ratio}");
        }
        previous = Some(e2);
        robot.apply(&out.twist_ee, f64::from(config.period_s));
    }
}

/// Erratum 1: with the corrected analytic solution, ‖e1‖ decays at λ (to the sampled
/// `(1 − λ·Ts)^k`); the printed `/(yᵀ ER)` would decay at λ/‖ER‖ ≈ 4.4 λ.
#[test]
fn erratum_1_alignment_decays_at_lambda() {
    let config = Config { method: Method::Paper, ..Config::default() };
    let mut ctl = controller(config).unwrap();
    let r = config.incision_point_world_m.cast::<f64>();
    let u = Vector3::new(0.3, -0.2, -1.0).normalize();
    let tilted = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(u.cross(&Vector3::x())), 0.3) * u;
    let mut robot = Robot::new(pose_towards(&r, &tilted, 0.06, 0.2));
    // Put E at 0.26 m from R along u so that the geometry is the paper's.
    let mut start = *robot.pose();
    start.position_world_m = r - u * 0.26;
    robot = Robot::new(start);
    let mut first = None;
    let mut e1 = 0.0;
    for k in 0..100u64 {
        let out = ctl.step(&robot.pose().measured().unwrap(), k * 100_000).unwrap();
        e1 = out.telemetry.e1.norm();
        first.get_or_insert(e1);
        robot.apply(&out.twist_ee, f64::from(config.period_s));
    }
    let ratio = e1 / first.unwrap();
    // 99 periods at (1 − 0.03) give 0.049; the translation of the approach changes u a
    // little, so allow a band that still excludes the printed form's e^(−13).
    assert!(ratio > 0.03 && ratio < 0.08, "{ratio}");
}

/// Erratum 10: β outside (−2/Ts, 0) is refused before anything moves.
#[test]
fn erratum_10_beta_validated_against_the_period() {
    let bad = Config { beta_per_s: -21.0, ..Config::default() };
    assert_eq!(
        controller(bad).unwrap_err(),
        ControllerError::Config(ConfigError::BetaOutOfRange { beta_per_s: -21.0, min_per_s: -20.0 })
    );
    let at_10ms = Config { beta_per_s: -21.0, period_s: 0.01, ..Config::default() };
    assert!(controller(at_10ms).is_ok(), "−21 is fine at Ts = 0.01 s (bound −200)");
}
