"""Model kinds and Table II row names, shared by models, tasks, nodes and the CLI.

torch- and numpy-free, so any module can import it without pulling in a subpackage.
"""

from __future__ import annotations

__all__ = [
    "KINDS",
    "ROWS",
    "CLASSICAL_ROW",
    "CALIBRATED_ROW",
    "ROW_NAMES",
    "MAP_INPUTS",
    "DEFAULT_KIND",
]

#: Model kinds, in Table II order: the paper's four, then "rd_ra" (ours: the RD and the RA map
#: as two channels of one encoder, two decoders, so that one latent carries Doppler and angle).
KINDS: tuple[str, ...] = ("rd", "ra", "chirp", "chirp_fft", "rd_ra")
#: Table II row name of each model kind.
ROWS: dict[str, str] = {
    "rd": "RDVAE",
    "ra": "RAVAE",
    "chirp": "CVAE",
    "chirp_fft": "CVAE+FFT",
    "rd_ra": "RD+RAVAE",
}
#: The maps each kind's encoder reads, in channel order (empty: the chirp kinds read the cube).
MAP_INPUTS: dict[str, tuple[str, ...]] = {
    "rd": ("rd",),
    "ra": ("ra",),
    "chirp": (),
    "chirp_fft": (),
    "rd_ra": ("rd", "ra"),
}
#: Row of the classical radar processing baseline.
CLASSICAL_ROW = "radar"
#: The same processing on maps of a calibrated array, range bias removed (``evaluate
#: --calibration``); not one of the paper's rows, so not in ROW_NAMES.
CALIBRATED_ROW = "radar+cal"
#: Table II row order.
ROW_NAMES: tuple[str, ...] = (CLASSICAL_ROW,) + tuple(ROWS[k] for k in KINDS)
#: The model of ``encoder_node`` / ``task_node`` / ``radar-repr pipeline`` when none is named.
DEFAULT_KIND = "rd_ra"
