"""Batched quaternion helpers in numpy.

Quaternions are MuJoCo's ``(w, x, y, z)`` everywhere inside `sim`; observations convert to Isaac's
``(x, y, z, w)`` at the edge (`wxyz_to_xyzw`). Every function takes arrays of shape ``[..., 4]``
(or ``[..., 3]`` for vectors) so that a batch of environments is one call.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def quat_mul(a: Array, b: Array) -> Array:
    """Hamilton product ``a ⊗ b`` of ``[..., 4]`` wxyz quaternions."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


_CONJ = np.array([1.0, -1.0, -1.0, -1.0])


def quat_conj(q: Array) -> Array:
    """Conjugate of ``[..., 4]`` wxyz quaternions."""
    return q * _CONJ


def quat_from_angle_axis(angle: Array | float, axis: Array) -> Array:
    """Quaternion of a rotation by ``angle`` [...] radians about unit ``axis`` [..., 3]."""
    half = 0.5 * np.asarray(angle, dtype=np.float64)[..., None]
    return np.concatenate([np.cos(half), np.sin(half) * np.asarray(axis, dtype=np.float64)], axis=-1)


def quat_from_euler_zyx(roll: float, pitch: float, yaw: float) -> Array:
    """Isaac Gym's ``Quat.from_euler_zyx(roll, pitch, yaw)``: ``Rz(yaw) · Ry(pitch) · Rx(roll)``."""
    qx = quat_from_angle_axis(roll, np.array([1.0, 0.0, 0.0]))
    qy = quat_from_angle_axis(pitch, np.array([0.0, 1.0, 0.0]))
    qz = quat_from_angle_axis(yaw, np.array([0.0, 0.0, 1.0]))
    return quat_mul(qz, quat_mul(qy, qx))


def quat_rotate(q: Array, v: Array) -> Array:
    """Rotate vectors ``v`` [..., 3] by wxyz quaternions ``q`` [..., 4]."""
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)


def _cross(a: Array, b: Array) -> Array:
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def rotation_distance(q_obj: Array, q_goal: Array) -> Array:
    """Bi-DexHands rotation error ``rot = 2·asin(min(‖(q_obj ⊗ q_goal*)_xyz‖, 1))`` in radians, ``[...]``."""
    diff = quat_mul(q_obj, quat_conj(q_goal))
    return 2.0 * np.arcsin(np.clip(np.linalg.norm(diff[..., 1:], axis=-1), 0.0, 1.0))


def euler_xyz(q: Array) -> Array:
    """Roll, pitch, yaw [..., 3] of wxyz quaternions (``q = Rz·Ry·Rx``), each in (-π, π]."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def wxyz_to_xyzw(q: Array) -> Array:
    """Reorder MuJoCo ``(w, x, y, z)`` quaternions to Isaac's ``(x, y, z, w)``."""
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def randomize_rotation(rand0: Array | float, rand1: Array | float) -> Array:
    """Bi-DexHands ``randomize_rotation``: ``q(x, π·rand0) ⊗ q(y, π·rand1)``, rand in [-1, 1]."""
    qx = quat_from_angle_axis(np.pi * np.asarray(rand0), np.array([1.0, 0.0, 0.0]))
    qy = quat_from_angle_axis(np.pi * np.asarray(rand1), np.array([0.0, 1.0, 0.0]))
    return quat_mul(qx, qy)


def randomize_rotation_pen(rand0: Array | float, max_angle: float = 0.3) -> Array:
    """Bi-DexHands ``randomize_rotation_pen``: ``q(x, π/2 + rand0·max_angle) ⊗ q(z, π·rand0)``.

    The pen's long axis is its local z, so the result lies it roughly horizontal.
    """
    r = np.asarray(rand0, dtype=np.float64)
    qx = quat_from_angle_axis(0.5 * np.pi + r * max_angle, np.array([1.0, 0.0, 0.0]))
    qz = quat_from_angle_axis(np.pi * r, np.array([0.0, 0.0, 1.0]))
    return quat_mul(qx, qz)
