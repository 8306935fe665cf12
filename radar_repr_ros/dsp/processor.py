"""One DSP object for every entry point: :class:`RadarDSP`.

The DSP node, the baseline node, ``radar-repr evaluate`` and the training cache all need the
same maps of the same cubes.  :class:`RadarDSP` fixes the configuration, the backend, the
windows and the Capon options once, then computes per frame or per batch::

    dsp = RadarDSP(config)                       # backend="auto": torch when importable
    rd, ra = dsp.maps(cube)                      # (C, V, S) -> (S, C), (S, A) float32
    rd, ra = dsp.maps(cubes)                     # (N, C, V, S) -> (N, S, C), (N, S, A)
    det = dsp.detect(cube, method="ca", pfa=1e-4)   # DETECTION_DTYPE array

``maps`` returns exactly :func:`radar_repr_ros.dsp.capon.range_doppler_azimuth_maps` (raw RD
mean amplitude in ADC counts, Capon power in counts^2); ``detect`` returns exactly
:func:`radar_repr_ros.dsp.cfar.detect` with the object's options.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from radar_repr_ros.config.radar_config import RadarConfig
from radar_repr_ros.dsp.backend import resolve_backend
from radar_repr_ros.dsp.capon import DEFAULT_LOADING, _check_loading
from radar_repr_ros.dsp.range_doppler import DEFAULT_WINDOW
from radar_repr_ros.dsp.validation import validate_config

__all__ = ["RadarDSP", "CAPON_OPTIONS"]

#: Capon options accepted by :class:`RadarDSP` (those of ``range_azimuth_map``), with defaults.
CAPON_OPTIONS = {"forward_backward": True, "diagonal_loading": DEFAULT_LOADING,
                 "doppler_compensation": False, "clutter_removal": False}


class RadarDSP:
    """RD map, Capon RA map and CFAR detections with options fixed at construction.

    Args:
        config: the radar configuration of every cube passed in.
        backend: "auto" (torch when importable), "numpy" or "torch"; resolved once here.
        range_window, doppler_window: window names (default periodic Hann, unit coherent gain).
        **capon_options: ``forward_backward``, ``diagonal_loading``, ``doppler_compensation``,
            ``clutter_removal`` (see :func:`radar_repr_ros.dsp.capon.range_azimuth_map`).

    Raises:
        ValueError: bad config, backend or loading; TypeError: unknown Capon option.
    """

    def __init__(self, config: RadarConfig, *, backend: str = "auto",
                 range_window: str | None = DEFAULT_WINDOW,
                 doppler_window: str | None = DEFAULT_WINDOW, **capon_options: Any) -> None:
        self.config = validate_config(config)
        unknown = set(capon_options) - set(CAPON_OPTIONS)
        if unknown:
            raise TypeError(f"unexpected Capon option(s) {sorted(unknown)}; "
                            f"known: {sorted(CAPON_OPTIONS)}")
        opts = {**CAPON_OPTIONS, **capon_options}
        _check_loading(opts["diagonal_loading"])
        self.capon_options = opts
        self.backend = resolve_backend(backend)
        self.range_window = range_window
        self.doppler_window = doppler_window

    def __repr__(self) -> str:
        return (f"RadarDSP(backend={self.backend!r}, range_window={self.range_window!r}, "
                f"doppler_window={self.doppler_window!r}, {self.capon_options})")

    def maps(self, cubes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """RD and Capon RA maps sharing one range FFT.

        Args:
            cubes: complex ADC cube ``(C, V, S)`` or batch ``(N, C, V, S)``.

        Returns:
            ``(rd, ra)`` float32: ``(S, C)`` mean amplitude over antennas (ADC counts, Doppler
            fftshifted) and ``(S, A)`` Capon power (counts^2), or with a leading N.
        """
        from radar_repr_ros.dsp.capon import range_doppler_azimuth_maps
        return range_doppler_azimuth_maps(cubes, self.config, range_window=self.range_window,
                                          doppler_window=self.doppler_window,
                                          backend=self.backend, **self.capon_options)

    def detect(self, cube: np.ndarray, method: str = "ca", pfa: float = 1e-4, *,
               guard: tuple[int, int] = (2, 2), train: tuple[int, int] | None = None,
               local_max: bool = True, ra_map: np.ndarray | None = None,
               rank_fraction: float = 0.75) -> np.ndarray:
        """CFAR detection list of a cube ``(C, V, S)`` or batch, ``DETECTION_DTYPE``
        (see :func:`radar_repr_ros.dsp.cfar.detect`; angles from this object's Capon)."""
        from radar_repr_ros.dsp.cfar import detect
        return detect(cube, self.config, method=method, guard=guard, train=train, pfa=pfa,
                      local_max=local_max, ra_map=ra_map, rank_fraction=rank_fraction,
                      backend=self.backend, range_window=self.range_window,
                      **self.capon_options)
