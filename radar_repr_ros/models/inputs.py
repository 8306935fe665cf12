"""Network inputs and targets from radar data, numpy only: the same code for the training cache,
``radar-repr evaluate`` and the encoder node.

* Maps (kinds "rd", "ra", and the chirp kinds' targets):
  :func:`radar_repr_ros.dsp.default_scaling` (log amplitude / power, affine, sigmoid -> (0, 1)),
  parameters stored in the weights metadata.
* Chirp input ("chirp"): the first chirp of TX1 and of TX2, i.e. ``cube[0, :, :]`` (chirp index
  0 of the ``(C, V, S)`` cube, ``V = tx * num_rx + rx``): one 8-element virtual snapshot x S
  samples.  OPEN (normalization): the raw ADC spans ~80 dB, so the complex samples are
  amplitude-compressed with their phase kept, ``x / |x| * log1p(|x| / sigma) / log1p(32767 /
  sigma)`` with ``sigma`` the thermal-noise standard deviation of the config (counts), and split
  into real and imaginary channels: (2, V, S), values in [-1, 1].
* Chirp + FFT input ("chirp_fft"): the range FFT (periodic Hann window of unit sum, as in
  :mod:`radar_repr_ros.dsp.windows`) of the same two chirps; channel 0 the log amplitude
  ``log1p(|y| / sigma_r) / log1p(32767 / sigma_r)`` (``sigma_r`` = noise after the window),
  channel 1 the phase ``angle(y) / pi``: (2, V, S).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

FULL_SCALE = 32767.0


def noise_sigma_counts(config) -> float:
    """Thermal-noise standard deviation of one complex ADC sample, counts (the simulator's
    mapping)."""
    return FULL_SCALE * math.sqrt(
        10 ** ((config.noise_power_dbm - config.adc_full_scale_dbm) / 10)
    )


def default_params(kind: str, config) -> dict[str, Any]:
    """Preprocessing parameters of a kind (JSON-able; stored in the weights metadata)."""
    from radar_repr_ros.dsp.preprocess import default_scaling
    from radar_repr_ros.dsp.windows import noise_gain

    params: dict[str, Any] = {
        "rd_scaling": default_scaling("rd", config).to_dict(),
        "ra_scaling": default_scaling("ra", config).to_dict(),
    }
    sigma = noise_sigma_counts(config)
    if kind == "chirp":
        params["chirp"] = {"sigma": sigma, "ref": FULL_SCALE, "chirp_index": 0}
    elif kind == "chirp_fft":
        params["chirp"] = {
            "sigma": sigma * noise_gain(config.num_samples),
            "ref": FULL_SCALE,
            "chirp_index": 0,
            "window": "hann",
        }
    return params


def scale_map(maps: np.ndarray, scaling: Mapping[str, Any]) -> np.ndarray:
    """Raw map(s) -> float32 in (0, 1) with a MapScaling dict."""
    from radar_repr_ros.dsp.preprocess import MapScaling

    return MapScaling.from_dict(scaling).apply(maps)


def first_chirp_pair(cubes: np.ndarray) -> np.ndarray:
    """(N, C, V, S) complex cubes -> (N, V, S) complex64: chirp 0 of every TX (TX1 then TX2)."""
    cubes = np.asarray(cubes)
    if cubes.ndim != 4:
        raise ValueError(f"cubes must be (N, C, V, S), got shape {cubes.shape}")
    return np.ascontiguousarray(cubes[:, 0], dtype=np.complex64)


def _compress(y: np.ndarray, sigma: float, ref: float) -> np.ndarray:
    return (np.log1p(np.abs(y) / sigma) / math.log1p(ref / sigma)).astype(np.float32)


def chirp_input(pair: np.ndarray, kind: str, params: Mapping[str, Any]) -> np.ndarray:
    """(N, V, S) complex chirp pairs -> (N, 2, V, S) float32 network input (module docstring)."""
    p = params["chirp"]
    pair = np.asarray(pair, np.complex64)
    if kind == "chirp":
        mag = np.abs(pair)
        gain = np.where(
            mag > 0, _compress(pair, p["sigma"], p["ref"]) / np.maximum(mag, 1e-30), 0.0
        )
        z = pair * gain.astype(np.float32)
        return np.stack([z.real, z.imag], axis=1).astype(np.float32)
    if kind == "chirp_fft":
        from radar_repr_ros.dsp.windows import window

        w = window(p.get("window", "hann"), pair.shape[-1]).astype(np.float32)
        y = np.fft.fft(pair * w, axis=-1)
        return np.stack(
            [_compress(y, p["sigma"], p["ref"]), (np.angle(y) / np.pi).astype(np.float32)], axis=1
        ).astype(np.float32)
    raise ValueError(f"chirp_input needs kind 'chirp' or 'chirp_fft', got {kind!r}")


def encoder_input(
    kind: str, params: Mapping[str, Any], *, rd=None, ra=None, pair=None, scaled: bool = False
) -> np.ndarray:
    """Network input of ``kind``: (N, 1, R, C) scaled map, (N, 2, R, C) scaled RD and RA maps
    ("rd_ra") or (N, 2, V, S) chirp features.

    ``rd`` / ``ra`` raw maps (N, R, C) (``scaled=True``: already in (0, 1)); ``pair`` (N, V, S)."""
    from radar_repr_ros.rows import MAP_INPUTS

    if MAP_INPUTS.get(kind):
        given = {"rd": rd, "ra": ra}
        channels = []
        for name in MAP_INPUTS[kind]:
            m = given[name]
            if m is None:
                raise ValueError(f"kind {kind!r} needs the {name.upper()} map")
            channels.append(
                np.asarray(m, np.float32) if scaled else scale_map(m, params[f"{name}_scaling"])
            )
        return np.stack(channels, axis=1)
    if pair is None:
        raise ValueError(f"kind {kind!r} needs the first chirp pair")
    return chirp_input(pair, kind, params)


def entry_input(kind: str, params: Mapping[str, Any], entry, frames: slice) -> np.ndarray:
    """Network input of ``kind`` for the ``frames`` of a training-cache entry (its scaled
    maps, or its first chirp pairs)."""
    from radar_repr_ros.rows import MAP_INPUTS

    if MAP_INPUTS[kind]:
        return encoder_input(kind, params, rd=entry.rd[frames], ra=entry.ra[frames], scaled=True)
    return encoder_input(kind, params, pair=np.asarray(entry.pair[frames]))


def shapes_for(kind: str, config) -> dict:
    """Input and target shapes of a kind for a radar config (also stored in the weights
    metadata)."""
    from radar_repr_ros.models.paths import check_kind

    check_kind(kind)
    rd = (config.num_samples, config.num_chirps)
    ra = (config.num_samples, config.num_angle_bins)
    if kind == "rd":
        return {"input": (1,) + rd, "targets": {"rd": rd}}
    if kind == "ra":
        return {"input": (1,) + ra, "targets": {"ra": ra}}
    if kind == "rd_ra":
        if rd != ra:
            raise ValueError(
                f"kind rd_ra stacks the RD {rd} and RA {ra} maps as two channels: the config "
                "needs num_chirps == num_angle_bins"
            )
        return {"input": (2,) + rd, "targets": {"rd": rd, "ra": ra}}
    return {"input": (2, config.num_virtual, config.num_samples), "targets": {"ra": ra, "rd": rd}}
