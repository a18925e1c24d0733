"""Attitude maths in numpy: ZYX Euler angles, unit quaternions and rotation helpers.

Conventions: quaternions are ordered w, x, y, z and rotate body (FRD) to world (NED); Euler
angles are ZYX (roll, pitch, yaw).  Every function is vectorised over leading batch axes
(trailing axis 3 for vectors and angles, 4 for quaternions).

This module holds no control law: the oracle (:mod:`designer.reference`), the plants and
controllers of the simulation, the flight-log metrics and ``designer verify`` share it.
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi
COS_PITCH_MIN = 0.05  # floor of cos(pitch) in the Euler-rate map (gimbal lock)


def wrap_angle(x: np.ndarray) -> np.ndarray:
    """Angle in [-pi, pi)."""
    return x - TWO_PI * np.floor((x + np.pi) / TWO_PI)


# ----------------------------------------------------------------------------- Euler angles


def euler_from_quaternion(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (..., 3) of unit quaternions (..., 4) ordered w, x, y, z."""
    w, x, y, z = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([roll, pitch, yaw], axis=-1)


def quaternion_from_euler(eta: np.ndarray) -> np.ndarray:
    """Unit quaternion w, x, y, z of ZYX Euler angles."""
    eta = np.asarray(eta, dtype=float)
    cr, sr = np.cos(eta[..., 0] / 2), np.sin(eta[..., 0] / 2)
    cp, sp = np.cos(eta[..., 1] / 2), np.sin(eta[..., 1] / 2)
    cy, sy = np.cos(eta[..., 2] / 2), np.sin(eta[..., 2] / 2)
    return np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )


def euler_rates_from_body(eta: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """eta' = W(eta) omega (ZYX), with cos(pitch) floored at COS_PITCH_MIN."""
    sr, cr = np.sin(eta[..., 0]), np.cos(eta[..., 0])
    cp = np.maximum(np.cos(eta[..., 1]), COS_PITCH_MIN)
    sp = np.sin(eta[..., 1])
    p, q, r = omega[..., 0], omega[..., 1], omega[..., 2]
    t = sr * q + cr * r
    return np.stack([p + t * sp / cp, cr * q - sr * r, t / cp], axis=-1)


def body_from_euler_rates(eta: np.ndarray, eta_dot: np.ndarray) -> np.ndarray:
    """omega = W(eta)^-1 eta' for ZYX Euler angles."""
    sr, cr = np.sin(eta[..., 0]), np.cos(eta[..., 0])
    sp, cp = np.sin(eta[..., 1]), np.cos(eta[..., 1])
    dr, dp, dy = eta_dot[..., 0], eta_dot[..., 1], eta_dot[..., 2]
    return np.stack([dr - sp * dy, cr * dp + sr * cp * dy, -sr * dp + cr * cp * dy], axis=-1)


# ----------------------------------------------------------------------------- quaternions


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) quaternions ordered w, x, y, z."""
    a, b = np.asarray(a), np.asarray(b)
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bw - ax * bx - ay * by - az * bz
    out[..., 1] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 2] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 3] = aw * bz + ax * by - ay * bx + az * bw
    return out


def quat_exp(v: np.ndarray) -> np.ndarray:
    """Unit quaternion of the rotation vector v (..., 3)."""
    vx, vy, vz = v[..., 0], v[..., 1], v[..., 2]
    ang = np.sqrt(vx * vx + vy * vy + vz * vz)
    half = 0.5 * ang
    # sin(half)/ang, with its limit 1/2 (series to 4th order for tiny angles)
    small = ang < 1e-4
    k = np.where(small, 0.5 - ang * ang / 48.0, np.sin(half) / np.where(small, 1.0, ang))
    out = np.empty(v.shape[:-1] + (4,))
    out[..., 0] = np.cos(half)
    out[..., 1], out[..., 2], out[..., 3] = k * vx, k * vy, k * vz
    return out


def attitude_error(q: np.ndarray, q_d: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (..., 3) of the error quaternion conj(q_d) * q, rad."""
    qe = quat_mul(np.asarray(q_d) * np.array([1.0, -1.0, -1.0, -1.0]), np.asarray(q))
    qe /= np.linalg.norm(qe, axis=-1, keepdims=True)
    return euler_from_quaternion(qe)


# ----------------------------------------------------------------------------- rotations


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (3), broadcasting; faster than numpy.cross for small batches."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def down_in_body(q: np.ndarray) -> np.ndarray:
    """World z (down) expressed in the body frame: R(q)^T e_z."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3,))
    out[..., 0] = 2 * (x * z - w * y)
    out[..., 1] = 2 * (y * z + w * x)
    out[..., 2] = 1 - 2 * (x * x + y * y)
    return out


def rotate_to_world(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q) v for body vectors v."""
    qv = np.concatenate([np.zeros(v.shape[:-1] + (1,)), v], axis=-1)
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return quat_mul(quat_mul(q, qv), conj)[..., 1:]
