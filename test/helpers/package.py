"""What setup.py declares, read with ast (setup.py calls setup() and cannot be imported)."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def setup_nodes() -> tuple[str, ...]:
    """The ``NODES`` tuple of setup.py: the node executables the package installs."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(
            getattr(t, "id", "") == "NODES" for t in node.targets
        ):
            return tuple(ast.literal_eval(node.value))
    raise AssertionError("setup.py has no NODES tuple")
