//! Geometry: skew matrices, validated poses, end-effector twists, and the exact
//! twist of a small rigid-body increment.
//!
//! Conventions (the same in the whole crate):
//! - `skew(a) * b == a × b`. The paper's `[a]∧` is `-skew(a)`.
//! - A twist is `[v; ω]`: `v_ee` is the velocity of the end-effector origin E and
//!   `w_ee` the angular velocity, both expressed in the end-effector frame E (a *body*
//!   twist). A robot that holds a twist for a period `Ts` moves by `exp(Ts·[v; ω])`
//!   composed on the right of its pose.
//! - The tool axis is `+y` of E.
//!
//! Transcendental functions are called through `libm` directly (never through
//! nalgebra's `RealField`, which switches to the platform's maths library when `std` is
//! enabled elsewhere in a build). That keeps the host and the target bit-identical.

use crate::math::HwNorm;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3, Vector6};

/// Tool axis in the end-effector frame.
pub const TOOL_AXIS_EE: Vector3<f32> = Vector3::new(0.0, 1.0, 0.0);

/// A quaternion whose norm differs from 1 by more than this is rejected as corrupt
/// rather than silently normalised (f32 quantisation alone gives about 1e-7).
pub const QUATERNION_NORM_TOLERANCE: f32 = 1e-4;

/// Skew-symmetric matrix of `a`: `skew(a) * b == a × b`.
#[must_use]
pub fn skew(a: &Vector3<f32>) -> Matrix3<f32> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Why a pose was refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PoseError {
    /// A position component is NaN or infinite.
    NonFinitePosition,
    /// A quaternion component is NaN or infinite.
    NonFiniteOrientation,
    /// The quaternion's norm is not 1 within [`QUATERNION_NORM_TOLERANCE`].
    NotUnitQuaternion {
        /// The norm that was received.
        norm: f32,
    },
}

/// A validated end-effector pose in the world (robot base) frame.
///
/// Construct it with [`Pose::from_raw`], which checks untrusted numbers once; after
/// that every field is finite and the orientation is a unit quaternion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Position of the end-effector origin E in the world frame, m.
    pub position_world_m: Vector3<f32>,
    /// Orientation of E in the world frame (maps E coordinates to world coordinates).
    pub orientation_world: UnitQuaternion<f32>,
}

impl Pose {
    /// Checks and builds a pose from raw numbers: position in m (world frame) and a
    /// quaternion `[w, x, y, z]` that must be unit within
    /// [`QUATERNION_NORM_TOLERANCE`]; it is then renormalised.
    ///
    /// # Errors
    /// [`PoseError`] for non-finite numbers or a non-unit quaternion.
    pub fn from_raw(position_world_m: [f32; 3], quaternion_wxyz: [f32; 4]) -> Result<Self, PoseError> {
        if position_world_m.iter().any(|c| !c.is_finite()) {
            return Err(PoseError::NonFinitePosition);
        }
        if quaternion_wxyz.iter().any(|c| !c.is_finite()) {
            return Err(PoseError::NonFiniteOrientation);
        }
        let [w, x, y, z] = quaternion_wxyz;
        let q = Quaternion::new(w, x, y, z);
        let norm = crate::math::sqrtf(w * w + x * x + y * y + z * z);
        if !((norm - 1.0).abs() <= QUATERNION_NORM_TOLERANCE) {
            return Err(PoseError::NotUnitQuaternion { norm });
        }
        Ok(Self {
            position_world_m: Vector3::from(position_world_m),
            orientation_world: UnitQuaternion::new_unchecked(q / norm),
        })
    }

    /// Rotation matrix world ← E. Its columns are E's x, y (tool axis) and z axes
    /// expressed in the world frame.
    #[must_use]
    pub fn rotation_world_ee(&self) -> Matrix3<f32> {
        self.orientation_world.to_rotation_matrix().into_inner()
    }
}

/// An end-effector twist: the command the controller sends each period.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Twist {
    /// Linear velocity of the end-effector origin E, expressed in E, m/s.
    pub v_ee: Vector3<f32>,
    /// Angular velocity of the end-effector, expressed in E, rad/s.
    pub w_ee: Vector3<f32>,
}

impl Twist {
    /// The zero twist: what every safe state commands.
    pub const ZERO: Self = Self { v_ee: Vector3::new(0.0, 0.0, 0.0), w_ee: Vector3::new(0.0, 0.0, 0.0) };

    /// The twist with `velocity_ee` (E frame, m/s) added to its linear part: the same
    /// motion relative to a frame that translates at that velocity. Unchanged, bit for
    /// bit, when `velocity_ee` is zero.
    #[must_use]
    pub fn carried(self, velocity_ee: &Vector3<f32>) -> Self {
        let v = velocity_ee;
        if v.x == 0.0 && v.y == 0.0 && v.z == 0.0 { self } else { Self { v_ee: self.v_ee + velocity_ee, ..self } }
    }

    /// `[v; ω]` as one 6-vector.
    #[must_use]
    pub fn to_vector6(&self) -> Vector6<f32> {
        Vector6::new(self.v_ee.x, self.v_ee.y, self.v_ee.z, self.w_ee.x, self.w_ee.y, self.w_ee.z)
    }

    /// Splits a 6-vector `[v; ω]`.
    #[must_use]
    pub fn from_vector6(t: &Vector6<f32>) -> Self {
        Self { v_ee: Vector3::new(t.x, t.y, t.z), w_ee: Vector3::new(t.w, t.a, t.b) }
    }

    /// Whether every component is finite.
    #[must_use]
    #[expect(clippy::eq_op, reason = "c - c on purpose: +0 when c is finite, NaN when not")]
    pub fn is_finite(&self) -> bool {
        // `c − c` is +0 for a finite `c` and NaN for ±∞ or NaN, and a sum of such terms
        // is 0 exactly when none is NaN: the same answer as `c.is_finite()` for each, in
        // 11 operations and one compare, branch-free (the iterator chain was ~38
        // instructions of the control step).
        let d = |v: &Vector3<f32>| (v.x - v.x) + (v.y - v.y) + (v.z - v.z);
        d(&self.v_ee) + d(&self.w_ee) == 0.0
    }

    /// Sum of two twists.
    #[must_use]
    pub fn add(&self, other: &Self) -> Self {
        Self { v_ee: self.v_ee + other.v_ee, w_ee: self.w_ee + other.w_ee }
    }

    /// Velocity of a point fixed to the end-effector at `point_ee` (E frame, m), in E.
    #[must_use]
    pub fn point_velocity_ee(&self, point_ee: &Vector3<f32>) -> Vector3<f32> {
        self.v_ee + self.w_ee.cross(point_ee)
    }

    /// Scales the whole twist (direction kept) so that `|v| ≤ max_linear_m_s` and
    /// `|ω| ≤ max_angular_rad_s` hold exactly in f32 (the scale is nudged down an ulp at
    /// a time if rounding left a norm just above its limit). Idempotent: saturating a
    /// saturated twist returns it unchanged, bit for bit. Returns the twist and whether
    /// it was scaled.
    #[must_use]
    pub fn saturated(&self, max_linear_m_s: f32, max_angular_rad_s: f32) -> (Self, bool) {
        let v = self.v_ee.hw_norm();
        let w = self.w_ee.hw_norm();
        let mut scale = 1.0_f32;
        if v > max_linear_m_s {
            scale = crate::math::min(scale, max_linear_m_s / v);
        }
        if w > max_angular_rad_s {
            scale = crate::math::min(scale, max_angular_rad_s / w);
        }
        if !(scale < 1.0) {
            return (*self, false);
        }
        let mut out = Self { v_ee: self.v_ee * scale, w_ee: self.w_ee * scale };
        for _ in 0..4 {
            if out.v_ee.hw_norm() <= max_linear_m_s && out.w_ee.hw_norm() <= max_angular_rad_s {
                break;
            }
            scale *= 1.0 - f32::EPSILON;
            out = Self { v_ee: self.v_ee * scale, w_ee: self.w_ee * scale };
        }
        (out, true)
    }
}

/// Rotation vector (axis × angle, rad) of the smallest rotation that takes the unit
/// vector `from` onto the unit vector `to`. `None` when they are opposite (the axis is
/// undefined) or not finite.
///
/// The angle comes from the half-angle form `θ = 2·atan(|a×b| / (1 + a·b))`, which
/// is accurate for small and large angles alike.
#[must_use]
pub fn rotation_vector_between(from: &Vector3<f32>, to: &Vector3<f32>) -> Option<Vector3<f32>> {
    let axis = from.cross(to);
    let sin_theta = axis.hw_norm();
    let one_plus_cos = 1.0 + from.dot(to);
    if !(one_plus_cos > 1e-6) || !sin_theta.is_finite() {
        return None;
    }
    let theta = 2.0 * libm::atanf(sin_theta / one_plus_cos);
    // θ / sin θ, with its series where the quotient would lose digits.
    let ratio = if sin_theta < 1e-3 { 1.0 + sin_theta * sin_theta / 6.0 } else { theta / sin_theta };
    Some(axis * ratio)
}

/// Rotation matrix of a rotation vector (Rodrigues), used to build target poses.
#[must_use]
pub fn rotation_from_vector(rotation_vector: &Vector3<f32>) -> Matrix3<f32> {
    let theta = rotation_vector.hw_norm();
    let k = skew(rotation_vector);
    // sin θ / θ and (1 − cos θ) / θ², with series near zero.
    let (a, b) = if theta < 1e-2 {
        let t2 = theta * theta;
        (1.0 - t2 / 6.0, 0.5 - t2 / 24.0)
    } else {
        let half = crate::trig::sin(0.5 * theta);
        (crate::trig::sin(theta) / theta, 2.0 * half * half / (theta * theta))
    };
    Matrix3::identity() + k * a + k * k * b
}

/// The body twist that, held for `period_s`, moves a rigid body exactly by the
/// increment (rotation vector `rotation_vector_ee`, translation `translation_ee`), both
/// expressed in the body frame at the start of the period: the SE(3) logarithm
/// divided by the period.
///
/// `ω = φ/Ts`, `v = V(φ)⁻¹ Δp / Ts` with
/// `V⁻¹ = I − ½[φ]× + b(θ)[φ]×²`, `b = (1 − (θ/2)·cot(θ/2)) / θ²`.
#[must_use]
pub fn twist_of_increment(rotation_vector_ee: &Vector3<f32>, translation_ee: &Vector3<f32>, period_s: f32) -> Twist {
    let phi = rotation_vector_ee;
    let theta2 = phi.norm_squared();
    let b = if theta2 < 0.25 {
        // Series of b(θ): 1/12 + θ²/720 + θ⁴/30240 + θ⁶/1209600 (θ < 0.5: error < 1e-10).
        1.0 / 12.0 + theta2 * (1.0 / 720.0 + theta2 * (1.0 / 30240.0 + theta2 / 1_209_600.0))
    } else {
        let theta = crate::math::sqrtf(theta2);
        let half = 0.5 * theta;
        let (sin_half, cos_half) = crate::trig::sin_cos(half);
        (1.0 - half * cos_half / sin_half) / theta2
    };
    let phi_x_p = phi.cross(translation_ee);
    let v = translation_ee - phi_x_p * 0.5 + phi.cross(&phi_x_p) * b;
    Twist { v_ee: v / period_s, w_ee: phi / period_s }
}

impl core::fmt::Display for PoseError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinitePosition => f.write_str("pose position is NaN or infinite"),
            Self::NonFiniteOrientation => f.write_str("pose quaternion is NaN or infinite"),
            Self::NotUnitQuaternion { norm } => {
                write!(f, "pose quaternion has norm {norm}, not 1 within {QUATERNION_NORM_TOLERANCE}")
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn twist_is_finite_is_every_component_finite() {
        let specials = [
            0.0,
            -0.0,
            1.0,
            -3.0e38,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            1e-45,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
            -f32::NAN,
        ];
        // Every special value in every slot, the others finite, and some pairs.
        for (k, &x) in specials.iter().enumerate() {
            for slot in 0..6 {
                let mut c = [0.25_f32, -1.0, 3.0e30, 7.0, -0.0, 1e-40];
                c[slot] = x;
                c[(slot + 1 + k) % 6] = specials[(k * 5 + slot) % specials.len()];
                let t = Twist { v_ee: Vector3::new(c[0], c[1], c[2]), w_ee: Vector3::new(c[3], c[4], c[5]) };
                assert_eq!(t.is_finite(), c.iter().all(|v| v.is_finite()), "{c:?}");
            }
        }
    }

    #[test]
    fn skew_is_cross_product() {
        let a = Vector3::new(0.3, -1.2, 2.0);
        let b = Vector3::new(-0.7, 0.4, 0.9);
        assert!((skew(&a) * b - a.cross(&b)).norm() < 1e-6);
    }

    #[test]
    fn pose_rejects_bad_input() {
        assert_eq!(Pose::from_raw([f32::NAN, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]), Err(PoseError::NonFinitePosition));
        assert_eq!(Pose::from_raw([0.0; 3], [1.0, f32::INFINITY, 0.0, 0.0]), Err(PoseError::NonFiniteOrientation));
        assert!(matches!(Pose::from_raw([0.0; 3], [1.1, 0.0, 0.0, 0.0]), Err(PoseError::NotUnitQuaternion { .. })));
        assert!(matches!(Pose::from_raw([0.0; 3], [0.0; 4]), Err(PoseError::NotUnitQuaternion { .. })));
        let p = Pose::from_raw([0.1, 0.2, 0.3], [0.5, 0.5, 0.5, 0.5]).unwrap();
        let r = p.rotation_world_ee();
        assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-6);
    }

    #[test]
    fn rotation_vector_between_maps_from_onto_to() {
        for (a, b) in [
            (Vector3::new(0.0, 1.0, 0.0), Vector3::new(0.0, 0.999_999, 0.001_414)),
            (Vector3::new(0.0, 1.0, 0.0), Vector3::new(1.0, 1.0, 0.3)),
            (Vector3::new(0.6, 0.0, 0.8), Vector3::new(-0.8, 0.1, 0.6)),
        ] {
            let b = b.normalize();
            let phi = rotation_vector_between(&a, &b).unwrap();
            assert!((rotation_from_vector(&phi) * a - b).norm() < 2e-6, "{phi}");
            assert!(phi.dot(&a).abs() < 1e-6, "minimal rotation is perpendicular to both");
        }
        let y = Vector3::new(0.0, 1.0, 0.0);
        assert!(rotation_vector_between(&y, &-y).is_none());
    }

    #[test]
    fn saturation_keeps_direction() {
        let t = Twist { v_ee: Vector3::new(0.3, 0.0, 0.4), w_ee: Vector3::new(0.0, 2.0, 0.0) };
        let (s, hit) = t.saturated(0.1, 10.0);
        assert!(hit);
        assert!((s.v_ee.norm() - 0.1).abs() < 1e-6);
        assert!((s.w_ee - t.w_ee * 0.2).norm() < 1e-6);
        assert_eq!(t.saturated(1.0, 10.0), (t, false));
    }

    /// Saturating twice changes nothing: a firmware guard after the controller's own
    /// saturation must not alter a single bit.
    #[test]
    fn saturation_is_exact_and_idempotent() {
        let mut next = crate::test_rng::uniform(0x1234_5678_u32);
        for _ in 0..20_000 {
            let t = Twist {
                v_ee: Vector3::new(next(), next(), next()) * 0.3,
                w_ee: Vector3::new(next(), next(), next()) * 3.0,
            };
            let (s, _) = t.saturated(0.1, 1.0);
            assert!(s.v_ee.norm() <= 0.1 && s.w_ee.norm() <= 1.0, "{s:?}");
            let (again, scaled) = s.saturated(0.1, 1.0);
            assert_eq!((again, scaled), (s, false));
        }
    }
}
