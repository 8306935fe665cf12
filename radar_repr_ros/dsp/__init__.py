"""Radar DSP core (numpy + scipy, optional torch backend, no ROS): RD map, Capon RA map, CFAR,
preprocessing.  The FFT-heavy functions take ``backend="auto"|"numpy"|"torch"``
(:mod:`radar_repr_ros.dsp.backend`; torch is imported lazily, only when used).

Every function takes one ADC cube ``(C, V, S)`` or a batch ``(N, C, V, S)`` (complex64, see
``radar_repr_ros.config.radar_config`` for the conventions) and raises ``ValueError`` on bad
input (:mod:`radar_repr_ros.dsp.validation`).
"""
from radar_repr_ros.dsp.allocator import tune_malloc
from radar_repr_ros.dsp.backend import BACKENDS, resolve_backend
from radar_repr_ros.dsp.capon import (DEFAULT_LOADING, capon_from_range_fft,
                                      estimate_tx_doppler_phase, range_azimuth_map,
                                      range_doppler_azimuth_maps, steering_matrix)
from radar_repr_ros.dsp.cfar import (DETECTION_DTYPE, POINTCLOUD_DTYPE, CfarResult, ca_cfar_2d,
                                     ca_cfar_alpha, detect, detections_from_mask,
                                     detections_to_pointcloud_fields, os_cfar_2d, os_cfar_alpha)
from radar_repr_ros.dsp.processor import CAPON_OPTIONS, RadarDSP
from radar_repr_ros.dsp.preprocess import (MapScaling, default_scaling,
                                           expected_noise_floor_db, fit_from_maps)
from radar_repr_ros.dsp.range_doppler import (range_doppler_from_range_fft, range_doppler_map,
                                              range_fft, window)
from radar_repr_ros.dsp.validation import validate_cube, validate_map

__all__ = [
    "RadarDSP", "CAPON_OPTIONS",
    "range_fft", "range_doppler_map", "range_doppler_from_range_fft", "window",
    "range_azimuth_map", "range_doppler_azimuth_maps", "capon_from_range_fft",
    "steering_matrix", "estimate_tx_doppler_phase", "DEFAULT_LOADING",
    "ca_cfar_2d", "os_cfar_2d", "ca_cfar_alpha", "os_cfar_alpha", "CfarResult", "detect",
    "detections_from_mask", "detections_to_pointcloud_fields", "DETECTION_DTYPE",
    "POINTCLOUD_DTYPE", "MapScaling", "default_scaling", "fit_from_maps",
    "expected_noise_floor_db", "validate_cube", "validate_map", "tune_malloc",
    "BACKENDS", "resolve_backend",
]
