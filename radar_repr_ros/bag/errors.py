"""Errors of the bag layer."""

from __future__ import annotations


class BagError(ValueError):
    """A bag that cannot be read or written, explained in one clear sentence.

    Raised for a missing bag, a truncated or corrupt bag, a topic with the wrong message
    type, a missing topic, an output path that already exists, or a message whose content
    does not match the radar configuration.  It is a ``ValueError`` so that the CLI's error
    policy (one line on stderr, exit status 2) applies unchanged.
    """
