"""Helpers shared by several test modules (not test modules themselves).

Import them as ``from helpers.bags import write_bag``: pytest puts ``test/`` on ``sys.path``
(rootdir-relative ``prepend`` import mode, no ``__init__.py`` in ``test/``).  A test module never
imports another test module; whatever two of them share lives here or in ``conftest.py``.

* :mod:`helpers.bags`: small radar bags (the 4-frame reference bag, chunked bags, bad bags) and
  hand-made rosbags messages.
* :mod:`helpers.mcap`: the MCAP record layout of a written bag (for corruption tests).
* :mod:`helpers.h5`: HDF5 sequences in the dommel FilePool layout.
* :mod:`helpers.cli`: run ``radar-repr`` in-process; the one-line error policy.
* :mod:`helpers.graph`: ROS graph tests (simulated bags, DDS domains, spinning).
* :mod:`helpers.process`: child processes a test interrupts.
* :mod:`helpers.cubes`, :mod:`helpers.openradar`: DSP references (point targets, plain-numpy RD
  map, OpenRadar's Capon; its ``openradar`` fixture is in ``conftest.py``).
* :mod:`helpers.dsp_engines`: the DSP engines under test (kept by the DSP tests).
"""
