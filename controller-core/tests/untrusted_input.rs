//! Untrusted input never panics and never produces motion outside the limits: random
//! poses (including NaN, infinities and non-unit quaternions) of random ages, with and
//! without the pose estimator, random paths and random configurations.

use controller_core::{Config, Controller, Method, PaperPath, Path, PathError, Pose, Twist};
use nalgebra::Vector3;
use proptest::prelude::*;

fn any_f32() -> impl Strategy<Value = f32> {
    prop_oneof![
        8 => -1.0f32..1.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => Just(-0.0f32),
        1 => any::<f32>(),
    ]
}

fn within_limits(c: &Config, t: &Twist) -> bool {
    t.is_finite()
        && t.v_ee.norm() <= c.max_linear_speed_m_s * 1.0001
        && t.w_ee.norm() <= c.max_angular_speed_rad_s * 1.0001
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    /// Any raw pose, in any phase: an error, or a finite twist within the limits.
    #[test]
    fn step_never_panics(
        pos in prop::array::uniform3(any_f32()),
        quat in prop::array::uniform4(any_f32()),
        near in prop::array::uniform3(-0.3f32..0.3),
        unit in prop::array::uniform4(-1.0f32..1.0),
        method in prop_oneof![Just(Method::Paper), Just(Method::Precise)],
        insert_first in any::<bool>(),
        estimator in any::<bool>(),
        ages in prop::array::uniform2(prop_oneof![Just(0u32), 0u32..200_000, any::<u32>()]),
    ) {
        let estimator = estimator.then_some(controller_core::EstimatorConfig::OPTICAL_TRACKER);
        let c = Config { method, estimator, ..Config::default() };
        let mut ctl = Controller::<512>::new(c, PaperPath::default().build().unwrap()).unwrap();
        if insert_first {
            // Drive it into insertion with a tip just short of R.
            let y = Vector3::new(0.0f32, 0.0, -1.0);
            let q = nalgebra::UnitQuaternion::rotation_between(&Vector3::y(), &y).unwrap();
            let p = Pose { position_world_m: c.incision_point_world_m - y * (c.tool_length_m + 5e-5), orientation_world: q };
            ctl.step(&p, 1).unwrap();
        }
        // Raw numbers straight off a wire.
        if let Ok(p) = Pose::from_raw(pos, quat)
            && let Ok(out) = ctl.step_measured(&p, 10, ages[0])
        {
            prop_assert!(within_limits(&c, &out.twist_ee), "{:?}", out.twist_ee);
        }
        // A valid pose somewhere near R: errors only for geometry it refuses.
        let n = (unit.iter().map(|x| x * x).sum::<f32>()).sqrt();
        if n > 0.1 {
            let q = [unit[0] / n, unit[1] / n, unit[2] / n, unit[3] / n];
            let r = c.incision_point_world_m;
            let p = Pose::from_raw([r.x + near[0], r.y + near[1], r.z + near[2]], q).unwrap();
            if let Ok(out) = ctl.step_measured(&p, 20, ages[1]) {
                prop_assert!(within_limits(&c, &out.twist_ee), "{:?}", out.twist_ee);
            }
        }
    }

    /// Any list of points: a valid path or the right error, never a panic.
    #[test]
    fn path_validation_never_panics(points in prop::collection::vec(prop::array::uniform3(any_f32()), 0..40)) {
        let pts: Vec<Vector3<f32>> = points.iter().map(|p| Vector3::from(*p)).collect();
        match Path::<32>::from_points(&pts) {
            Ok(path) => {
                prop_assert!(path.length_m().is_finite());
                let x = Vector3::new(0.1, -0.2, 0.3);
                let pr = path.project_near(&x, 7);
                prop_assert!(pr.offset.iter().all(|c| c.is_finite()));
            }
            Err(PathError::TooFewPoints { len }) => prop_assert!(len < 2),
            Err(PathError::CapacityExceeded { len, .. }) => prop_assert!(len > 32),
            Err(PathError::NonFinitePoint { index }) => prop_assert!(!pts[index].iter().all(|c| c.is_finite())),
            Err(PathError::PointOutOfRange { index }) => prop_assert!(pts[index].iter().any(|c| c.abs() > 10.0)),
            Err(PathError::ZeroLengthSegment { index }) => prop_assert!((pts[index + 1] - pts[index]).norm() < 1e-6),
        }
    }

    /// Any configuration: validated or refused, never a panic; a valid one makes a
    /// controller whose first step is bounded.
    #[test]
    fn config_validation_never_panics(
        v in prop::array::uniform8(any_f32()),
        e in prop::option::of(prop::array::uniform4(any_f32())),
        scale in 0.0f32..20.0,
    ) {
        let estimator = e.map(|e| controller_core::EstimatorConfig {
            gain: e[0],
            gate_position_m: e[1] * 0.01,
            gate_rotation_rad: e[2],
            max_prediction_s: e[3] * scale,
            robot_latency_s: e[0] * 0.5,
            robot_lag_s: e[1],
        });
        let c = Config {
            estimator,
            lambda_per_s: v[0] * scale,
            gamma: v[1] * scale,
            beta_per_s: v[2] * scale * 10.0,
            v_tissue_m_s: v[3] * 0.01,
            period_s: v[4].abs() * 0.2,
            tool_length_m: v[5],
            max_linear_speed_m_s: v[6],
            max_angular_speed_rad_s: v[7] * scale,
            ..Config::default()
        };
        if c.validate().is_ok()
            && let Ok(mut ctl) = Controller::<512>::new(c, PaperPath::default().build().unwrap())
        {
            let p = Pose::from_raw([0.37, 0.1, 0.35], [0.0, 1.0, 0.0, 0.0]).unwrap();
            for t in [1, 100_001, 200_001] {
                if let Ok(out) = ctl.step(&p, t) {
                    prop_assert!(within_limits(&c, &out.twist_ee));
                }
            }
        }
    }
}
