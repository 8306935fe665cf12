"""Child processes that a test interrupts."""

from __future__ import annotations

import signal


def sigint_default() -> None:
    """``preexec_fn`` for a child that a test will interrupt with SIGINT.

    A shell starts background jobs (``cmd &``, ``nohup``, many CI runners) with SIGINT ignored,
    and a child inherits that: Python then never installs its KeyboardInterrupt handler, so the
    interrupt does nothing and the test sees the command finish normally.  Restoring the default
    disposition before exec makes the child behave as it does under an interactive Ctrl-C."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
