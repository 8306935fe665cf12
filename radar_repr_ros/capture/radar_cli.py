"""The radar's CLI UART: send ``.cfg`` command lines, wait for ``Done`` and the prompt.

Pure Python (``os`` + ``termios``, no pyserial): :class:`RadarCLI` opens the serial device
(``/dev/ttyACM0`` for the IWR1443BOOST's CLI port, or a pty in the tests) in raw mode at the
given baud rate, writes one command line at a time and reads the firmware's answer up to its
prompt.  The TI mmWave SDK CLI (the out-of-box demo and the xwr14xx ``lvds_stream`` firmware)
echoes each command, prints ``Done`` when it took it, or an ``Error ...`` line (or ``'x' is not
recognized as a CLI command``), then the prompt ``mmwDemo:/>`` (any text ending in ``:/>``).

An answer without ``Done``, with an error line, or no prompt within ``timeout_s`` raises
:class:`RadarCLIError`, one line naming the command and what the radar said.
"""

from __future__ import annotations

import os
import select
import termios
import time

PROMPT_SUFFIX = ":/>"
DEFAULT_BAUD = 115200
MAX_ANSWER_BYTES = 64 * 1024

__all__ = ["DEFAULT_BAUD", "PROMPT_SUFFIX", "RadarCLI", "RadarCLIError", "baud_constant"]


class RadarCLIError(RuntimeError):
    """The radar refused a CLI command, or did not answer it in time (one line)."""


def baud_constant(baud: int) -> int:
    """The ``termios`` speed constant of ``baud`` (``ValueError`` naming the rates it has)."""
    value = getattr(termios, f"B{int(baud)}", None)
    if value is None or int(baud) <= 0:
        rates = sorted(
            int(n[1:]) for n in dir(termios) if n.startswith("B") and n[1:].isdigit() and n != "B0"
        )
        raise ValueError(
            f"{baud} baud is not a termios rate (one of {', '.join(map(str, rates[-8:]))}, ...)"
        )
    return int(value)


class RadarCLI:
    """One open CLI serial port (raw 8N1 at ``baud``); :meth:`send` one command line."""

    def __init__(self, port: str, baud: int = DEFAULT_BAUD, *, timeout_s: float = 2.0) -> None:
        speed = baud_constant(baud)
        self.port = port
        self.timeout_s = float(timeout_s)
        try:
            self.fd = os.open(port, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError as exc:
            raise RadarCLIError(f"cannot open the radar CLI port {port}: {exc.strerror}") from None
        try:
            attrs = termios.tcgetattr(self.fd)
            iflag, oflag, cflag, lflag = attrs[:4]
            # raw: no echo, no line editing, no CR/LF translation; 8 data bits, no parity, 1 stop
            iflag &= ~(
                termios.IGNBRK
                | termios.BRKINT
                | termios.PARMRK
                | termios.ISTRIP
                | termios.INLCR
                | termios.IGNCR
                | termios.ICRNL
                | termios.IXON
                | termios.IXOFF
            )
            oflag &= ~termios.OPOST
            lflag &= ~(
                termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN
            )
            cflag &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB)
            cflag |= termios.CS8 | termios.CREAD | termios.CLOCAL
            attrs[:6] = [iflag, oflag, cflag, lflag, speed, speed]
            termios.tcsetattr(self.fd, termios.TCSANOW, attrs)
            termios.tcflush(self.fd, termios.TCIOFLUSH)
        except termios.error as exc:
            os.close(self.fd)
            raise RadarCLIError(
                f"the radar CLI port {port} is not a serial device: {exc.args[-1]}"
            ) from None
        self.sent: list[str] = []

    def send(self, line: str) -> list[str]:
        """Send one command line and return the radar's answer lines (echo and prompt left
        out); :class:`RadarCLIError` if it did not say ``Done``."""
        line = " ".join(line.split())
        name = line.split(" ", 1)[0] if line else ""
        termios.tcflush(self.fd, termios.TCIFLUSH)  # a late answer to an earlier command
        self._write((line + "\n").encode("ascii", "replace"))
        self.sent.append(line)
        answer = self._read_to_prompt(line)
        lines = [a.strip() for a in answer.replace("\r", "\n").split("\n")]
        lines = [a for a in lines if a and a != line and not a.endswith(PROMPT_SUFFIX)]
        bad = [a for a in lines if a.lower().startswith("error") or "not recognized" in a]
        if bad or "Done" not in lines:
            said = bad[0] if bad else ("; ".join(lines) or "nothing")
            raise RadarCLIError(f"the radar refused {name!r}: {said[:200]}")
        return lines

    def _write(self, data: bytes) -> None:
        deadline = time.monotonic() + self.timeout_s
        view = memoryview(data)
        while view:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([], [self.fd], [], left)[1]:
                raise RadarCLIError(f"the radar CLI port {self.port} did not take our bytes")
            view = view[os.write(self.fd, view) :]

    def _read_to_prompt(self, line: str) -> str:
        deadline = time.monotonic() + self.timeout_s
        buf = bytearray()
        while True:
            text = buf.decode("ascii", "replace")
            if text.rstrip().endswith(PROMPT_SUFFIX):
                return text
            left = deadline - time.monotonic()
            if left <= 0 or len(buf) > MAX_ANSWER_BYTES:
                heard = " ".join(text.split())[-80:] or "nothing"
                raise RadarCLIError(
                    f"the radar did not answer {line!r} on {self.port} within "
                    f"{self.timeout_s:g} s (heard: {heard})"
                )
            if select.select([self.fd], [], [], left)[0]:
                try:
                    chunk = os.read(self.fd, 4096)
                except BlockingIOError:
                    continue
                except OSError as exc:
                    raise RadarCLIError(f"reading {self.port}: {exc.strerror}") from None
                if not chunk:
                    raise RadarCLIError(f"the radar CLI port {self.port} was closed")
                buf += chunk

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def __enter__(self) -> RadarCLI:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
