"""Message <-> numpy codec for the bag layer: a thin re-export of :mod:`radar_repr_ros.codec`.

The codec lives at the package top level (the ROS 2 nodes use it too) and raises
:class:`~radar_repr_ros.codec.CodecError`.  The bag layer reports every bad message as a
:class:`~radar_repr_ros.bag.errors.BagError`, so the two decoders re-exported here translate a
``CodecError`` into a ``BagError`` with the same sentence; everything else is the same object.
"""

from __future__ import annotations

import functools

from .. import codec as _codec
from ..codec import (
    ADC_ENCODING,
    MAP_ENCODING,
    CodecError,
    adc_image_fields,
    complex_to_int16_iq,
    count_clipped,
    int16_iq_to_complex,
    map_image_fields,
    sec_nsec_to_stamp,
    stamp_to_sec_nsec,
    to_byte_array,
)
from .errors import BagError


def _as_bag_error(func):
    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except CodecError as exc:
            raise BagError(str(exc)) from None

    return wrapper


adc_from_image_fields = _as_bag_error(_codec.adc_from_image_fields)
map_from_image_fields = _as_bag_error(_codec.map_from_image_fields)

__all__ = [
    "ADC_ENCODING",
    "MAP_ENCODING",
    "complex_to_int16_iq",
    "count_clipped",
    "int16_iq_to_complex",
    "adc_image_fields",
    "adc_from_image_fields",
    "map_image_fields",
    "map_from_image_fields",
    "stamp_to_sec_nsec",
    "sec_nsec_to_stamp",
    "to_byte_array",
]
