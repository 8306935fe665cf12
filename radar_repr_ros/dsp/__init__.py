"""Radar DSP core (numpy + scipy, no ROS): RD map, Capon RA map, CFAR, map preprocessing.

Two engines behind one object, :class:`RadarDSP`: the compiled float32 ``fused`` engine
(:mod:`radar_repr_ros.dsp.fused`) and the float64 numpy ``reference``
(:mod:`radar_repr_ros.dsp.reference`, also importable as plain functions: ``range_fft``,
``range_doppler_map``, ``range_azimuth_map``, ...).

Every function takes one ADC cube ``(C, V, S)`` or a batch ``(N, C, V, S)`` (complex64, see
``radar_repr_ros.config.radar_config`` for the conventions) and raises ``ValueError`` on bad
input (:mod:`radar_repr_ros.dsp.validation`).
"""

from radar_repr_ros.dsp.allocator import tune_malloc
from radar_repr_ros.dsp.cfar import (
    DETECTION_DTYPE,
    POINTCLOUD_DTYPE,
    CfarResult,
    ca_cfar_2d,
    ca_cfar_alpha,
    detect,
    detect_from_maps,
    detections_from_mask,
    detections_to_pointcloud_fields,
    os_cfar_2d,
    os_cfar_alpha,
)
from radar_repr_ros.dsp.fused.fft import FFT_BACKENDS, resolve_fft_backend
from radar_repr_ros.dsp.preprocess import (
    MapScaling,
    default_scaling,
    expected_noise_floor_db,
    fit_from_maps,
)
from radar_repr_ros.dsp.processor import CAPON_OPTIONS, ENGINES, RadarDSP
from radar_repr_ros.dsp.reference import (
    DEFAULT_LOADING,
    capon_from_range_fft,
    estimate_tx_doppler_phase,
    range_azimuth_map,
    range_doppler_azimuth_maps,
    range_doppler_from_range_fft,
    range_doppler_map,
    range_fft,
    steering_matrix,
)
from radar_repr_ros.dsp.validation import validate_cube, validate_map
from radar_repr_ros.dsp.windows import noise_gain, window

__all__ = [
    "RadarDSP",
    "CAPON_OPTIONS",
    "ENGINES",
    "FFT_BACKENDS",
    "resolve_fft_backend",
    "range_fft",
    "range_doppler_map",
    "range_doppler_from_range_fft",
    "window",
    "noise_gain",
    "range_azimuth_map",
    "range_doppler_azimuth_maps",
    "capon_from_range_fft",
    "steering_matrix",
    "estimate_tx_doppler_phase",
    "DEFAULT_LOADING",
    "ca_cfar_2d",
    "os_cfar_2d",
    "ca_cfar_alpha",
    "os_cfar_alpha",
    "CfarResult",
    "detect",
    "detect_from_maps",
    "detections_from_mask",
    "detections_to_pointcloud_fields",
    "DETECTION_DTYPE",
    "POINTCLOUD_DTYPE",
    "MapScaling",
    "default_scaling",
    "fit_from_maps",
    "expected_noise_floor_db",
    "validate_cube",
    "validate_map",
    "tune_malloc",
]
