"""Model kinds and Table II row names, shared by models, tasks, nodes and the CLI.

torch- and numpy-free, so any module can import it without pulling in a subpackage.
"""

from __future__ import annotations

__all__ = ["KINDS", "ROWS", "CLASSICAL_ROW", "ROW_NAMES"]

#: Model kinds, in Table II order.
KINDS: tuple[str, ...] = ("rd", "ra", "chirp", "chirp_fft")
#: Table II row name of each model kind.
ROWS: dict[str, str] = {"rd": "RDVAE", "ra": "RAVAE", "chirp": "CVAE", "chirp_fft": "CVAE+FFT"}
#: Row of the classical radar processing baseline.
CLASSICAL_ROW = "radar"
#: Table II row order.
ROW_NAMES: tuple[str, ...] = (CLASSICAL_ROW,) + tuple(ROWS[k] for k in KINDS)
