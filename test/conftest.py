"""Shared pytest fixtures and the markers of the suite.

Helpers that several modules call (bags, CLI runners, graph helpers...) live in ``helpers/``;
no test module imports another.

Markers (``scripts/test.sh`` runs pytest with ``--strict-markers``; ``--fast`` deselects all
three).  How to choose, in this order; a test carries every one that applies:

* ``ros``: the test starts rclpy or ROS nodes: an ``rclpy.Context``, a node, an in-process or
  process graph, a ``radar-repr pipeline`` that gets as far as its nodes, a node executable.
  (A test that only imports rclpy, or a ``pipeline`` call refused before any node starts, is not.)
* ``compile``: the test makes numba compile the DSP kernels in a fresh process: a subprocess
  that runs the DSP (``radar-repr pipeline``, a DSP or encoder node process, ``RadarDSP``'s
  second-core worker, which ``radar-repr evaluate`` starts even when called in-process, and
  ``iter_maps(workers=2)``), or a ``NUMBA_CACHE_DIR`` that is empty.  Its time depends on the
  numba cache (cold in a fresh checkout), not on the test.
* ``slow``: neither of the above, and the test takes more than about 2 s on the 2-core CI machine
  (call plus the module fixtures only it uses; measure with ``pytest --durations=0``).  A ``ros``
  or ``compile`` test does not also get ``slow``.

Mark a whole module with ``pytestmark = pytest.mark.ros`` when every test in it qualifies,
otherwise each test with a decorator.
"""

from __future__ import annotations

import numpy as np
import pytest

MARKERS = {
    "ros": "starts rclpy / ROS nodes or a node graph (in-process or in child processes)",
    "compile": "makes numba compile the DSP kernels in a fresh process (or an empty cache)",
    "slow": "takes more than ~2 s on the 2-core CI machine and is neither ros nor compile",
}


def pytest_configure(config):
    for name, text in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")


@pytest.fixture(scope="session", autouse=True)
def user_cache(tmp_path_factory):
    """The suite's own RADAR_REPR_CACHE (preprocessed bags, encoder_node's ONNX exports), unless
    the caller set one: a run never writes into the user's ~/.cache."""
    import os

    if "RADAR_REPR_CACHE" in os.environ:
        yield os.environ["RADAR_REPR_CACHE"]
        return
    root = tmp_path_factory.mktemp("radar_repr_cache")
    os.environ["RADAR_REPR_CACHE"] = str(root)
    yield str(root)
    os.environ.pop("RADAR_REPR_CACHE", None)


@pytest.fixture(scope="session")
def weights(tmp_path_factory):
    """A folder with tiny (untrained, seeded) RD encoder and heads weights for Table I's config;
    a module that needs other kinds defines its own ``weights``."""
    from radar_repr_ros.models.testing import tiny_weights

    root = tmp_path_factory.mktemp("weights_rd")
    tiny_weights(root, "rd")
    return root


@pytest.fixture
def openradar(monkeypatch):
    """OpenRadar's Capon for the default radar config (:func:`helpers.openradar.openradar_capon`)
    with the ``np.complex`` shim (removed in numpy 1.24), for this test only; skips without
    OpenRadar.  Tests that call it carry ``helpers.openradar.OPENRADAR_MATRIX``."""
    from helpers.openradar import openradar_capon

    from radar_repr_ros.config.radar_config import RadarConfig

    monkeypatch.setattr(np, "complex", complex, raising=False)
    return openradar_capon(RadarConfig())
