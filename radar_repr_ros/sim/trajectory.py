"""Smooth 6-DOF drone trajectories of ``base_link`` in the ``mocap`` frame.

A :class:`Trajectory` is sampled on a regular grid (default 100 Hz) and evaluated anywhere in
between with C2 cubic splines, so that the simulator can ask for the pose at each of the 256
chirp times of a frame (drone motion during the 27.6 ms frame) and the MOCAP stream can be
sampled at ~100 Hz.  Attitude is stored as roll, pitch, yaw (intrinsic Z-Y-X, yaw unwrapped).
Pure numpy/scipy, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from radar_repr_ros.sim.scene import euler_to_quat, quat_to_matrix

GRAVITY = 9.81  # m/s^2


@dataclass
class Trajectory:
    """Sampled trajectory: ``times_s (T,)``, ``positions (T, 3)`` m, ``euler (T, 3)`` rad (roll,
    pitch, yaw)."""

    times_s: np.ndarray
    positions: np.ndarray
    euler: np.ndarray

    def __post_init__(self) -> None:
        self.times_s = np.asarray(self.times_s, float)
        self.positions = np.asarray(self.positions, float)
        self.euler = np.asarray(self.euler, float)
        if self.times_s.ndim != 1 or len(self.times_s) < 4 or np.any(np.diff(self.times_s) <= 0):
            raise ValueError(
                "trajectory times must be strictly increasing with at least 4 samples"
            )
        from scipy.interpolate import CubicSpline  # on first use: it costs ~1 s of import time

        self._pos_spline = CubicSpline(self.times_s, self.positions, axis=0)
        self._eul_spline = CubicSpline(self.times_s, self.euler, axis=0)

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1] - self.times_s[0])

    def _check(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        if np.any(t < self.times_s[0] - 1e-9) or np.any(t > self.times_s[-1] + 1e-9):
            raise ValueError("time outside the trajectory")
        return t

    def position(self, t: np.ndarray) -> np.ndarray:
        """Position(s) (..., 3) of base_link at times ``t`` (s)."""
        return self._pos_spline(self._check(t))

    def velocity(self, t: np.ndarray) -> np.ndarray:
        """Velocity (..., 3) m/s in the mocap frame."""
        return self._pos_spline(self._check(t), 1)

    def euler_at(self, t: np.ndarray) -> np.ndarray:
        return self._eul_spline(self._check(t))

    def quaternion(self, t: np.ndarray) -> np.ndarray:
        """Orientation quaternion(s) (..., 4), x y z w, base_link -> mocap."""
        e = self.euler_at(t)
        return euler_to_quat(e[..., 0], e[..., 1], e[..., 2])

    def rotation(self, t: np.ndarray) -> np.ndarray:
        return quat_to_matrix(self.quaternion(t))


def ou_process(
    rng: np.random.Generator, n: int, dt: float, sigma: float, tau_s: float
) -> np.ndarray:
    """Ornstein-Uhlenbeck noise (stationary std ``sigma``, correlation time ``tau_s``), shape
    (n,)."""
    a = np.exp(-dt / tau_s)
    b = sigma * np.sqrt(1 - a * a)
    out = np.empty(n)
    x = rng.normal(0.0, sigma)
    for i, e in enumerate(rng.normal(0.0, 1.0, n)):
        x = a * x + b * e
        out[i] = x
    return out


def attitude_from_motion(
    times_s: np.ndarray, positions: np.ndarray, yaw: np.ndarray, drag_per_s: float = 0.35
) -> np.ndarray:
    """Quadrotor attitude that produces the commanded horizontal acceleration.

    A multirotor tilts its thrust vector to accelerate and to balance drag: nose down (positive
    pitch, REP 103) to accelerate forward, roll right (positive roll) to accelerate left... in
    body axes: ``pitch = atan((a_x + k v_x) / g)``, ``roll = -atan((a_y + k v_y) / g)``.
    Returns euler (T, 3) = roll, pitch, yaw.
    """
    dt = np.gradient(times_s)
    vel = np.gradient(positions, axis=0) / dt[:, None]
    acc = np.gradient(vel, axis=0) / dt[:, None]
    c, s = np.cos(yaw), np.sin(yaw)
    # world -> body (yaw only) for the horizontal components
    ax = c * acc[:, 0] + s * acc[:, 1]
    ay = -s * acc[:, 0] + c * acc[:, 1]
    vx = c * vel[:, 0] + s * vel[:, 1]
    vy = -s * vel[:, 0] + c * vel[:, 1]
    pitch = np.arctan((ax + drag_per_s * vx) / GRAVITY)
    roll = -np.arctan((ay + drag_per_s * vy) / GRAVITY)
    return np.stack([roll, pitch, yaw], axis=1)


def smooth(x: np.ndarray, dt: float, sigma_s: float) -> np.ndarray:
    """Gaussian smoothing along time (axis 0) with a kernel of ``sigma_s`` seconds."""
    from scipy.ndimage import gaussian_filter1d

    return gaussian_filter1d(x, sigma_s / dt, axis=0, mode="nearest")


def min_jerk(u: np.ndarray) -> np.ndarray:
    """Minimum-jerk blend 10u^3 - 15u^4 + 6u^5 for u in [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u * u)
