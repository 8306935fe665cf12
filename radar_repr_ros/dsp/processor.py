"""One DSP object for every entry point: :class:`RadarDSP`.

The DSP node, the baseline node, ``radar-repr evaluate`` and the training cache all need the
same maps of the same cubes.  :class:`RadarDSP` fixes the configuration, the backend, the
windows and the Capon options once, owns the buffers, then computes per frame or per batch::

    dsp = RadarDSP(config)                       # backend="auto": torch when importable
    rd, ra = dsp.maps(cube)                      # (C, V, S) -> (S, C), (S, A) float32
    rd, ra = dsp.maps(cubes)                     # (N, C, V, S) -> (N, S, C), (N, S, A)
    det = dsp.detect(cube, method="ca", pfa=1e-4)   # DETECTION_DTYPE array
    for rd, ra in dsp.iter_maps(batches, workers=2):   # second core: a worker process
        ...
    dsp.close()                                  # or ``with RadarDSP(config) as dsp:``

Numbers.  ``maps`` gives the raw maps of
:func:`radar_repr_ros.dsp.capon.range_doppler_azimuth_maps` (RD mean amplitude in ADC counts,
Capon power in counts^2).  With ``precision="float64"`` (or Capon options other than FB +
loading >= 1e-3) they are *exactly* that function's output (engine ``"reference"``).  The
default ``precision="float32"`` runs a buffer-owning engine (``engine="auto"``):

* ``"fused"`` (numba importable, Hann or no Doppler window; both backends): one 2-D FFT (MKL
  with the torch backend, scipy.fft with the numpy backend) and one compiled pass per frame,
  :mod:`radar_repr_ros.dsp._fused`;
* ``"torch"`` (torch backend, otherwise): the float32 torch pipeline of
  :mod:`radar_repr_ros.dsp._pipeline`.

Both give RD to float32 rounding (<= 2e-7 of the peak) and Capon within 1.5e-4 of the exact
all-float64 power (9.6e-5 next to a 55 dB target, like the float64 module path whose range FFT
is complex64; elsewhere <= 1.5e-5 fused, <= 4e-5 torch: 0.0002 dB).  They cost the same per
frame at any batch size (the float64 batch-wide path grows with N), and a frame gives
bit-identical maps alone or inside a batch (the live node equals offline evaluation).
``detect`` returns exactly :func:`radar_repr_ros.dsp.cfar.detect` with the object's options.

Threads.  ``threads=1`` (default) pins torch's intra-op pool and the BLAS pool to one thread
*during this object's calls* (restored afterwards): the GEMMs here are tiny, and a 2-thread
OpenBLAS/OpenMP pool costs more in wake-ups than it saves (see ``radar-repr bench dsp``).
Use the second core through ``iter_maps(..., workers=2)`` instead.  ``threads=None`` leaves
the caller's settings alone.

Allocator.  ``tune_allocator=True`` (default) calls :func:`radar_repr_ros.dsp.tune_malloc`
once (process-wide glibc thresholds) so that the per-call temporaries of torch's FFTs reuse
heap pages instead of page-faulting fresh ``mmap`` pages on every frame.
"""
from __future__ import annotations

from typing import Any, Callable, Iterable, Iterator

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.backend import resolve_backend
from radar_repr_ros.dsp.capon import DEFAULT_LOADING, _check_loading
from radar_repr_ros.dsp.range_doppler import DEFAULT_WINDOW
from radar_repr_ros.dsp.validation import ensure_finite_output, validate_config, validate_cube

__all__ = ["RadarDSP", "CAPON_OPTIONS", "PRECISIONS", "ENGINES"]

#: Capon options accepted by :class:`RadarDSP` (those of ``range_azimuth_map``), with defaults.
CAPON_OPTIONS = {"forward_backward": True, "diagonal_loading": DEFAULT_LOADING,
                 "doppler_compensation": False, "clutter_removal": False}
PRECISIONS = ("float32", "float64")
#: float32 engines: "auto" = "fused" where it applies, else "torch" (torch backend), else the
#: module functions (the attribute ``engine`` says which one runs: "fused", "torch", "reference")
ENGINES = ("auto", "fused", "torch")


class RadarDSP:
    """RD map, Capon RA map and CFAR detections with options fixed at construction.

    Args:
        config: the radar configuration of every cube passed in.
        backend: "auto" (torch when importable), "numpy" or "torch"; resolved once here.
        range_window, doppler_window: window names (default periodic Hann, unit coherent gain).
        precision: "float32" (default; fast engines, see the module docstring) or "float64"
            (exactly ``range_doppler_azimuth_maps``).
        threads: BLAS/torch threads during this object's calls (default 1), None = untouched.
        tune_allocator: raise glibc's mmap/trim thresholds once (default True).
        engine: float32 engine, "auto" (default), "fused" or "torch" (ValueError where the
            requested one does not apply); ``self.engine`` tells which one runs.
        **capon_options: ``forward_backward``, ``diagonal_loading``, ``doppler_compensation``,
            ``clutter_removal`` (see :func:`radar_repr_ros.dsp.capon.range_azimuth_map`).

    Raises:
        ValueError: bad config, backend, precision, threads or loading; TypeError: unknown
        Capon option.
    """

    def __init__(self, config: RadarConfig, *, backend: str = "auto",
                 range_window: str | None = DEFAULT_WINDOW,
                 doppler_window: str | None = DEFAULT_WINDOW, precision: str = "float32",
                 threads: int | None = 1, tune_allocator: bool = True,
                 engine: str = "auto", **capon_options: Any) -> None:
        from radar_repr_ros.dsp.range_doppler import _doppler_weights_for, window
        self.config = validate_config(config)
        unknown = set(capon_options) - set(CAPON_OPTIONS)
        if unknown:
            raise TypeError(f"unexpected Capon option(s) {sorted(unknown)}; "
                            f"known: {sorted(CAPON_OPTIONS)}")
        opts = {**CAPON_OPTIONS, **capon_options}
        _check_loading(opts["diagonal_loading"])
        if precision not in PRECISIONS:
            raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
        if threads is not None and (not isinstance(threads, (int, np.integer)) or threads < 1):
            raise ValueError(f"threads must be a positive integer or None, got {threads!r}")
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
        self.capon_options = opts
        self.backend = resolve_backend(backend)
        self.range_window = range_window
        self.doppler_window = doppler_window
        self.precision = precision
        self.threads = None if threads is None else int(threads)
        self.tune_allocator = bool(tune_allocator)
        self.engine_request = engine
        # window() validates the names now rather than on the first frame
        self._w_range = window(range_window, self.config.num_samples)
        self._w_doppler = _doppler_weights_for(doppler_window, self.config)[0]
        if self.tune_allocator:
            from radar_repr_ros.dsp.allocator import tune_malloc
            tune_malloc()
        self._pipeline = None
        self._worker = None
        self.engine = self._resolve_engine()

    # -- construction helpers ------------------------------------------------------------------
    def _settings(self) -> dict[str, Any]:
        """Keyword arguments that rebuild an equal object (used by the worker process)."""
        return dict(backend=self.backend, range_window=self.range_window,
                    doppler_window=self.doppler_window, precision=self.precision,
                    threads=self.threads, tune_allocator=self.tune_allocator,
                    engine=self.engine_request, **self.capon_options)

    def __repr__(self) -> str:
        return (f"RadarDSP(backend={self.backend!r}, precision={self.precision!r}, "
                f"engine={self.engine!r}, "
                f"threads={self.threads!r}, range_window={self.range_window!r}, "
                f"doppler_window={self.doppler_window!r}, {self.capon_options})")

    def _resolve_engine(self) -> str:
        """``"fused"`` (numba kernels + one MKL 2-D FFT, :mod:`radar_repr_ros.dsp._fused`),
        ``"torch"`` (the float32 torch pipeline, :mod:`radar_repr_ros.dsp._pipeline`) or
        ``"reference"`` (the module functions: float64, numpy backend, other Capon options)."""
        from radar_repr_ros.dsp._fused import fused_applies
        from radar_repr_ros.dsp._pipeline import fast_path_applies
        if self.precision != "float32":
            if self.engine_request != "auto":
                raise ValueError(f"engine={self.engine_request!r} needs precision='float32'")
            return "reference"
        fused = fused_applies(self.config, self.capon_options, self.doppler_window)
        torch_ok = self.backend == "torch" and fast_path_applies(self.config, self.capon_options)
        if self.engine_request == "fused" and not fused:
            raise ValueError("engine='fused' does not apply here: it needs numba, a Hann or "
                             "rectangular Doppler window and the float32 Capon options "
                             "(forward-backward, loading >= 1e-3, no Doppler compensation "
                             "or clutter removal)")
        if self.engine_request == "torch" and not torch_ok:
            raise ValueError("engine='torch' does not apply here: it needs the torch backend "
                             "and the float32 Capon options (forward-backward, loading >= "
                             "1e-3, no Doppler compensation or clutter removal)")
        if fused and self.engine_request in ("auto", "fused"):
            return "fused"  # its FFT: torch's MKL, or scipy.fft with backend="numpy"
        return "torch" if torch_ok else "reference"

    @property
    def uses_fast_path(self) -> bool:
        """True when :meth:`maps` runs one of the float32 buffer-owning engines."""
        return self.engine != "reference"

    def _threads(self):
        return _ThreadPin(self.threads, self.backend == "torch")

    # -- per frame / per batch -------------------------------------------------------------------
    def maps(self, cubes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """RD and Capon RA maps sharing one range FFT.

        Args:
            cubes: complex ADC cube ``(C, V, S)`` or batch ``(N, C, V, S)``.

        Returns:
            ``(rd, ra)`` float32, new arrays: ``(S, C)`` mean amplitude over antennas (ADC
            counts, Doppler fftshifted) and ``(S, A)`` Capon power (counts^2), or with a
            leading N.
        """
        with self._threads():
            if not self.uses_fast_path:
                from radar_repr_ros.dsp.capon import range_doppler_azimuth_maps
                return range_doppler_azimuth_maps(
                    cubes, self.config, range_window=self.range_window,
                    doppler_window=self.doppler_window, backend=self.backend,
                    **self.capon_options)
            from radar_repr_ros.dsp.capon import _checked
            x, batched = validate_cube(cubes, self.config, check_values=False)
            c, v, s = self.config.cube_shape
            rd = np.empty((x.shape[0], s, c), dtype=np.float32)
            x0 = x if batched else x[0]
            ra = _checked(x0, lambda: self._fast().run(x, rd))
            ensure_finite_output(rd, x0)
            ensure_finite_output(ra, x0)  # huge finite input overflows the power to Inf
        return (rd, ra) if batched else (rd[0], ra[0])

    def _fast(self):
        if self._pipeline is None:
            if self.engine == "fused":
                from radar_repr_ros.dsp._fused import FusedMapsPipeline
                self._pipeline = FusedMapsPipeline(self.config, self._w_range,
                                                   self.doppler_window,
                                                   self.capon_options["diagonal_loading"],
                                                   backend=self.backend)
            else:
                from radar_repr_ros.dsp._pipeline import TorchMapsPipeline
                self._pipeline = TorchMapsPipeline(self.config, self._w_range,
                                                   self._w_doppler,
                                                   self.capon_options["diagonal_loading"])
        return self._pipeline

    def rd(self, cubes: np.ndarray) -> np.ndarray:
        """RD map alone, float32 ``(S, C)`` or ``(N, S, C)``: exactly the ``rd`` of :meth:`maps`
        with the fused engine; to float32 rounding (<= 2e-7 of the peak) with the torch engine
        (one 2-D FFT, no covariance layout)."""
        with self._threads():
            if self.engine != "fused" and (self.backend != "torch"
                                           or self.precision != "float32"):
                from radar_repr_ros.dsp.range_doppler import range_doppler_map
                return range_doppler_map(cubes, self.config, range_window=self.range_window,
                                         doppler_window=self.doppler_window,
                                         backend=self.backend)
            x, batched = validate_cube(cubes, self.config, check_values=False)
            c, v, s = self.config.cube_shape
            rd = np.empty((x.shape[0], s, c), dtype=np.float32)
            self._fast().compute(x, rd, capon=False)
            ensure_finite_output(rd, x if batched else x[0])
        return rd if batched else rd[0]

    def ra(self, cubes: np.ndarray) -> np.ndarray:
        """Capon RA map alone, float32 ``(S, A)`` or ``(N, S, A)``: the ``ra`` of :meth:`maps`."""
        with self._threads():
            if not self.uses_fast_path:
                from radar_repr_ros.dsp.capon import range_azimuth_map
                return range_azimuth_map(cubes, self.config, range_window=self.range_window,
                                         backend=self.backend, **self.capon_options)
            from radar_repr_ros.dsp.capon import _checked
            x, batched = validate_cube(cubes, self.config, check_values=False)
            x0 = x if batched else x[0]
            ra = _checked(x0, lambda: self._fast().compute(x, None, capon=True))
            ensure_finite_output(ra, x0)
        return ra if batched else ra[0]

    def capon_from_range_fft(self, y: np.ndarray) -> np.ndarray:
        """Capon spectrum from a range FFT ``(..., K, V, C)`` (as :func:`dsp.range_fft`
        returns it), float32 ``(..., K, A)``, with this object's options (no validation, like
        :func:`radar_repr_ros.dsp.capon.capon_from_range_fft`)."""
        with self._threads():
            if not self.uses_fast_path:
                from radar_repr_ros.dsp.capon import capon_from_range_fft
                return capon_from_range_fft(y, self.config, backend=self.backend,
                                            **self.capon_options)
            return self._fast().capon_from_range_fft(np.asarray(y, dtype=np.complex64))

    def detect(self, cube: np.ndarray, method: str = "ca", pfa: float = 1e-4, *,
               guard: tuple[int, int] = (2, 2), train: tuple[int, int] | None = None,
               local_max: bool = True, ra_map: np.ndarray | None = None,
               rank_fraction: float = 0.75) -> np.ndarray:
        """CFAR detection list of a cube ``(C, V, S)`` or batch, ``DETECTION_DTYPE``
        (see :func:`radar_repr_ros.dsp.cfar.detect`; angles from this object's Capon)."""
        from radar_repr_ros.dsp.cfar import detect
        with self._threads():
            return detect(cube, self.config, method=method, guard=guard, train=train, pfa=pfa,
                          local_max=local_max, ra_map=ra_map, rank_fraction=rank_fraction,
                          backend=self.backend, range_window=self.range_window,
                          doppler_window=self.doppler_window, **self.capon_options)

    def warm_up(self, detect: bool = False) -> float:
        """Run one all-zero frame through :meth:`maps` (and :meth:`detect` when ``detect``), so
        that the first real frame runs at full speed: it loads (or, on a fresh install,
        compiles once: ~8 s, then cached) the numba kernels and builds the FFT plans.  Returns
        the seconds it took."""
        import time
        t0 = time.perf_counter()
        zero = np.zeros(self.config.cube_shape, dtype=np.complex64)
        self.maps(zero)
        if detect:
            self.detect(zero)
        return time.perf_counter() - t0

    # -- streaming over batches, optionally on a second core -------------------------------------
    def iter_maps(self, cube_batches: Iterable[Any], workers: int = 1, *,
                  cubes: Callable[[Any], np.ndarray] | None = None) -> Iterator[tuple]:
        """``(rd, ra)`` of every batch of ``cube_batches`` (each ``(N, C, V, S)`` or one cube),
        in order, as :meth:`maps` would return them.

        ``cubes``: when the items are not arrays (e.g. a ``FrameBatch`` with stamps), a
        function that returns an item's cube array; then ``(item, rd, ra)`` is yielded, so the
        caller gets every item back with its maps: ``for batch, rd, ra in
        dsp.iter_maps(batches, workers=2, cubes=lambda b: b.cubes)``.

        ``workers=2``: a second process (started on the first call, kept until :meth:`close`)
        computes some of the batches while this process computes the others; the worker
        starts in the background (~2 s), this process does all the work until it is ready.
        Inputs travel through shared memory.  At most three batches are held ahead of the
        consumer, so memory stays flat however long the stream.
        """
        if not isinstance(workers, (int, np.integer)) or workers < 1:
            raise ValueError(f"workers must be a positive integer, got {workers!r}")
        if workers > 2:
            raise ValueError("workers must be 1 or 2 (one extra process; this machine class "
                             "has 2 cores)")
        get = cubes if cubes is not None else (lambda item: item)
        if workers == 1:
            for item in cube_batches:
                rd, ra = self.maps(get(item))
                yield (rd, ra) if cubes is None else (item, rd, ra)
            return
        if self._worker is None:
            from radar_repr_ros.dsp._worker import MapsWorker
            self._worker = MapsWorker(self.config, self._settings())
        for item, (rd, ra) in self._worker.interleave(self, cube_batches, get):
            yield (rd, ra) if cubes is None else (item, rd, ra)

    def close(self) -> None:
        """Stop the worker process (if any) and release shared memory."""
        if self._worker is not None:
            self._worker.close()
            self._worker = None

    def __enter__(self) -> "RadarDSP":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass


class _ThreadPin:
    """Context: torch intra-op and BLAS pools at ``n`` threads, restored on exit (3 us)."""

    _blas: list | None = None

    def __init__(self, n: int | None, torch_too: bool) -> None:
        self.n = n
        self.torch_too = torch_too
        self.saved: list = []

    @classmethod
    def _blas_controllers(cls) -> list:
        if cls._blas is None:
            try:
                from threadpoolctl import ThreadpoolController
                cls._blas = [lc for lc in ThreadpoolController().lib_controllers
                             if lc.user_api == "blas"]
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
            from radar_repr_ros.dsp.backend import _import_torch
            torch = _import_torch()
            if torch is not None and torch.get_num_threads() != self.n:
                self.saved.append((torch, torch.get_num_threads()))
                torch.set_num_threads(self.n)

    def __exit__(self, *exc) -> None:
        for lib, old in reversed(self.saved):
            lib.set_num_threads(old)
        self.saved.clear()

