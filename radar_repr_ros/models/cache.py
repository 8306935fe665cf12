"""Preprocessed-data cache: the DSP runs once per bag, into memory-mapped ``.npy`` arrays.

``<cache_dir>/<bag name>-<key>/`` with ``key`` = 16 hex digits of SHA-256 over the bag's absolute
path, the size and mtime of its files, the radar-config hash, the map scalings and
``CACHE_VERSION``; a new simulation of the same path therefore gets a new entry.  Arrays
(F frames):

* ``rd.npy`` (F, R, D) float16: RD map after :func:`default_scaling` ("rd"), in (0, 1);
* ``ra.npy`` (F, R, A) float16: Capon RA map after :func:`default_scaling` ("ra"), in (0, 1);
* ``pair.npy`` (F, V, S) complex64: the first TX1 + TX2 chirp pair (the chirp models' input);
* ``stamps.npy`` (F,) int64; ``truth.npz``: ground truth of the bag's tasks with validity masks;
* ``meta.json``: bag path, frames, scenario, tasks, generator recipe, config (and its hash),
  scalings.

OPEN: float16 for the scaled maps halves the page-cache footprint; the rounding (<= 2.5e-4 in
(0, 1)) is far below the reconstruction errors.  An entry is written to a temporary folder and
renamed into place when complete, so an interrupted build never leaves a half entry behind.

Default cache dir: ``$RADAR_REPR_CACHE`` or ``~/.cache/radar_repr_ros`` (outside the repository);
``scripts/reproduce_models.sh`` uses ``bags/cache`` (git-ignored with ``bags/``).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from radar_repr_ros.jsonio import load_json_file

CACHE_VERSION = 1


def default_cache_dir() -> Path:
    env = os.environ.get("RADAR_REPR_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "radar_repr_ros"


def _bag_fingerprint(path: Path) -> list:
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    return [[p.name, p.stat().st_size, p.stat().st_mtime_ns] for p in files]


@dataclass
class CacheEntry:
    """An opened cache entry (arrays are read-only memmaps)."""

    root: Path
    meta: dict
    rd: np.ndarray
    ra: np.ndarray
    pair: np.ndarray
    stamps: np.ndarray
    truth: dict

    def __len__(self) -> int:
        return int(self.stamps.shape[0])

    @classmethod
    def open(cls, root: Path) -> CacheEntry:
        """Open an entry; arrays are read with ``allow_pickle=False`` (an object array is refused,
        never unpickled).  ValueError naming the entry when one of its files is unreadable."""
        try:
            meta = load_json_file(root / "meta.json")
            with np.load(root / "truth.npz", allow_pickle=False) as z:
                truth = {k: z[k] for k in z.files}
            rd, ra, pair = (
                np.load(root / f"{name}.npy", mmap_mode="r", allow_pickle=False)
                for name in ("rd", "ra", "pair")
            )
            stamps = np.load(root / "stamps.npy", allow_pickle=False)
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            from radar_repr_ros.models.weights import exception_reason

            raise ValueError(
                f"cache entry {root} is unreadable ({exception_reason(exc)}); "
                "delete it to rebuild it"
            ) from None
        return cls(root, meta, rd, ra, pair, stamps, truth)


def build_cache(
    bag: str | os.PathLike,
    cache_dir: str | os.PathLike | None = None,
    *,
    progress: Callable[[int], None] | None = None,
    batch_frames: int = 16,
) -> CacheEntry:
    """Open the cache entry of ``bag``, building it first when missing (module docstring)."""
    from radar_repr_ros.bag.reader import RadarBagReader
    from radar_repr_ros.dsp import RadarDSP
    from radar_repr_ros.models.inputs import default_params, first_chirp_pair, scale_map
    from radar_repr_ros.models.weights import config_hash
    from radar_repr_ros.tasks.evaluate import bag_tasks, iter_batches
    from radar_repr_ros.tasks.ground_truth import ground_truth

    bag = Path(bag).resolve()
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    with RadarBagReader(bag) as reader:
        cfg = reader.config
        params = default_params("rd", cfg)
        key_src = json.dumps(
            [str(bag), _bag_fingerprint(bag), config_hash(cfg), params, CACHE_VERSION]
        )
        key = hashlib.sha256(key_src.encode()).hexdigest()[:16]
        root = cache_dir / f"{bag.name}-{key}"
        if (root / "meta.json").is_file():
            entry = CacheEntry.open(root)
            if progress is not None:
                progress(len(entry))
            return entry
        tmp = cache_dir / f".{root.name}.{os.getpid()}.partial"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir(parents=True)
        try:
            n = reader.frame_count
            r, d, a = cfg.num_samples, cfg.num_chirps, cfg.num_angle_bins
            rd = np.lib.format.open_memmap(tmp / "rd.npy", "w+", np.float16, (n, r, d))
            ra = np.lib.format.open_memmap(tmp / "ra.npy", "w+", np.float16, (n, r, a))
            pair = np.lib.format.open_memmap(
                tmp / "pair.npy", "w+", np.complex64, (n, cfg.num_virtual, cfg.num_samples)
            )
            stamps = []
            dsp = RadarDSP(cfg)
            done = 0
            for first, st, cubes in iter_batches(reader, batch_frames):
                if first + len(st) > n:
                    raise ValueError(f"bag {bag}: more frames than its summary's {n}")
                m_rd, m_ra = dsp.maps(cubes)
                rd[first : first + len(st)] = scale_map(m_rd, params["rd_scaling"])
                ra[first : first + len(st)] = scale_map(m_ra, params["ra_scaling"])
                pair[first : first + len(st)] = first_chirp_pair(cubes)
                stamps.append(st)
                done = first + len(st)
                if progress is not None:
                    progress(len(st))
            if done != n:
                raise ValueError(f"bag {bag}: decoded {done} frames, its summary says {n}")
            rd.flush(), ra.flush(), pair.flush()
            del rd, ra, pair
            stamps_arr = np.concatenate(stamps) if stamps else np.zeros(0, np.int64)
            np.save(tmp / "stamps.npy", stamps_arr)
            scene = reader.scene or {}
            tasks = bag_tasks(scene)
            truth: dict[str, np.ndarray] = {}
            if tasks:
                pose_ns, pos, quat = reader.read_poses()
                gt = ground_truth(pose_ns, pos, quat, stamps_arr, scene, cfg)
                for t in tasks:
                    truth[t] = gt[t]
                    truth[f"{t}_valid"] = gt[f"{t}_valid"]
            np.savez(tmp / "truth.npz", **truth)
            meta = {
                "bag": str(bag),
                "frames": int(n),
                "scenario": scene.get("name", "?"),
                "tasks": tasks,
                "generator": scene.get("generator"),
                "config": cfg.to_dict(),
                "config_hash": config_hash(cfg),
                "scalings": params,
                "cache_version": CACHE_VERSION,
            }
            (tmp / "meta.json").write_text(json.dumps(meta, indent=1, default=str))
            if root.exists():
                shutil.rmtree(root)
            os.replace(tmp, root)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    return CacheEntry.open(root)
