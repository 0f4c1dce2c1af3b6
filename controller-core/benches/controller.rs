//! Benchmarks of the control step and of the path projection.
//!
//! `cargo bench -p controller-core` (host CPU; instruction counts on the Cortex-M4F come
//! with the firmware). The windowed projection must cost the same for 64, 1024 and 4096
//! points; the global one is there to show what the window saves.

use std::hint::black_box;

use controller_core::estimator::{PoseRelative, advance};
use controller_core::generators::Helix;
use controller_core::{Config, Controller, EstimatorConfig, MeasurementUse, Method, PaperPath, Path, Pose};
use criterion::{BatchSize, BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::{UnitQuaternion, Vector3};

const N: usize = 4096;

/// A pose whose tool axis is `axis` (world) with the tip `depth_m` past R.
fn pose(c: &Config, axis: Vector3<f32>, depth_m: f32) -> Pose {
    let y = axis.normalize();
    let q = UnitQuaternion::rotation_between(&Vector3::y(), &y).unwrap_or_else(UnitQuaternion::identity);
    Pose { position_world_m: c.incision_point_world_m + y * (depth_m - c.tool_length_m), orientation_world: q }
}

/// Steps `ctl` once at 0.1 s from `start`; returns it and the pose that step's twist
/// reaches at 0.2 s.
fn second_step<'a>(ctl: &'a mut Controller<512>, c: &Config, start: &Pose) -> (&'a Controller<512>, Pose) {
    let out = ctl.step(start, 100_000).unwrap_or_else(|e| panic!("{e}"));
    let rel = PoseRelative {
        e_rel_world_m: start.position_world_m - c.incision_point_world_m,
        orientation_world: start.orientation_world,
    };
    let next = advance(&rel, &out.twist_ee, 100_000);
    let pose = Pose {
        position_world_m: next.e_rel_world_m + c.incision_point_world_m,
        orientation_world: next.orientation_world,
    };
    (ctl, pose)
}

fn bench_step(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("step");
    let estimator = Some(EstimatorConfig::OPTICAL_TRACKER);
    for (method, estimator, label) in [
        (Method::Paper, None, "Paper"),
        (Method::Precise, None, "Precise"),
        (Method::Precise, estimator, "Precise+estimator"),
    ] {
        let c = Config { method, estimator, ..Config::default() };
        let axis = Vector3::new(0.3, -0.2, -1.0);
        let path = PaperPath::default().build::<512>().unwrap_or_else(|e| panic!("{e}"));

        // Each benchmarked step is a second step: the first has set the estimator
        // going, and the pose given is where the first step's twist took the robot, so
        // with an estimator the measurement is accepted (predict, compare, correct).
        let tilted = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.3) * axis;
        for (phase, start) in [("approach", pose(&c, tilted, -0.06)), ("insertion", pose(&c, axis, -5e-5))] {
            let mut ctl = Controller::new(c, path.clone()).unwrap_or_else(|e| panic!("{e}"));
            let (ctl, next) = second_step(&mut ctl, &c, &start);
            let used = ctl.clone().step(&next, 200_000).map(|o| (o.phase, o.telemetry.measurement));
            assert!(
                matches!(used, Ok((_, MeasurementUse::Direct | MeasurementUse::Accepted))),
                "{label} {phase}: {used:?}"
            );
            g.bench_function(BenchmarkId::new(phase, label), |b| {
                b.iter_batched_ref(|| ctl.clone(), |ctl| ctl.step(black_box(&next), 200_000), BatchSize::SmallInput);
            });
        }
    }
    g.finish();
}

/// A helix of `points` points, 0.5 mm apart.
fn helix_path(points: usize) -> Path<N> {
    let h = Helix {
        axis_start: Vector3::new(0.005, 0.0, 0.0),
        axis: Vector3::y(),
        x_ref: Vector3::x(),
        radius_m: 0.005,
        pitch_m: 0.002,
        turns: 1.0,
    };
    let speed = h.speed_m_per_rad();
    let pts: Vec<Vector3<f32>> = (0..points).map(|k| h.point(k as f32 * 0.0005 / speed)).collect();
    Path::from_points(&pts).unwrap_or_else(|e| panic!("{e}"))
}

fn bench_projection(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("projection");
    for points in [64usize, 1024, 4096] {
        let path = helix_path(points);
        let mid = points / 2;
        let x = path.points().nth(mid).unwrap_or_default() + Vector3::new(1e-5, 2e-5, -1e-5);
        g.bench_with_input(BenchmarkId::new("windowed", points), &points, |b, _| {
            b.iter(|| path.project_near(black_box(&x), black_box(mid)));
        });
        g.bench_with_input(BenchmarkId::new("global", points), &points, |b, _| {
            b.iter(|| path.project_global(black_box(&x)));
        });
    }
    g.finish();
}

criterion_group!(benches, bench_step, bench_projection);
criterion_main!(benches);
