"""Rotations and the mount schema shared by the simulator, the bag layer, ground truth and the
nodes.

Pure numpy, no ROS.  Conventions: quaternions are ``xyzw`` (ROS order), unit norm; rotation
matrices ``(..., 3, 3)`` map child-frame vectors into the parent frame; Euler angles are
intrinsic Z-Y-X (yaw, pitch, roll), rad; frames follow REP 103 (x forward, y left, z up).

Mount schema (``/scene`` ``radar_mount``, and ``/tf_static``)::

    {"parent": "base_link", "child": "radar_link",
     "translation": [x, y, z] (m, radar_link origin in base_link),
     "rotation_xyzw": [x, y, z, w] (radar_link orientation in base_link)}
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .interfaces import BASE_FRAME_ID, RADAR_FRAME_ID

__all__ = [
    "quat_to_matrix",
    "euler_to_quat",
    "slerp",
    "rotation_matrix_to_quat_xyzw",
    "normalize_radar_mount",
    "yaw_of_quat",
]


def quat_to_matrix(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrix (..., 3, 3) from unit quaternion(s) (..., 4) in x, y, z, w order."""
    q = np.asarray(q_xyzw, float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(q, -1, 0)
    r = np.empty(q.shape[:-1] + (3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def euler_to_quat(roll: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Quaternion(s) (..., 4) xyzw of intrinsic Z-Y-X (yaw, then pitch, then roll) Euler angles,
    rad."""
    cr, sr = np.cos(np.asarray(roll) / 2), np.sin(np.asarray(roll) / 2)
    cp, sp = np.cos(np.asarray(pitch) / 2), np.sin(np.asarray(pitch) / 2)
    cy, sy = np.cos(np.asarray(yaw) / 2), np.sin(np.asarray(yaw) / 2)
    return np.stack(
        [
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy,
        ],
        axis=-1,
    )


def slerp(q0: np.ndarray, q1: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Shortest-arc spherical linear interpolation of unit quaternions (xyzw).

    ``q0``, ``q1``: (..., 4); ``alpha``: (...,) in [0, 1] (0 gives q0, 1 gives q1 up to sign).
    Returns unit quaternions (..., 4).
    """
    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float)
    q0 = q0 / np.linalg.norm(q0, axis=-1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    alpha = np.asarray(alpha, float)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    theta = np.arccos(dot)
    sin_theta = np.sin(theta)
    small = sin_theta < 1e-6
    safe = np.where(small, 1.0, sin_theta)
    w0 = np.where(small, 1.0 - alpha, np.sin((1.0 - alpha) * theta) / safe)
    w1 = np.where(small, alpha, np.sin(alpha * theta) / safe)
    q = w0 * q0 + w1 * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def rotation_matrix_to_quat_xyzw(rot: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices -> (N, 4) unit quaternions xyzw (w >= 0)."""
    r = np.asarray(rot, dtype=np.float64)
    m00, m11, m22 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    # Four candidate squared magnitudes; take the largest for numerical stability.
    cand = np.stack(
        [1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22, 1 + m00 + m11 + m22],
        axis=1,
    )
    k = np.argmax(cand, axis=1)
    q = np.empty((r.shape[0], 4))
    for idx in range(4):
        sel = k == idx
        if not sel.any():
            continue
        rs = r[sel]
        t = np.sqrt(np.maximum(cand[sel, idx], 1e-300))
        half = 0.5 / t
        if idx == 0:
            q[sel] = np.stack(
                [
                    0.5 * t,
                    (rs[:, 0, 1] + rs[:, 1, 0]) * half,
                    (rs[:, 0, 2] + rs[:, 2, 0]) * half,
                    (rs[:, 2, 1] - rs[:, 1, 2]) * half,
                ],
                axis=1,
            )
        elif idx == 1:
            q[sel] = np.stack(
                [
                    (rs[:, 0, 1] + rs[:, 1, 0]) * half,
                    0.5 * t,
                    (rs[:, 1, 2] + rs[:, 2, 1]) * half,
                    (rs[:, 0, 2] - rs[:, 2, 0]) * half,
                ],
                axis=1,
            )
        elif idx == 2:
            q[sel] = np.stack(
                [
                    (rs[:, 0, 2] + rs[:, 2, 0]) * half,
                    (rs[:, 1, 2] + rs[:, 2, 1]) * half,
                    0.5 * t,
                    (rs[:, 1, 0] - rs[:, 0, 1]) * half,
                ],
                axis=1,
            )
        else:
            q[sel] = np.stack(
                [
                    (rs[:, 2, 1] - rs[:, 1, 2]) * half,
                    (rs[:, 0, 2] - rs[:, 2, 0]) * half,
                    (rs[:, 1, 0] - rs[:, 0, 1]) * half,
                    0.5 * t,
                ],
                axis=1,
            )
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 3] < 0] *= -1
    return q


def normalize_radar_mount(
    mount: Mapping[str, Any], default_child: str = RADAR_FRAME_ID
) -> dict[str, Any]:
    """Validate a mount dict ``{parent, child, translation[3], rotation_xyzw[4]}`` and fill
    defaults.

    Raises ``ValueError`` with one sentence for a malformed mount.
    """
    if not isinstance(mount, Mapping):
        raise ValueError(f"radar_mount must be a mapping, got {type(mount).__name__}")
    missing = [k for k in ("translation", "rotation_xyzw") if k not in mount]
    if missing:
        raise ValueError(
            f"radar_mount lacks {' and '.join(missing)} (keys: parent, child, translation,"
            " rotation_xyzw)"
        )
    try:
        translation = [float(x) for x in mount["translation"]]
        rotation = [float(x) for x in mount["rotation_xyzw"]]
    except (TypeError, ValueError):
        raise ValueError("radar_mount translation and rotation_xyzw must be numbers") from None
    if len(translation) != 3 or len(rotation) != 4:
        raise ValueError(
            "radar_mount needs translation [x, y, z] and rotation_xyzw [x, y, z, w], got"
            f" {len(translation)} and {len(rotation)} numbers"
        )
    if not np.all(np.isfinite(translation + rotation)) or np.linalg.norm(rotation) == 0:
        raise ValueError("radar_mount values must be finite and the quaternion non-zero")
    parent = str(mount.get("parent", BASE_FRAME_ID))
    child = str(mount.get("child", default_child))
    if not parent or not child:
        raise ValueError("radar_mount parent and child frames must be non-empty")
    return {
        "parent": parent,
        "child": child,
        "translation": translation,
        "rotation_xyzw": rotation,
    }


def yaw_of_quat(q_xyzw: np.ndarray) -> np.ndarray:
    """Yaw (rotation about z, rad, positive counter-clockwise) of quaternion(s) (..., 4) xyzw."""
    q = np.asarray(q_xyzw, float)
    x, y, z, w = np.moveaxis(q, -1, 0)
    return np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
