"""A kinematic plant for closing the loop: an ideal robot that holds each commanded
twist ``[v; ω]`` of E, expressed in E, for one period, integrated exactly (the SE(3)
exponential), in f64 as host-sim's ideal robot does. The tool axis is +y of E; the
tip is ``E + L·y``."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

Vec = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def _cross(a: Sequence[float], b: Sequence[float]) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _norm(a: Sequence[float]) -> float:
    return math.sqrt(_dot(a, a))


def _unit(a: Sequence[float]) -> Vec:
    n = _norm(a)
    return (a[0] / n, a[1] / n, a[2] / n)


def quat_mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)


def quat_rotate(q: Quat, v: Sequence[float]) -> Vec:
    """``q · v``: a vector of E in the world, for ``q`` world ← E."""
    w, x, y, z = q
    u = (x, y, z)
    t = _cross(u, v)
    t = (2 * t[0], 2 * t[1], 2 * t[2])
    c = _cross(u, t)
    return (v[0] + w * t[0] + c[0], v[1] + w * t[1] + c[1], v[2] + w * t[2] + c[2])


def quat_from_scaled_axis(phi: Sequence[float]) -> Quat:
    theta = _norm(phi)
    if theta < 1e-12:
        return _normalize((1.0, 0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2]))
    s = math.sin(theta / 2) / theta
    return (math.cos(theta / 2), phi[0] * s, phi[1] * s, phi[2] * s)


def _normalize(q: Quat) -> Quat:
    n = math.sqrt(sum(c * c for c in q))
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_from_matrix_columns(x: Sequence[float], y: Sequence[float], z: Sequence[float]) -> Quat:
    """The unit quaternion of the rotation whose columns are ``x, y, z``."""
    m00, m10, m20 = x
    m01, m11, m21 = y
    m02, m12, m22 = z
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return _normalize(q)


def se3_exp(v: Sequence[float], w: Sequence[float], dt: float) -> tuple[Quat, Vec]:
    """The body-frame motion of holding ``(v, ω)`` for ``dt``: the rotation ``dq`` and
    the displacement ``dp``, both in the starting E frame."""
    phi = (w[0] * dt, w[1] * dt, w[2] * dt)
    rho = (v[0] * dt, v[1] * dt, v[2] * dt)
    theta = _norm(phi)
    if theta < 1e-9:
        a, b = 0.5, 1.0 / 6.0
    else:
        a = (1 - math.cos(theta)) / theta**2
        b = (theta - math.sin(theta)) / theta**3
    c1 = _cross(phi, rho)
    c2 = _cross(phi, c1)
    dp = (rho[0] + a * c1[0] + b * c2[0], rho[1] + a * c1[1] + b * c2[1], rho[2] + a * c1[2] + b * c2[2])
    return quat_from_scaled_axis(phi), dp


@dataclass
class KinematicRobot:
    """An ideal robot: E's pose (world), moved exactly by each twist."""

    position_m: Vec
    orientation_wxyz: Quat

    def apply(self, v_ee: Sequence[float], w_ee: Sequence[float], dt_s: float) -> None:
        dq, dp = se3_exp(v_ee, w_ee, dt_s)
        d = quat_rotate(self.orientation_wxyz, dp)
        self.position_m = (self.position_m[0] + d[0], self.position_m[1] + d[1], self.position_m[2] + d[2])
        self.orientation_wxyz = _normalize(quat_mul(self.orientation_wxyz, dq))

    def tip(self, tool_length_m: float) -> Vec:
        y = quat_rotate(self.orientation_wxyz, (0.0, 1.0, 0.0))
        return (self.position_m[0] + tool_length_m * y[0], self.position_m[1] + tool_length_m * y[1],
                self.position_m[2] + tool_length_m * y[2])


def rotate_about(axis: Sequence[float], angle: float, v: Sequence[float]) -> Vec:
    return quat_rotate(quat_from_scaled_axis(tuple(c * angle for c in _unit(axis))), v)


def paper_initial_pose(r: Sequence[float]) -> KinematicRobot:
    """The paper's start (host-sim ``paper_initial_pose``): E 0.26 m from R along
    ``u0 = (0.3, −0.2, −1)/‖·‖``, the tool axis 25° off it."""
    x_world = (1.0, 0.0, 0.0)
    u0 = _unit((0.3, -0.2, -1.0))
    e = (r[0] - u0[0] * 0.26, r[1] - u0[1] * 0.26, r[2] - u0[2] * 0.26)
    axis = _unit(_cross(u0, x_world))
    y0 = rotate_about(axis, math.radians(25.0), u0)
    d = _dot(x_world, y0)
    x0 = _unit((x_world[0] - y0[0] * d, x_world[1] - y0[1] * d, x_world[2] - y0[2] * d))
    z0 = _cross(x0, y0)
    return KinematicRobot(e, quat_from_matrix_columns(x0, y0, z0))


FNV_OFFSET = 0xCBF29CE484222325
FNV_PRIME = 0x100000001B3


class TwistDigest:
    """host-sim's ``twist_digest``: FNV-1a 64 over the 4 LE bytes of each f32 of every
    commanded twist ``[v_x, v_y, v_z, w_x, w_y, w_z]``, in order; shown as 16 hex digits."""

    def __init__(self) -> None:
        self.value = FNV_OFFSET

    def update(self, v_ee: Sequence[float], w_ee: Sequence[float]) -> None:
        import struct

        h = self.value
        for b in struct.pack("<6f", *v_ee, *w_ee):
            h = ((h ^ b) * FNV_PRIME) & 0xFFFFFFFFFFFFFFFF
        self.value = h

    def hexdigest(self) -> str:
        return f"{self.value:016x}"
