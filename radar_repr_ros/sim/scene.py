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

from radar_repr_ros.geometry import (  # noqa: F401 (euler_to_quat re-exported)
    euler_to_quat,
    normalize_radar_mount,
    quat_to_matrix,
)


def finite_vector(value: Any, length: int, what: str) -> np.ndarray:
    """``value`` as a float64 vector of ``length`` finite numbers; ValueError naming ``what``."""
    try:
        vector = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be {length} numbers") from None
    if vector.shape != (length,) or not np.all(np.isfinite(vector)):
        raise ValueError(f"{what} must be {length} finite numbers, got {_short(value)}")
    return vector


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _finite_number(value: Any, what: str, minimum: float | None = None) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
        raise ValueError(f"{what} must be a number, got {_short(value)}")
    number = float(value)
    if not math.isfinite(number) or (minimum is not None and number < minimum):
        bound = "" if minimum is None else f" and >= {minimum:g}"
        raise ValueError(f"{what} must be finite{bound}, got {_short(value)}")
    return number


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
        if not isinstance(self.name, str) or not isinstance(self.kind, str):
            raise ValueError(f"plane {_short(self.name)}: name and kind must be strings")
        what = f"plane {self.name!r}"
        self.center = finite_vector(self.center, 3, f"{what} center")
        n = finite_vector(self.normal, 3, f"{what} normal")
        u = finite_vector(self.u_axis, 3, f"{what} u_axis")
        if not isinstance(self.material, str) or self.material not in MATERIALS:
            raise ValueError(f"plane {self.name!r}: unknown material {self.material!r}")
        if np.linalg.norm(n) == 0 or np.linalg.norm(u) == 0:
            raise ValueError(f"plane {self.name!r}: zero normal or u axis")
        n = n / np.linalg.norm(n)
        u = u - n * (u @ n)  # keep u in the plane
        if np.linalg.norm(u) < 1e-9:
            raise ValueError(f"plane {self.name!r}: u axis parallel to the normal")
        self.normal = n
        self.u_axis = u / np.linalg.norm(u)
        self.half_extent = finite_vector(self.half_extent, 2, f"{what} half_extent")
        if np.any(self.half_extent < 0):
            raise ValueError(f"{what}: half_extent must be >= 0")
        if not isinstance(self.two_sided, (bool, np.bool_)):
            raise ValueError(f"{what}: two_sided must be true or false")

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
        if not isinstance(self.name, str) or not isinstance(self.kind, str):
            raise ValueError(f"point {_short(self.name)}: name and kind must be strings")
        what = f"point {self.name!r}"
        self.position = finite_vector(self.position, 3, f"{what} position")
        try:
            self.rcs_m2 = _finite_number(self.rcs_m2, "RCS", minimum=0.0)
        except ValueError:
            raise ValueError(f"{what}: RCS must be finite and >= 0") from None
        self.beam_exponent = _finite_number(
            self.beam_exponent, f"{what} beam_exponent", minimum=0.0
        )
        if self.axis is not None:
            a = finite_vector(self.axis, 3, f"{what} axis")
            if np.linalg.norm(a) == 0:
                raise ValueError(f"{what}: zero axis")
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
        self.translation = finite_vector(self.translation, 3, "radar_mount translation")
        q = finite_vector(self.rotation_xyzw, 4, "radar_mount rotation_xyzw")
        if np.linalg.norm(q) == 0:
            raise ValueError("radar_mount rotation_xyzw must be a non-zero quaternion")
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
        """The mount of a ``radar_mount`` dict, checked by the one mount schema
        (:func:`radar_repr_ros.geometry.normalize_radar_mount`); ValueError otherwise."""
        mount = normalize_radar_mount(d)
        return cls(
            translation=mount["translation"],
            rotation_xyzw=mount["rotation_xyzw"],
            parent=mount["parent"],
            child=mount["child"],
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
        """The scene of a ``/scene`` dict (the module docstring's schema); ValueError with one
        sentence for a malformed one (:func:`check_scene_dict` checks the same fields)."""
        if not isinstance(d, Mapping):
            raise ValueError(f"a scene must be a JSON object, got {type(d).__name__}")
        try:
            planes, points = _planes(d["planes"]), _points(d["points"])
            task_walls, target = _references(d, planes, points)
            return cls(
                name=d["name"],
                seed=int(d["seed"]),
                frame_id=d.get("frame_id", "mocap"),
                planes=planes,
                points=points,
                radar_mount=RadarMount.from_dict(d["radar_mount"]),
                task_walls=task_walls,
                target=target,
            )
        except (KeyError, TypeError) as exc:
            raise ValueError(f"invalid scene description: {exc}") from None


def _planes(value: Any) -> list[Plane]:
    if not isinstance(value, list) or not all(isinstance(p, Mapping) for p in value):
        raise ValueError("scene planes must be a list of objects")
    return [Plane(**p) for p in value]


def _points(value: Any) -> list[PointScatterer]:
    if not isinstance(value, list) or not all(isinstance(p, Mapping) for p in value):
        raise ValueError("scene points must be a list of objects")
    return [PointScatterer(**p) for p in value]


def _references(
    d: Mapping[str, Any], planes: list[Plane] | None, points: list[PointScatterer] | None
) -> tuple[list[str], str | None]:
    """The scene's ``task_walls`` (plane names) and ``target`` (a point's name, or None), each
    checked against the planes and points given (None: the scene has none)."""
    task_walls, target = d.get("task_walls", []), d.get("target")
    if not isinstance(task_walls, list) or not all(isinstance(w, str) for w in task_walls):
        raise ValueError("scene task_walls must be a list of plane names")
    missing = sorted(set(task_walls) - {p.name for p in planes or []})
    if missing:
        raise ValueError(f"scene task_walls name planes it lacks: {', '.join(missing)}")
    if target is not None:
        if not isinstance(target, str) or target not in {p.name for p in points or []}:
            raise ValueError(f"scene target {_short(target)} is not one of its points")
    return list(task_walls), target


def check_scene_dict(scene: Any) -> dict[str, Any]:
    """The ``/scene`` dict, its fields that consumers read checked (ValueError, one sentence).

    A scene may be any JSON object (an imported bag's carries provenance only); the fields of
    the module docstring's schema that it has must be well formed: ``radar_mount`` (the mount
    schema: translation 3 finite numbers, rotation_xyzw a non-zero quaternion of 4), ``planes``,
    ``points``, and ``task_walls`` / ``target`` naming its planes and points.  A task scene (task
    walls or a target: ground truth is computed from it) must parse as a whole
    (:meth:`Scene.from_dict`).  Returns a plain copy of ``scene``.
    """
    if not isinstance(scene, Mapping):
        raise ValueError(f"a scene must be a JSON object, got {type(scene).__name__}")
    try:
        if "radar_mount" in scene:
            normalize_radar_mount(scene["radar_mount"])
        planes = _planes(scene["planes"]) if "planes" in scene else None
        points = _points(scene["points"]) if "points" in scene else None
        task_walls, target = _references(scene, planes, points)
    except TypeError as exc:  # Plane(**p) with unknown or missing keys
        raise ValueError(f"invalid scene description: {exc}") from None
    if task_walls or target:
        Scene.from_dict(scene)
    return dict(scene)


# --- rotations ------------------------------------------------------------------------------

# quat_to_matrix and euler_to_quat live in radar_repr_ros.geometry (imported above).


def radar_poses(
    base_positions: np.ndarray, base_quats_xyzw: np.ndarray, mount: RadarMount
) -> tuple[np.ndarray, np.ndarray]:
    """Radar origin (..., 3) and rotation radar_link -> mocap (..., 3, 3) from base_link poses."""
    r_base = quat_to_matrix(base_quats_xyzw)
    origin = np.asarray(base_positions) + r_base @ mount.translation
    return origin, r_base @ mount.rotation
