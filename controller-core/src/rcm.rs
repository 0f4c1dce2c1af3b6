//! The two RCM tasks of the paper, in the end-effector frame E, with the errata fixed.
//!
//! Notation: `er` is ᵉER, the vector from E to the incision point R expressed in E,
//! `u = er/‖er‖`, `y = (0, 1, 0)` the tool axis, `L` the tool length, `tr = er − L·y`
//! the vector from the tip T to R.
//!
//! - Task 1 (alignment, eq. 1): `e1 = y × u`. Its interaction matrix (eq. 8), derived
//!   from `d(er)/dt = −(v + ω × er)` (eq. 5):
//!   `L_e1 = −(1/‖er‖) skew(y) (I − u uᵀ) [I, −skew(er)]`, rank 2.
//! - The analytic solution (eq. 10, erratum 1): `τ1 = [0; λ e1 / (yᵀu)]` gives
//!   `L_e1 τ1 = −λ e1` exactly.
//! - The null space of `L_e1` (eq. 11, errata 2–5): twists whose velocity at the point R
//!   is along `u`. An orthonormal basis is `[u;0]`, `[0;u]` and, for the two unit
//!   vectors `a ⟂ u`, `[‖er‖ (u × a); a] / √(1 + ‖er‖²)` (rotations about axes through
//!   R). The orthogonal projector `P = N Nᵀ` does not depend on which `a` are chosen,
//!   so it is computed in closed form without `u_e1` — well defined at `e1 = 0`.
//! - Approach task 2 (eq. 34, erratum 6): `e2 = tr`, `de2/dt = −v − ω × er`, so
//!   `L_e2 = [−I, skew(er)]`. Its pseudo-inverse is closed-form because
//!   `L_e2 L_e2ᵀ = (1 + ‖er‖²) I − er erᵀ` has the inverse `(I + er erᵀ)/(1 + ‖er‖²)`.
//! - Insertion (eqs. 12–19, errata 8–9): `ω = (v⊥ × tr)/‖tr‖²`, `v = v_t − ω × (L y)`.

use crate::math::HwNorm;
use nalgebra::{Matrix3, Matrix3x6, Matrix6, Matrix6x4, Vector3, Vector6};

use crate::geometry::{TOOL_AXIS_EE, Twist, skew};

/// Alignment error `e1 = y × u_er` (eq. 1), dimensionless; `‖e1‖ = sin` of the angle
/// between the tool axis and the direction E→R.
#[must_use]
pub fn alignment_error(u_er: &Vector3<f32>) -> Vector3<f32> {
    TOOL_AXIS_EE.cross(u_er)
}

/// Interaction matrix of task 1 (eq. 8): `de1/dt = L_e1 · [v; ω]`.
#[must_use]
pub fn alignment_interaction(er: &Vector3<f32>) -> Matrix3x6<f32> {
    let dist = er.hw_norm();
    let u = er / dist;
    let q = Matrix3::identity() - u * u.transpose();
    let left = skew(&TOOL_AXIS_EE) * q * (-1.0 / dist);
    let mut l = Matrix3x6::zeros();
    l.fixed_view_mut::<3, 3>(0, 0).copy_from(&left);
    l.fixed_view_mut::<3, 3>(0, 3).copy_from(&(left * -skew(er)));
    l
}

/// Task-1 analytic solution (eq. 10, corrected): a pure rotation
/// `ω = λ e1 / (yᵀ u)` with `L_e1 τ1 = −λ e1`. `lambda` in 1/s.
///
/// The caller guarantees `yᵀu` is bounded away from zero (the controller refuses poses
/// where the tool points away from R).
#[must_use]
pub fn alignment_twist(u_er: &Vector3<f32>, lambda: f32) -> Twist {
    let e1 = alignment_error(u_er);
    Twist { v_ee: Vector3::zeros(), w_ee: e1 * (lambda / TOOL_AXIS_EE.dot(u_er)) }
}

/// The null space of `L_e1`: the first-order RCM-preserving twists.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NullSpace {
    /// Unit vector E→R, in E.
    u_er: Vector3<f32>,
    /// ‖ER‖, m.
    dist_m: f32,
}

impl NullSpace {
    /// The null space at `er` (E→R in E, m). `er` must be non-zero.
    #[must_use]
    #[inline(always)] // on the control step (measured: docs/FIRMWARE.md)
    pub fn new(er: &Vector3<f32>) -> Self {
        let dist_m = er.hw_norm();
        Self { u_er: er / dist_m, dist_m }
    }

    /// `P τ`: the orthogonal projection of a twist onto the null space (eq. 33 with
    /// the corrected, normalised eq. 11), in closed form. With `c = ‖ER‖`,
    /// `Q = I − u uᵀ`, `k = 1/(1 + c²)`:
    /// `P = [[u uᵀ + c²k Q, c k [u]×], [−c k [u]×, u uᵀ + k Q]]`.
    #[must_use]
    #[inline(always)] // on the control step (measured: docs/FIRMWARE.md)
    pub fn project(&self, t: &Twist) -> Twist {
        let u = &self.u_er;
        let c = self.dist_m;
        let k = 1.0 / (1.0 + c * c);
        let v_axial = u * u.dot(&t.v_ee);
        let w_axial = u * u.dot(&t.w_ee);
        let v = v_axial + (t.v_ee - v_axial) * (c * c * k) + u.cross(&t.w_ee) * (c * k);
        let w = w_axial + (t.w_ee - w_axial) * k - u.cross(&t.v_ee) * (c * k);
        Twist { v_ee: v, w_ee: w }
    }

    /// The projector as a 6×6 matrix (for analysis and tests; the controller uses
    /// [`NullSpace::project`]).
    #[must_use]
    pub fn matrix(&self) -> Matrix6<f32> {
        let mut p = Matrix6::zeros();
        for i in 0..6 {
            let e = Vector6::from_fn(|row, _| if row == i { 1.0 } else { 0.0 });
            p.set_column(i, &self.project(&Twist::from_vector6(&e)).to_vector6());
        }
        p
    }

    /// An orthonormal basis of the null space (6×4, the corrected eq. 11). The two
    /// vectors `a ⟂ u` are built from the coordinate axis least aligned with `u`, so
    /// they are well defined for every `u`, including when `e1 = 0`.
    #[must_use]
    pub fn basis(&self) -> Matrix6x4<f32> {
        let u = &self.u_er;
        let c = self.dist_m;
        let pick = if u.x.abs() <= u.y.abs() && u.x.abs() <= u.z.abs() {
            Vector3::x()
        } else if u.y.abs() <= u.z.abs() {
            Vector3::y()
        } else {
            Vector3::z()
        };
        let a1 = u.cross(&pick).hw_normalize();
        let a2 = u.cross(&a1);
        let n = 1.0 / crate::math::sqrtf(1.0 + c * c);
        let col = |v: Vector3<f32>, w: Vector3<f32>| Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z);
        Matrix6x4::from_columns(&[
            col(*u, Vector3::zeros()),
            col(Vector3::zeros(), *u),
            col(u.cross(&a1) * (c * n), a1 * n),
            col(u.cross(&a2) * (c * n), a2 * n),
        ])
    }
}

/// Interaction matrix of the approach task (eq. 34, corrected): with `e2 = ᵉTR`,
/// `de2/dt = L_e2 [v; ω]`, `L_e2 = [−I, skew(er)]`.
#[must_use]
pub fn approach_interaction(er: &Vector3<f32>) -> Matrix3x6<f32> {
    let mut l = Matrix3x6::zeros();
    l.fixed_view_mut::<3, 3>(0, 0).copy_from(&-Matrix3::identity());
    l.fixed_view_mut::<3, 3>(0, 3).copy_from(&skew(er));
    l
}

/// `L_e2⁺ e` in closed form: `−[w; er × e / (1 + ‖er‖²)]`,
/// `w = (e + er (erᵀe)) / (1 + ‖er‖²)`.
#[must_use]
#[inline(always)] // on the control step (measured: docs/FIRMWARE.md)
pub fn approach_pinv_apply(er: &Vector3<f32>, e: &Vector3<f32>) -> Twist {
    let k = 1.0 / (1.0 + er.norm_squared());
    Twist { v_ee: -(e + er * er.dot(e)) * k, w_ee: -er.cross(e) * k }
}

/// Approach twist (eq. 35): `τ2 = −λγ L_e2⁺ e2`, which alone gives
/// `de2/dt = −λγ e2` (erratum 7: the effective rate is the product λγ, 1/s).
#[must_use]
#[inline(always)] // on the control step (measured: docs/FIRMWARE.md)
pub fn approach_twist(er: &Vector3<f32>, e2_tr: &Vector3<f32>, lambda: f32, gamma: f32) -> Twist {
    let t = approach_pinv_apply(er, e2_tr);
    let g = -lambda * gamma;
    Twist { v_ee: t.v_ee * g, w_ee: t.w_ee * g }
}

/// The RCM-preserving twist that gives the tip the velocity `tip_velocity_ee` (E frame,
/// m/s) while the tool point at R slides only along the tool axis (eqs. 12–19):
/// `ω = (v⊥ × TR)/‖TR‖²` (the first form of eq. 18, erratum 8), `v = v_t − ω × ET`.
///
/// Erratum 9: with the tip closer to R than `min_lever_arm_m` the rotation would be
/// singular, so the lateral part of the tip velocity is dropped and only the axial part
/// is commanded.
#[must_use]
pub fn insertion_twist(
    tip_velocity_ee: &Vector3<f32>,
    tr: &Vector3<f32>,
    tool_length_m: f32,
    min_lever_arm_m: f32,
) -> Twist {
    let y = TOOL_AXIS_EE;
    let v_axial = y * y.dot(tip_velocity_ee);
    let tr2 = tr.norm_squared();
    if !(tr2 >= min_lever_arm_m * min_lever_arm_m) || tr2 == 0.0 {
        return Twist { v_ee: v_axial, w_ee: Vector3::zeros() };
    }
    let v_perp = tip_velocity_ee - v_axial;
    let w = v_perp.cross(tr) / tr2;
    let et = y * tool_length_m;
    Twist { v_ee: tip_velocity_ee - w.cross(&et), w_ee: w }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn er_sample() -> Vector3<f32> {
        Vector3::new(0.031, 0.241, -0.052)
    }

    /// Numerical derivative of a function of the pose along a body twist, using the
    /// first-order motion of a world-fixed point seen from E: d(er)/dt = −(v + ω × er),
    /// and the tool axis fixed in E.
    fn fd<F: Fn(&Vector3<f32>) -> Vector3<f32>>(f: F, er: &Vector3<f32>, t: &Twist) -> Vector3<f32> {
        let h = 1e-3_f32;
        let erp = er - t.point_velocity_ee(er) * h;
        let erm = er + t.point_velocity_ee(er) * h;
        (f(&erp) - f(&erm)) / (2.0 * h)
    }

    fn twists() -> [Twist; 4] {
        [
            Twist { v_ee: Vector3::new(0.01, -0.02, 0.015), w_ee: Vector3::new(0.1, 0.05, -0.2) },
            Twist { v_ee: Vector3::new(0.0, 0.03, 0.0), w_ee: Vector3::zeros() },
            Twist { v_ee: Vector3::zeros(), w_ee: Vector3::new(-0.3, 0.0, 0.2) },
            Twist { v_ee: Vector3::new(-0.02, 0.0, 0.01), w_ee: Vector3::new(0.0, 0.4, 0.0) },
        ]
    }

    #[test]
    fn alignment_interaction_matches_finite_difference() {
        let er = er_sample();
        let l = alignment_interaction(&er);
        for t in twists() {
            let num = fd(|e| alignment_error(&e.normalize()), &er, &t);
            let ana = l * t.to_vector6();
            assert!((num - ana).norm() < 1e-3 * (1.0 + ana.norm()), "{num} vs {ana}");
        }
    }

    #[test]
    fn approach_interaction_matches_finite_difference() {
        let er = er_sample();
        let tool = 0.2;
        let l = approach_interaction(&er);
        for t in twists() {
            let num = fd(|e| e - TOOL_AXIS_EE * tool, &er, &t);
            let ana = l * t.to_vector6();
            assert!((num - ana).norm() < 1e-4, "{num} vs {ana}");
        }
    }

    /// Erratum 6: the printed L_e2 = −[I, [ᵉR]∧] read with a plain skew is wrong.
    #[test]
    fn erratum_6_printed_approach_interaction_is_wrong() {
        let er = er_sample();
        let mut printed = Matrix3x6::zeros();
        printed.fixed_view_mut::<3, 3>(0, 0).copy_from(&-Matrix3::identity());
        printed.fixed_view_mut::<3, 3>(0, 3).copy_from(&-skew(&er));
        let t = twists()[2];
        let num = fd(|e| *e, &er, &t);
        assert!((approach_interaction(&er) * t.to_vector6() - num).norm() < 1e-4);
        assert!((printed * t.to_vector6() - num).norm() > 0.05);
    }

    /// Erratum 1: `ω = λ e1 / (yᵀ u_er)` gives `L_e1 τ1 = −λ e1`; the printed
    /// `/ (yᵀ ER)` scales the rate by 1/‖ER‖.
    #[test]
    fn erratum_1_analytic_solution() {
        let er = er_sample();
        let u = er.normalize();
        let lambda = 0.3;
        let e1 = alignment_error(&u);
        let t1 = alignment_twist(&u, lambda);
        let l = alignment_interaction(&er);
        assert!((l * t1.to_vector6() + e1 * lambda).norm() < 1e-6 * (1.0 + e1.norm()));
        let printed = Twist { v_ee: Vector3::zeros(), w_ee: e1 * (lambda / TOOL_AXIS_EE.dot(&er)) };
        let rate = (l * printed.to_vector6()).norm() / (lambda * e1.norm());
        assert!((rate - 1.0 / er.norm()).abs() < 1e-3 * rate, "printed form runs at {rate}×");
    }

    #[test]
    fn projector_is_orthogonal_and_in_the_null_space() {
        for er in [er_sample(), Vector3::new(0.0, 0.2, 0.0), Vector3::new(0.0, -0.17, 0.0), Vector3::new(0.1, 0.0, 0.0)]
        {
            let ns = NullSpace::new(&er);
            let p = ns.matrix();
            assert!((p * p - p).norm() < 1e-5, "P² = P");
            assert!((p.transpose() - p).norm() < 1e-6, "Pᵀ = P");
            assert!((alignment_interaction(&er) * p).norm() < 1e-5, "L_e1 P = 0");
            let n = ns.basis();
            assert!(n.iter().all(|c| c.is_finite()), "no NaN when e1 = 0");
            assert!((n.transpose() * n - nalgebra::Matrix4::identity()).norm() < 1e-5);
            assert!((alignment_interaction(&er) * n).norm() < 1e-5, "L_e1 N = 0");
            assert!((n * n.transpose() - p).norm() < 1e-5, "P = N Nᵀ");
            // Rank 4: P's trace is the dimension of the null space.
            assert!((p.trace() - 4.0).abs() < 1e-5);
        }
    }

    /// The paper's columns of eq. 11 as printed, with `norm` in place of ‖ER‖.
    fn printed_basis(er: &Vector3<f32>, norm: f32) -> Matrix6x4<f32> {
        let u = er.normalize();
        let e1 = alignment_error(&u);
        let ue1 = e1.normalize();
        let col = |v: Vector3<f32>, w: Vector3<f32>| Vector6::new(v.x, v.y, v.z, w.x, w.y, w.z);
        Matrix6x4::from_columns(&[
            col(u, Vector3::zeros()),
            col(Vector3::zeros(), u),
            col(u.cross(&ue1) * norm, ue1),
            col(-ue1 * norm, u.cross(&ue1)),
        ])
    }

    /// Errata 2, 3, 5: with the world norm ‖R‖ the columns leave the null space; with
    /// ‖ER‖ they are in it but not unit, so `N Nᵀ` is no projector and inflates the
    /// rotations about R.
    #[test]
    fn errata_2_3_5_printed_null_space() {
        let er = er_sample();
        let r_world_norm = Vector3::new(0.45_f32, 0.05, 0.10).norm();
        let l = alignment_interaction(&er);
        assert!((l * printed_basis(&er, r_world_norm)).norm() > 0.1, "‖R‖ leaves the null space");
        let n = printed_basis(&er, er.norm());
        assert!((l * n).norm() < 1e-5, "‖ER‖ columns are in the null space");
        let nnt = n * n.transpose();
        assert!((nnt * nnt - nnt).norm() > 0.05, "un-normalised N Nᵀ is not idempotent");
        // A rotation about an axis through R comes out inflated by 1 + ‖ER‖².
        let ns = NullSpace::new(&er);
        let t = ns.basis().column(2).into_owned();
        let inflation = (nnt * t).norm() / (ns.matrix() * t).norm();
        assert!((inflation - (1.0 + er.norm_squared())).abs() < 1e-4, "{inflation}");
        assert!(inflation > 1.03 && inflation < 1.08);
    }

    /// Erratum 4: `u_e1 = e1/‖e1‖` is NaN when aligned; our projector is not.
    #[test]
    fn erratum_4_aligned_tool() {
        let er = Vector3::new(0.0, 0.2, 0.0);
        assert!(printed_basis(&er, er.norm()).iter().any(|c| c.is_nan()));
        let p = NullSpace::new(&er).matrix();
        assert!(p.iter().all(|c| c.is_finite()));
    }

    #[test]
    fn approach_pinv_matches_svd() {
        let er = er_sample();
        let l = approach_interaction(&er);
        let svd = l.pseudo_inverse(1e-7).unwrap();
        for e in [Vector3::new(0.01, -0.03, 0.02), Vector3::new(0.0, 0.06, 0.0)] {
            let ours = approach_pinv_apply(&er, &e).to_vector6();
            assert!((ours - svd * e).norm() < 1e-6, "{ours} vs {}", svd * e);
            assert!((l * ours - e).norm() < 1e-6, "L L⁺ = I");
        }
    }

    /// Erratum 7: τ2 alone makes e2 decay at the product λγ.
    #[test]
    fn erratum_7_approach_rate_is_lambda_gamma() {
        let er = er_sample();
        let e2 = er - TOOL_AXIS_EE * 0.2;
        let t = approach_twist(&er, &e2, 0.3, 0.3);
        let de2 = approach_interaction(&er) * t.to_vector6();
        assert!((de2 + e2 * 0.09).norm() < 1e-6);
    }

    /// The insertion twist moves the tip as asked while the tool point at R moves only
    /// along the tool axis — before and after the tip has passed R.
    #[test]
    fn insertion_twist_preserves_rcm() {
        let tool = 0.2;
        let y = TOOL_AXIS_EE;
        let v_t = Vector3::new(3e-4, 8e-4, -5e-4);
        for depth in [-0.03_f32, -0.004, 0.004, 0.015, 0.03] {
            // Tip at depth past R along the axis: TR = −depth·y, ER = (L − depth)·y.
            let tr = -y * depth;
            let er = y * (tool - depth);
            let t = insertion_twist(&v_t, &tr, tool, 1e-4);
            let v_r = t.point_velocity_ee(&er);
            assert!((v_r - y * y.dot(&v_r)).norm() < 1e-9, "depth {depth}: {v_r}");
            assert!((t.point_velocity_ee(&(y * tool)) - v_t).norm() < 1e-9, "tip velocity");
            assert!((NullSpace::new(&er).project(&t).to_vector6() - t.to_vector6()).norm() < 1e-7);
        }
    }

    /// Erratum 8: the second form of eq. 18 has the wrong sign once the tip has passed R.
    #[test]
    fn erratum_8_second_form_fails_after_r() {
        let tool = 0.2;
        let y = TOOL_AXIS_EE;
        let v_perp = Vector3::new(5e-4, 0.0, 0.0);
        let depth = 0.01;
        let tr = -y * depth;
        let er = y * (tool - depth);
        let w_second = v_perp.cross(&y) / tr.norm();
        let t = Twist { v_ee: v_perp - w_second.cross(&(y * tool)), w_ee: w_second };
        let v_r = t.point_velocity_ee(&er);
        assert!((v_r - v_perp * 2.0).norm() < 1e-9, "the point at R slides sideways at 2 v⊥");
    }

    /// Erratum 9: no NaN or Inf at ‖TR‖ = 0, and no lateral motion there.
    #[test]
    fn erratum_9_guard_at_r() {
        let v_t = Vector3::new(3e-4, 8e-4, -5e-4);
        for tr in [Vector3::zeros(), Vector3::new(0.0, 1e-7, 0.0)] {
            let t = insertion_twist(&v_t, &tr, 0.2, 1e-4);
            assert!(t.is_finite());
            assert_eq!(t.w_ee, Vector3::zeros());
            assert_eq!(t.v_ee, Vector3::new(0.0, 8e-4, 0.0));
        }
    }
}
