"""Shared pytest helpers."""
from __future__ import annotations

import signal

import pytest


def sigint_default() -> None:
    """``preexec_fn`` for a child that a test will interrupt with SIGINT.

    A shell starts background jobs (``cmd &``, ``nohup``, many CI runners) with SIGINT ignored,
    and a child inherits that: Python then never installs its KeyboardInterrupt handler, so the
    interrupt does nothing and the test sees the command finish normally.  Restoring the default
    disposition before exec makes the child behave as it does under an interactive Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture(scope="session")
def weights(tmp_path_factory):
    """A folder with tiny (untrained, seeded) RD encoder and heads weights for Table I's config;
    a module that needs other kinds defines its own ``weights``."""
    from radar_repr_ros.models.testing import tiny_weights
    root = tmp_path_factory.mktemp("weights_rd")
    tiny_weights(root, "rd")
    return root
