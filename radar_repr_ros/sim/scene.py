"""Indoor scene description: planes (walls, floor, ceiling, shelves), point scatterers
(corner reflector, clutter) and the radar mounting.  Pure numpy, no ROS.

A :class:`Scene` serializes to a plain JSON dict that travels in every bag on ``/scene``, so
that ground truth (wall planes, reflector position, radar mounting in ``base_link``) can be
computed from the bag alone.  World frame: ``mocap`` (REP 103: x forward, y left, z up, m).

JSON schema (``Scene.to_dict()``)::

    {"name": str, "seed": int, "frame_id": "mocap",
     "planes": [{"name", "kind": "wall"|"floor"|"ceiling"|"shelf"|"clutter",
                 "center": [x,y,z], "normal": [nx,ny,nz] (unit, towards the side the radar is on),
                 "u_axis": [ux,uy,uz] (unit, in-plane),
                 "half_extent": [hu, hv] (m, along u and n x u),
                 "material": str, "two_sided": bool}],
     "points": [{"name", "kind": "corner_reflector"|"clutter"|"pole",
                 "position": [x,y,z], "rcs_m2": float,
                 "axis": [ax,ay,az] or null (boresight of a directive scatterer),
                 "beam_exponent": float (RCS ~ cos^n of the angle off axis)}],
     "radar_mount": {"parent": "base_link", "child": "radar_link",
                     "translation": [x,y,z], "rotation_xyzw": [x,y,z,w]},
     "task_walls": [plane names used for the distance-to-wall ground truth],
     "target": name of the corner reflector point or null}
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from radar_repr_ros.geometry import euler_to_quat, quat_to_matrix  # noqa: F401 (re-exported)


@dataclass(frozen=True)
class Material:
    """Backscatter model of a surface at 77-81 GHz.

    * diffuse: sigma0(theta) = ``diffuse_sigma0 * cos(theta)**diffuse_exponent`` (m^2 per m^2),
      theta the incidence angle from the normal;
    * specular (coherent, mirror-like): amplitude reflection coefficient ``reflectivity``, reduced
      by the Rayleigh roughness factor exp(-(4 pi h cos(theta) / lambda)^2 / 2) with rms height h.
    """

    diffuse_sigma0: float
    diffuse_exponent: float
    reflectivity: float
    roughness_rms_m: float


# Orders of magnitude from indoor mm-wave measurements.  At lambda = 3.8 mm the Rayleigh
# roughness factor exp(-(4 pi h / lambda)^2 / 2) decides between mirror and diffuse: painted
# plaster (h = 0.6 mm, factor 0.17) sits where the coherent specular return at the foot of the
# perpendicular and the diffuse return along the boresight are of the same order, so which
# wins depends on the yaw (the paper's range bias); concrete is rougher; metal racks, panels and
# glass are smooth mirrors and make the multipath ghosts.
MATERIALS: dict[str, Material] = {
    "plaster": Material(
        diffuse_sigma0=0.08, diffuse_exponent=1.5, reflectivity=0.45, roughness_rms_m=0.6e-3
    ),
    "concrete": Material(
        diffuse_sigma0=0.10, diffuse_exponent=1.5, reflectivity=0.50, roughness_rms_m=1.2e-3
    ),
    "floor": Material(
        diffuse_sigma0=0.03, diffuse_exponent=2.0, reflectivity=0.40, roughness_rms_m=0.6e-3
    ),
    "ceiling": Material(
        diffuse_sigma0=0.05, diffuse_exponent=1.5, reflectivity=0.30, roughness_rms_m=1.0e-3
    ),
    "metal": Material(
        diffuse_sigma0=0.02, diffuse_exponent=3.0, reflectivity=0.95, roughness_rms_m=0.05e-3
    ),
    "cardboard": Material(
        diffuse_sigma0=0.12, diffuse_exponent=1.0, reflectivity=0.25, roughness_rms_m=1.5e-3
    ),
    "glass": Material(
        diffuse_sigma0=0.005, diffuse_exponent=3.0, reflectivity=0.60, roughness_rms_m=0.01e-3
    ),
    # pyramidal RF absorber of a calibration bay: -40 dB reflectivity at 77 GHz
    "absorber": Material(
        diffuse_sigma0=0.001, diffuse_exponent=1.0, reflectivity=0.01, roughness_rms_m=2e-3
    ),
}


def trihedral_rcs_m2(edge_m: float, wavelength_m: float) -> float:
    """Peak RCS of a triangular trihedral corner reflector, 4 pi a^4 / (3 lambda^2), m^2."""
    return 4.0 * math.pi * edge_m**4 / (3.0 * wavelength_m**2)


@dataclass
class Plane:
    name: str
    kind: str
    center: np.ndarray
    normal: np.ndarray
    u_axis: np.ndarray
    half_extent: np.ndarray
    material: str = "plaster"
    two_sided: bool = False

    def __post_init__(self) -> None:
        self.center = np.asarray(self.center, float)
        n = np.asarray(self.normal, float)
        u = np.asarray(self.u_axis, float)
        if self.material not in MATERIALS:
            raise ValueError(f"plane {self.name!r}: unknown material {self.material!r}")
        if np.linalg.norm(n) == 0 or np.linalg.norm(u) == 0:
            raise ValueError(f"plane {self.name!r}: zero normal or u axis")
        n = n / np.linalg.norm(n)
        u = u - n * (u @ n)  # keep u in the plane
        if np.linalg.norm(u) < 1e-9:
            raise ValueError(f"plane {self.name!r}: u axis parallel to the normal")
        self.normal = n
        self.u_axis = u / np.linalg.norm(u)
        self.half_extent = np.asarray(self.half_extent, float)

    @property
    def v_axis(self) -> np.ndarray:
        return np.cross(self.normal, self.u_axis)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of ``points`` (..., 3) to the (infinite) plane, m; positive on the
        normal side."""
        return (np.asarray(points) - self.center) @ self.normal

    def contains_projection(self, points: np.ndarray) -> np.ndarray:
        """Whether the foot of the perpendicular from ``points`` (..., 3) lies on the rectangle."""
        rel = np.asarray(points) - self.center
        return (np.abs(rel @ self.u_axis) <= self.half_extent[0]) & (
            np.abs(rel @ self.v_axis) <= self.half_extent[1]
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "center": self.center.tolist(),
            "normal": self.normal.tolist(),
            "u_axis": self.u_axis.tolist(),
            "half_extent": self.half_extent.tolist(),
            "material": self.material,
            "two_sided": bool(self.two_sided),
        }


@dataclass
class PointScatterer:
    name: str
    kind: str
    position: np.ndarray
    rcs_m2: float
    axis: np.ndarray | None = None
    beam_exponent: float = 0.0

    def __post_init__(self) -> None:
        self.position = np.asarray(self.position, float)
        if not (self.rcs_m2 >= 0 and math.isfinite(self.rcs_m2)):
            raise ValueError(f"point {self.name!r}: RCS must be finite and >= 0")
        if self.axis is not None:
            a = np.asarray(self.axis, float)
            self.axis = a / np.linalg.norm(a)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "position": self.position.tolist(),
            "rcs_m2": float(self.rcs_m2),
            "axis": None if self.axis is None else self.axis.tolist(),
            "beam_exponent": float(self.beam_exponent),
        }


@dataclass
class RadarMount:
    """Pose of ``radar_link`` in ``base_link`` (REP 103)."""

    translation: np.ndarray = field(default_factory=lambda: np.array([0.12, 0.0, -0.04]))
    rotation_xyzw: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    parent: str = "base_link"
    child: str = "radar_link"

    def __post_init__(self) -> None:
        self.translation = np.asarray(self.translation, float)
        q = np.asarray(self.rotation_xyzw, float)
        self.rotation_xyzw = q / np.linalg.norm(q)

    @property
    def rotation(self) -> np.ndarray:
        return quat_to_matrix(self.rotation_xyzw)

    def to_dict(self) -> dict[str, Any]:
        return {
            "parent": self.parent,
            "child": self.child,
            "translation": self.translation.tolist(),
            "rotation_xyzw": self.rotation_xyzw.tolist(),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RadarMount:
        return cls(
            translation=d["translation"],
            rotation_xyzw=d["rotation_xyzw"],
            parent=d.get("parent", "base_link"),
            child=d.get("child", "radar_link"),
        )


@dataclass
class Scene:
    name: str
    seed: int
    planes: list[Plane] = field(default_factory=list)
    points: list[PointScatterer] = field(default_factory=list)
    radar_mount: RadarMount = field(default_factory=RadarMount)
    task_walls: list[str] = field(default_factory=list)
    target: str | None = None
    frame_id: str = "mocap"

    def plane(self, name: str) -> Plane:
        for p in self.planes:
            if p.name == name:
                return p
        raise KeyError(name)

    def point(self, name: str) -> PointScatterer:
        for p in self.points:
            if p.name == name:
                return p
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "seed": int(self.seed),
            "frame_id": self.frame_id,
            "planes": [p.to_dict() for p in self.planes],
            "points": [p.to_dict() for p in self.points],
            "radar_mount": self.radar_mount.to_dict(),
            "task_walls": list(self.task_walls),
            "target": self.target,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Scene:
        try:
            return cls(
                name=d["name"],
                seed=int(d["seed"]),
                frame_id=d.get("frame_id", "mocap"),
                planes=[Plane(**p) for p in d["planes"]],
                points=[PointScatterer(**p) for p in d["points"]],
                radar_mount=RadarMount.from_dict(d["radar_mount"]),
                task_walls=list(d.get("task_walls", [])),
                target=d.get("target"),
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"invalid scene description: {exc}") from None


# --- rotations ------------------------------------------------------------------------------

# quat_to_matrix and euler_to_quat live in radar_repr_ros.geometry (imported above).


def radar_poses(
    base_positions: np.ndarray, base_quats_xyzw: np.ndarray, mount: RadarMount
) -> tuple[np.ndarray, np.ndarray]:
    """Radar origin (..., 3) and rotation radar_link -> mocap (..., 3, 3) from base_link poses."""
    r_base = quat_to_matrix(base_quats_xyzw)
    origin = np.asarray(base_positions) + r_base @ mount.translation
    return origin, r_base @ mount.rotation
