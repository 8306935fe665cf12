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


def modules_loaded(code: str, modules: tuple[str, ...] = ("torch",)) -> list[str]:
    """Which of ``modules`` a fresh Python process has imported once it ran ``code`` (a line of
    Python; it fails the test by raising when the code does)."""
    import json
    import subprocess
    import sys

    probe = (
        f"{code}\nimport json, sys\n"
        f"print(json.dumps(sorted(m for m in {list(modules)!r} if m in sys.modules)))"
    )
    run = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    return json.loads(run.stdout.strip().splitlines()[-1])
