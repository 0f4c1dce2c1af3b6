//! Helpers shared by the fuzz targets (and the seed-corpus generator).
//!
//! Nothing here is part of the product: it builds inputs (the paper's initial pose, an
//! aligned pose, a straight path) and compares messages bit for bit.

use controller_core::Config;
use nalgebra::{Matrix3, Rotation3, Unit, UnitQuaternion, Vector3};
use serde::Serialize;

/// Room for any message of either direction, serialised.
pub const BUF: usize = 512;

/// The postcard bytes of `m` (bit-exact, so NaN payloads compare too).
///
/// # Panics
/// If `m` does not serialise into [`BUF`] bytes: every protocol message must.
pub fn bytes_of<T: Serialize>(m: &T) -> Vec<u8> {
    let mut buf = [0u8; BUF];
    match postcard::to_slice(m, &mut buf) {
        Ok(b) => b.to_vec(),
        Err(e) => panic!("a protocol message did not serialise: {e:?}"),
    }
}

/// Whether two messages are the same bit for bit (their postcard encodings are equal):
/// unlike `PartialEq` this holds for a message carrying NaN.
pub fn same_bits<T: Serialize>(a: &T, b: &T) -> bool {
    bytes_of(a) == bytes_of(b)
}

/// The paper scenario's initial pose for the default incision point, as wire numbers
/// (position, `[w, x, y, z]`). Same construction as `host_sim::scenarios::scenario::paper_initial_pose`.
#[must_use]
pub fn paper_initial_pose() -> ([f32; 3], [f32; 4]) {
    let r: Vector3<f64> = Config::default().incision_point_world_m.cast();
    let x_world = Vector3::x();
    let u0 = Vector3::new(0.3, -0.2, -1.0).normalize();
    let e = r - u0 * 0.26;
    let axis = Unit::new_normalize(u0.cross(&x_world));
    let y0 = Rotation3::from_axis_angle(&axis, 25f64.to_radians()) * u0;
    let x0 = (x_world - y0 * x_world.dot(&y0)).normalize();
    let z0 = x0.cross(&y0);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x0, y0, z0]));
    let q = UnitQuaternion::from_rotation_matrix(&rot);
    let q = q.quaternion();
    ([e.x as f32, e.y as f32, e.z as f32], [q.w as f32, q.i as f32, q.j as f32, q.k as f32])
}

/// E placed for a tool axis through R along world −z with the tip `depth` (m) past R,
/// then tilted by `tilt` rad about x (the tests' `aligned_pose`).
#[must_use]
pub fn aligned_pose(depth: f32, tilt: f32) -> ([f32; 3], [f32; 4]) {
    let c = Config::default();
    let straight = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -core::f32::consts::FRAC_PI_2);
    let e = c.incision_point_world_m + (straight * Vector3::y()) * (depth - c.tool_length_m);
    let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), tilt) * straight;
    let q = q.quaternion();
    (e.into(), [q.w, q.i, q.j, q.k])
}

/// A straight path along the insertion frame's y axis, `spacing_m` between points,
/// with an optional sideways bend (`bend_m` times the index squared along x).
#[must_use]
pub fn straight_path(n: usize, spacing_m: f32, bend_m: f32) -> Vec<[f32; 3]> {
    (0..n)
        .map(|i| {
            let i = i as f32;
            [bend_m * i * i, i * spacing_m, 0.0]
        })
        .collect()
}

/// A clock the fuzz target sets: `now_us` is whatever the harness says it is.
#[derive(Debug, Default, Clone, Copy)]
pub struct FuzzClock {
    /// Device time, µs.
    pub now_us: u64,
    /// A cycle counter that moves on each read.
    pub cycles: u32,
}

impl firmware::Clock for FuzzClock {
    fn now_us(&mut self) -> u64 {
        self.now_us
    }

    fn cycles(&mut self) -> u32 {
        self.cycles = self.cycles.wrapping_add(17);
        self.cycles
    }
}

/// Euclidean norm of a 3-vector.
#[must_use]
pub fn norm3(v: &[f32; 3]) -> f32 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Whether a speed is within `limit`, allowing for the rounding of the saturation
/// itself (a scaled vector's norm can exceed the limit by a few ulps).
#[must_use]
pub fn within_limit(speed: f32, limit: f32) -> bool {
    speed <= limit * (1.0 + 1e-5) + f32::MIN_POSITIVE
}

/// A little-endian byte reader that yields zeros once the input runs out, so every
/// input parses (the fuzz targets with a hand-written format, whose seeds the corpus
/// generator writes with [`Writer`]).
#[derive(Debug)]
pub struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    /// Reads `data` from its start.
    #[must_use]
    pub fn new(data: &'a [u8]) -> Self {
        Self { data, pos: 0 }
    }

    /// Whether every byte was read.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.pos >= self.data.len()
    }

    /// Up to `n` bytes (fewer at the end).
    pub fn bytes(&mut self, n: usize) -> &'a [u8] {
        let start = self.pos.min(self.data.len());
        let end = start.saturating_add(n).min(self.data.len());
        self.pos = end;
        &self.data[start..end]
    }

    fn array<const K: usize>(&mut self) -> [u8; K] {
        let mut a = [0u8; K];
        let b = self.bytes(K);
        a[..b.len()].copy_from_slice(b);
        a
    }

    /// One byte.
    pub fn u8(&mut self) -> u8 {
        self.array::<1>()[0]
    }
    /// One signed byte.
    pub fn i8(&mut self) -> i8 {
        self.u8() as i8
    }
    /// u16, LE.
    pub fn u16(&mut self) -> u16 {
        u16::from_le_bytes(self.array())
    }
    /// i16, LE.
    pub fn i16(&mut self) -> i16 {
        i16::from_le_bytes(self.array())
    }
    /// u32, LE.
    pub fn u32(&mut self) -> u32 {
        u32::from_le_bytes(self.array())
    }
    /// u64, LE.
    pub fn u64(&mut self) -> u64 {
        u64::from_le_bytes(self.array())
    }
    /// f32, LE bits.
    pub fn f32(&mut self) -> f32 {
        f32::from_le_bytes(self.array())
    }
}

/// The writer matching [`Reader`].
#[derive(Debug, Default)]
pub struct Writer(pub Vec<u8>);

impl Writer {
    /// One byte.
    pub fn u8(&mut self, x: u8) -> &mut Self {
        self.0.push(x);
        self
    }
    /// One signed byte.
    pub fn i8(&mut self, x: i8) -> &mut Self {
        self.u8(x as u8)
    }
    /// u16, LE.
    pub fn u16(&mut self, x: u16) -> &mut Self {
        self.0.extend_from_slice(&x.to_le_bytes());
        self
    }
    /// i16, LE.
    pub fn i16(&mut self, x: i16) -> &mut Self {
        self.0.extend_from_slice(&x.to_le_bytes());
        self
    }
    /// u32, LE.
    pub fn u32(&mut self, x: u32) -> &mut Self {
        self.0.extend_from_slice(&x.to_le_bytes());
        self
    }
    /// u64, LE.
    pub fn u64(&mut self, x: u64) -> &mut Self {
        self.0.extend_from_slice(&x.to_le_bytes());
        self
    }
    /// f32, LE bits.
    pub fn f32(&mut self, x: f32) -> &mut Self {
        self.0.extend_from_slice(&x.to_le_bytes());
        self
    }
    /// Raw bytes.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.0.extend_from_slice(b);
        self
    }
}

pub mod app_ops;
pub mod can_input;
