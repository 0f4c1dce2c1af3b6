//! Benchmarks of the control step and of the path projection.
//!
//! `cargo bench -p controller-core` (host CPU; instruction counts on the Cortex-M4F come
//! with the firmware). The windowed projection must cost the same for 64, 1024 and 4096
//! points; the global one is there to show what the window saves.

use std::hint::black_box;

use controller_core::generators::Helix;
use controller_core::{Config, Controller, EstimatorConfig, Method, PaperPath, Path, Pose};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use nalgebra::{UnitQuaternion, Vector3};

const N: usize = 4096;

/// A pose whose tool axis is `axis` (world) with the tip `depth_m` past R.
fn pose(c: &Config, axis: Vector3<f32>, depth_m: f32) -> Pose {
    let y = axis.normalize();
    let q = UnitQuaternion::rotation_between(&Vector3::y(), &y).unwrap_or_else(UnitQuaternion::identity);
    Pose { position_world_m: c.incision_point_world_m + y * (depth_m - c.tool_length_m), orientation_world: q }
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

        let mut approach = Controller::new(c, path.clone()).unwrap_or_else(|e| panic!("{e}"));
        let tilted = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.3) * axis;
        let far = pose(&c, tilted, -0.06);
        let mut t = 0u64;
        g.bench_function(BenchmarkId::new("approach", label), |b| {
            b.iter(|| {
                t += 1;
                approach.step(black_box(&far), t)
            });
        });

        let mut insertion = Controller::new(c, path).unwrap_or_else(|e| panic!("{e}"));
        insertion.step(&pose(&c, axis, -5e-5), 1).unwrap_or_else(|e| panic!("{e}"));
        let mut inside = pose(&c, axis, 0.005);
        inside.position_world_m += Vector3::new(2e-6, 0.0, -1e-6);
        let mut t = 1u64;
        g.bench_function(BenchmarkId::new("insertion", label), |b| {
            b.iter(|| {
                t += 1;
                insertion.step(black_box(&inside), t)
            });
        });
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
