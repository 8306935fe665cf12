"""One DSP object for every entry point: :class:`RadarDSP`.

The DSP node, the baseline node, ``radar-repr evaluate`` and the training cache all need the
same maps of the same cubes.  :class:`RadarDSP` fixes the configuration, the engine, the
windows and the Capon options once, owns the buffers, then computes per frame or per batch::

    dsp = RadarDSP(config)                       # engine "fused" where it applies
    rd, ra = dsp.maps(cube)                      # (C, V, S) -> (S, C), (S, A) float32
    rd, ra = dsp.maps(cubes)                     # (N, C, V, S) -> (N, S, C), (N, S, A)
    det = dsp.detect(cube, rd_map=rd, ra_map=ra)  # DETECTION_DTYPE, reusing the maps
    for rd, ra in dsp.iter_maps(batches, workers=2):   # second core: a worker process
        ...
    dsp.close()                                  # or ``with RadarDSP(config) as dsp:``

Two engines, one set of numbers (RD mean amplitude in ADC counts, Capon power in counts^2):

* ``"fused"`` (default where it applies: numba importable, Hann or no Doppler window,
  forward-backward Capon with loading >= 1e-3, no Doppler compensation or clutter removal):
  float32, one 2-D FFT (``backend``: torch's MKL, or scipy.fft) and one compiled pass per
  frame, :mod:`radar_repr_ros.dsp.fused`;
* ``"reference"``: float64 numpy, every option, :mod:`radar_repr_ros.dsp.reference`; the
  ground truth of the tests.

The fused engine gives RD to float32 rounding of the reference and Capon within the
tolerance that ``test/test_dsp_engines.py`` holds it to; a frame gives bit-identical maps
alone or inside a batch (the live node equals offline evaluation).

Threads.  ``threads=1`` (default) pins torch's intra-op pool and the BLAS pool to one thread
*during this object's calls* (restored afterwards): the GEMMs here are tiny and a 2-thread
pool costs more in wake-ups than it saves.  Use the second core through
``iter_maps(..., workers=2)`` instead.  ``threads=None`` leaves the caller's settings alone.

Allocator.  ``tune_allocator=True`` (default) calls :func:`radar_repr_ros.dsp.tune_malloc`
once (process-wide glibc thresholds) so that the per-call temporaries of the FFTs reuse heap
pages instead of page-faulting fresh ``mmap`` pages on every frame.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp import cfar, reference
from radar_repr_ros.dsp.allocator import tune_malloc
from radar_repr_ros.dsp.calibration import ArrayCalibration
from radar_repr_ros.dsp.fused import fused_applies
from radar_repr_ros.dsp.fused.fft import load_torch, resolve_fft_backend
from radar_repr_ros.dsp.reference import CAPON_OPTIONS, check_capon_options
from radar_repr_ros.dsp.validation import (
    ensure_finite_output,
    run_with_input_check,
    validate_config,
    validate_cube,
)
from radar_repr_ros.dsp.windows import DEFAULT_WINDOW, window
from radar_repr_ros.dsp.worker import MapsWorker

__all__ = ["RadarDSP", "CAPON_OPTIONS", "ENGINES"]

#: ``engine=`` values: "auto" = "fused" where it applies, else "reference" (the attribute
#: ``engine`` says which one runs)
ENGINES = ("auto", "fused", "reference")


class RadarDSP:
    """RD map, Capon RA map and CFAR detections with options fixed at construction.

    Args:
        config: the radar configuration of every cube passed in.
        backend: FFT of the fused engine: "auto" (torch's MKL when torch imports), "numpy"
            (scipy.fft, no torch import) or "torch"; resolved once here.  The reference
            engine always uses scipy.fft.
        range_window, doppler_window: window names (default periodic Hann, unit coherent gain).
        engine: "auto" (default), "fused" (ValueError where it does not apply) or
            "reference"; ``self.engine`` tells which one runs.
        threads: BLAS/torch threads during this object's calls (default 1), None = untouched.
        tune_allocator: raise glibc's mmap/trim thresholds once (default True).
        calibration: an :class:`radar_repr_ros.dsp.calibration.ArrayCalibration` of this board:
            every cube's virtual channel ``v`` is multiplied by its correction before the maps
            (both engines).  The range bias is not in the maps: the estimators subtract it
            (``calibration.corrected_range_m``).  None (default): the raw channels.
        **capon_options: ``forward_backward``, ``diagonal_loading``, ``doppler_compensation``,
            ``clutter_removal`` (see :func:`radar_repr_ros.dsp.reference.range_azimuth_map`).

    Raises:
        ValueError: bad config, backend, engine, threads, window or loading; TypeError:
        unknown Capon option.
    """

    def __init__(
        self,
        config: RadarConfig,
        *,
        backend: str = "auto",
        range_window: str | None = DEFAULT_WINDOW,
        doppler_window: str | None = DEFAULT_WINDOW,
        engine: str = "auto",
        threads: int | None = 1,
        tune_allocator: bool = True,
        calibration: ArrayCalibration | None = None,
        **capon_options: Any,
    ) -> None:
        self.config = validate_config(config)
        if calibration is not None:
            if not isinstance(calibration, ArrayCalibration):
                raise ValueError(
                    f"calibration must be an ArrayCalibration or None, got {type(calibration)}"
                )
            calibration.check_config(self.config)
        self.calibration = calibration
        self.capon_options = check_capon_options(capon_options)
        if threads is not None and (not isinstance(threads, (int, np.integer)) or threads < 1):
            raise ValueError(f"threads must be a positive integer or None, got {threads!r}")
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
        self.backend = resolve_fft_backend(backend)
        self.range_window = range_window
        self.doppler_window = doppler_window
        self.threads = None if threads is None else int(threads)
        self.tune_allocator = bool(tune_allocator)
        self.engine_request = engine
        # window() validates the names now rather than on the first frame
        self._w_range = window(range_window, self.config.num_samples)
        window(doppler_window, self.config.num_chirps)
        if self.tune_allocator:
            tune_malloc()
        self._fused: Any = None
        self._worker: MapsWorker | None = None
        self.engine = self._resolve_engine()

    # -- construction helpers ------------------------------------------------------------------
    def _settings(self) -> dict[str, Any]:
        """Keyword arguments that rebuild an equal object (used by the worker process)."""
        return dict(
            backend=self.backend,
            range_window=self.range_window,
            doppler_window=self.doppler_window,
            engine=self.engine_request,
            threads=self.threads,
            tune_allocator=self.tune_allocator,
            calibration=self.calibration,
            **self.capon_options,
        )

    def __repr__(self) -> str:
        return (
            f"RadarDSP(engine={self.engine!r}, backend={self.backend!r}, "
            f"threads={self.threads!r}, range_window={self.range_window!r}, "
            f"doppler_window={self.doppler_window!r}, calibrated={self.calibration is not None}, "
            f"{self.capon_options})"
        )

    def _resolve_engine(self) -> str:
        if self.engine_request == "reference":
            return "reference"
        fused = fused_applies(self.config, self.capon_options, self.doppler_window)
        if self.engine_request == "fused" and not fused:
            raise ValueError(
                "engine='fused' does not apply here: it needs numba, a Hann or rectangular "
                "Doppler window and the float32 Capon options (forward-backward, loading >= "
                "1e-3, no Doppler compensation or clutter removal)"
            )
        return "fused" if fused else "reference"

    def _threads(self) -> _ThreadPin:
        return _ThreadPin(self.threads, self.backend == "torch")

    def _engine(self) -> Any:
        if self._fused is None:
            from radar_repr_ros.dsp.fused.engine import FusedEngine  # loads numba

            self._fused = FusedEngine(
                self.config,
                self._w_range,
                self.doppler_window,
                self.capon_options["diagonal_loading"],
                backend=self.backend,
            )
        return self._fused

    def _reference_options(self) -> dict[str, Any]:
        return dict(range_window=self.range_window, **self.capon_options)

    # -- per frame / per batch -------------------------------------------------------------------
    def _calibrated(self, cubes: np.ndarray) -> np.ndarray:
        """``cubes`` with the calibration's channel correction (validated first, so a bad cube
        gets the usual message), or ``cubes`` unchanged without a calibration."""
        if self.calibration is None:
            return cubes
        validate_cube(cubes, self.config, check_values=False)
        return self.calibration.apply(cubes, axis=-2)

    def maps(self, cubes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """RD and Capon RA maps sharing one range FFT.

        Args:
            cubes: complex ADC cube ``(C, V, S)`` or batch ``(N, C, V, S)``.

        Returns:
            ``(rd, ra)`` float32, new arrays: ``(S, C)`` mean amplitude over antennas (ADC
            counts, Doppler fftshifted) and ``(S, A)`` Capon power (counts^2), or with a
            leading N.
        """
        cubes = self._calibrated(cubes)
        with self._threads():
            if self.engine == "reference":
                return reference.range_doppler_azimuth_maps(
                    cubes,
                    self.config,
                    doppler_window=self.doppler_window,
                    **self._reference_options(),
                )
            x, batched = validate_cube(cubes, self.config, check_values=False)
            c, _, s = self.config.cube_shape
            rd = np.empty((x.shape[0], s, c), dtype=np.float32)
            x0 = x if batched else x[0]
            ra = run_with_input_check(x0, lambda: self._engine().compute(x, rd, capon=True))
            ensure_finite_output(rd, x0)
            ensure_finite_output(ra, x0)  # huge finite input overflows the power to Inf
        return (rd, ra) if batched else (rd[0], ra[0])

    def rd(self, cubes: np.ndarray) -> np.ndarray:
        """RD map alone, float32 ``(S, C)`` or ``(N, S, C)``: exactly the ``rd`` of
        :meth:`maps`."""
        cubes = self._calibrated(cubes)
        with self._threads():
            if self.engine == "reference":
                return reference.range_doppler_map(
                    cubes,
                    self.config,
                    range_window=self.range_window,
                    doppler_window=self.doppler_window,
                )
            x, batched = validate_cube(cubes, self.config, check_values=False)
            c, _, s = self.config.cube_shape
            rd = np.empty((x.shape[0], s, c), dtype=np.float32)
            self._engine().compute(x, rd, capon=False)
            ensure_finite_output(rd, x if batched else x[0])
        return rd if batched else rd[0]

    def ra(self, cubes: np.ndarray) -> np.ndarray:
        """Capon RA map alone, float32 ``(S, A)`` or ``(N, S, A)``: exactly the ``ra`` of
        :meth:`maps`."""
        cubes = self._calibrated(cubes)
        with self._threads():
            if self.engine == "reference":
                return reference.range_azimuth_map(cubes, self.config, **self._reference_options())
            x, batched = validate_cube(cubes, self.config, check_values=False)
            x0 = x if batched else x[0]
            ra = run_with_input_check(x0, lambda: self._engine().compute(x, None, capon=True))
            ensure_finite_output(ra, x0)
        return ra if batched else ra[0]

    def capon_from_range_fft(self, y: np.ndarray) -> np.ndarray:
        """Capon spectrum from a range FFT ``(..., K, V, C)`` (as
        :func:`radar_repr_ros.dsp.range_fft` returns it), float32 ``(..., K, A)``, with this
        object's options (no validation)."""
        if self.calibration is not None:
            y = self.calibration.apply(y, axis=-2)
        with self._threads():
            if self.engine == "reference":
                return reference.capon_from_range_fft(y, self.config, **self.capon_options)
            return self._engine().capon_from_range_fft(np.asarray(y))

    def detect(
        self,
        cube: np.ndarray,
        method: str = "ca",
        pfa: float = 1e-4,
        *,
        guard: tuple[int, int] = (2, 2),
        train: tuple[int, int] | None = None,
        local_max: bool = True,
        rd_map: np.ndarray | None = None,
        ra_map: np.ndarray | None = None,
        rank_fraction: float = 0.75,
    ) -> np.ndarray:
        """CFAR detection list of a cube ``(C, V, S)`` or batch, ``DETECTION_DTYPE`` (see
        :func:`radar_repr_ros.dsp.cfar.detect_from_maps`), on this object's maps.

        ``rd_map`` / ``ra_map``: the maps of this cube when the caller already has them (as
        :meth:`maps` returned them); only the missing ones are computed.
        """
        if rd_map is None and ra_map is None:
            rd_map, ra_map = self.maps(cube)
        elif rd_map is None:
            rd_map = self.rd(cube)
        elif ra_map is None:
            ra_map = self.ra(cube)
        return cfar.detect_from_maps(
            rd_map,
            self.config,
            ra_map=ra_map,
            method=method,
            guard=guard,
            train=train,
            pfa=pfa,
            local_max=local_max,
            rank_fraction=rank_fraction,
        )

    def warm_up(self, detect: bool = False) -> float:
        """Run one all-zero frame through :meth:`maps` (and :meth:`detect` when ``detect``), so
        that the first real frame runs at full speed: it loads (or, on a fresh install,
        compiles once, then caches) the numba kernels and builds the FFT plans.  Returns the
        seconds it took."""
        t0 = time.perf_counter()
        zero = np.zeros(self.config.cube_shape, dtype=np.complex64)
        rd, ra = self.maps(zero)
        if detect:
            self.detect(zero, rd_map=rd, ra_map=ra)
        return time.perf_counter() - t0

    # -- streaming over batches, optionally on a second core -------------------------------------
    def iter_maps(
        self,
        cube_batches: Iterable[Any],
        workers: int = 1,
        *,
        cubes: Callable[[Any], np.ndarray] | None = None,
    ) -> Iterator[tuple[Any, ...]]:
        """``(rd, ra)`` of every batch of ``cube_batches`` (each ``(N, C, V, S)`` or one cube),
        in order, as :meth:`maps` would return them.

        ``cubes``: when the items are not arrays (e.g. a ``FrameBatch`` with stamps), a
        function that returns an item's cube array; then ``(item, rd, ra)`` is yielded, so the
        caller gets every item back with its maps: ``for batch, rd, ra in
        dsp.iter_maps(batches, workers=2, cubes=lambda b: b.cubes)``.

        ``workers=2``: a second process (started on the first call, kept until :meth:`close`)
        computes some of the batches while this process computes the others; the worker
        starts in the background, this process does all the work until it is ready.  Inputs
        travel through shared memory.  At most three batches are held ahead of the consumer,
        so memory stays flat however long the stream.
        """
        if not isinstance(workers, (int, np.integer)) or workers < 1:
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        if workers > 2:
            raise ValueError(
                "workers must be 1 or 2 (one extra process; this machine class has 2 cores)"
            )
        get = cubes if cubes is not None else (lambda item: item)
        if workers == 1:
            for item in cube_batches:
                rd, ra = self.maps(get(item))
                yield (rd, ra) if cubes is None else (item, rd, ra)
            return
        if self._worker is None:
            factory = functools.partial(RadarDSP, self.config, **self._settings())
            self._worker = MapsWorker(self.config, factory)
        for item, (rd, ra) in self._worker.interleave(self, cube_batches, get):
            yield (rd, ra) if cubes is None else (item, rd, ra)

    def close(self) -> None:
        """Stop the worker process (if any) and release shared memory."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None

    def __enter__(self) -> RadarDSP:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass


class _ThreadPin:
    """Context: torch intra-op and BLAS pools at ``n`` threads, restored on exit."""

    _blas: list[Any] | None = None

    def __init__(self, n: int | None, torch_too: bool) -> None:
        self.n = n
        self.torch_too = torch_too
        self.saved: list[tuple[Any, int]] = []

    @classmethod
    def _blas_controllers(cls) -> list[Any]:
        if cls._blas is None:
            try:
                from threadpoolctl import ThreadpoolController

                cls._blas = [
                    lc for lc in ThreadpoolController().lib_controllers if lc.user_api == "blas"
                ]
            except Exception:  # pragma: no cover - threadpoolctl missing or broken
                cls._blas = []
        return cls._blas

    def __enter__(self) -> None:
        if self.n is None:
            return
        for lc in self._blas_controllers():
            old = lc.get_num_threads()
            if old != self.n:
                lc.set_num_threads(self.n)
                self.saved.append((lc, old))
        if self.torch_too:
            torch = load_torch()
            if torch is not None and torch.get_num_threads() != self.n:
                self.saved.append((torch, torch.get_num_threads()))
                torch.set_num_threads(self.n)

    def __exit__(self, *exc: object) -> None:
        for lib, old in reversed(self.saved):
            lib.set_num_threads(old)
        self.saved.clear()
