"""Thin UDP wrappers around the pure DCA1000 protocol: a config client and a data receiver.

Only sockets here; the packet formats are :mod:`radar_repr_ros.capture.dca1000` and the frame
rules :mod:`radar_repr_ros.capture.assembler`.  The DCA1000's defaults: host 192.168.33.30,
DCA 192.168.33.180, config port 4096 on both sides, data port 4098.  On loopback the fake
(:mod:`radar_repr_ros.capture.fake`) listens on 127.0.0.2 so that host and DCA addresses differ.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Callable

from radar_repr_ros.capture.assembler import AssembledFrame, FrameAssembler
from radar_repr_ros.capture.dca1000 import (
    Command,
    ConfigReply,
    ProtocolError,
    config_fpga_payload,
    config_packet_payload,
    decode_reply,
    encode_request,
    fpga_version,
)

DEFAULT_HOST_IP = "192.168.33.30"
DEFAULT_DCA_IP = "192.168.33.180"
DEFAULT_CONFIG_PORT = 4096
DEFAULT_DATA_PORT = 4098
MAX_DATAGRAM = 2048

__all__ = [
    "DCA1000Client",
    "DCA1000Receiver",
    "DCAError",
    "DCATimeout",
]


class DCAError(RuntimeError):
    """The DCA1000 answered a config command with a non-zero status (or not a reply)."""


class DCATimeout(TimeoutError):
    """The DCA1000 did not answer a config command in time."""


class DCA1000Client:
    """Config port client: one request, one 8-byte reply, with a timeout per command.

    ``timeouts`` counts unanswered commands (for diagnostics); :attr:`last_status` holds the
    last reply's status."""

    def __init__(
        self,
        host_ip: str = DEFAULT_HOST_IP,
        dca_ip: str = DEFAULT_DCA_IP,
        config_port: int = DEFAULT_CONFIG_PORT,
        *,
        dca_config_port: int | None = None,
        timeout_s: float = 1.0,
    ) -> None:
        self.dca_addr = (dca_ip, dca_config_port if dca_config_port is not None else config_port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((host_ip, config_port))
            self.sock.settimeout(timeout_s)
        except OSError:
            self.sock.close()
            raise
        self.timeouts = 0
        self.last_status: int | None = None

    def request(self, command: Command, payload: bytes = b"") -> ConfigReply:
        """Send one command and wait for its reply; async status replies (0x0A) are skipped."""
        self.sock.sendto(encode_request(command, payload), self.dca_addr)
        while True:
            try:
                data, _ = self.sock.recvfrom(MAX_DATAGRAM)
            except TimeoutError:
                self.timeouts += 1
                raise DCATimeout(
                    f"DCA1000 at {self.dca_addr[0]}:{self.dca_addr[1]} did not answer "
                    f"{command.name} within {self.sock.gettimeout()} s"
                ) from None
            try:
                reply = decode_reply(data)
            except ProtocolError as exc:
                raise DCAError(f"DCA1000 answered {command.name} with {exc}") from None
            if reply.command == Command.SYSTEM_ERROR and command != Command.SYSTEM_ERROR:
                continue  # unsolicited status
            if reply.command != command:
                raise DCAError(
                    f"DCA1000 answered {command.name} with a reply to 0x{reply.command:02X}"
                )
            self.last_status = reply.status
            return reply

    def command(self, command: Command, payload: bytes = b"") -> ConfigReply:
        """:meth:`request`, raising :class:`DCAError` on a non-zero status."""
        reply = self.request(command, payload)
        if not reply.ok:
            raise DCAError(f"DCA1000 refused {command.name} (status {reply.status})")
        return reply

    def setup(self, lanes: int, delay_us: float = 25.0) -> tuple[int, int, bool]:
        """Connect, read the FPGA version, configure the FPGA for ``lanes`` and the packets;
        returns the FPGA version ``(major, minor, playback)``."""
        self.command(Command.SYSTEM_CONNECT)
        version = fpga_version(self.request(Command.READ_FPGA_VERSION).status)
        self.command(Command.CONFIG_FPGA_GEN, config_fpga_payload(lanes))
        self.command(Command.CONFIG_PACKET_DATA, config_packet_payload(delay_us))
        return version

    def start_record(self) -> None:
        self.command(Command.RECORD_START)

    def stop_record(self) -> None:
        self.command(Command.RECORD_STOP)

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> DCA1000Client:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class DCA1000Receiver:
    """Data port receiver: reads datagrams into a :class:`FrameAssembler`.

    ``socket_buffer``: the requested SO_RCVBUF in bytes (the kernel caps it at
    ``net.core.rmem_max`` and reports double the granted value; :attr:`socket_buffer` is what
    it reports).  ``clock``: the arrival clock (s), wall time by default so stamps are ROS
    time."""

    def __init__(
        self,
        assembler: FrameAssembler,
        host_ip: str = DEFAULT_HOST_IP,
        data_port: int = DEFAULT_DATA_PORT,
        *,
        socket_buffer: int = 4 * 1024 * 1024,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.assembler = assembler
        self.clock = clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(socket_buffer))
            self.sock.bind((host_ip, data_port))
        except OSError:
            self.sock.close()
            raise
        self.socket_buffer = self.sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self._buf = bytearray(MAX_DATAGRAM)

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def poll(self, timeout_s: float, max_packets: int = 4096) -> list[AssembledFrame]:
        """Wait up to ``timeout_s`` for a datagram, then read what is queued (at most
        ``max_packets``); returns the frames completed."""
        out: list[AssembledFrame] = []
        view = memoryview(self._buf)
        self.sock.settimeout(timeout_s)
        for i in range(max_packets):
            try:
                n = self.sock.recv_into(self._buf)
            except (TimeoutError, BlockingIOError):
                break
            if i == 0:
                self.sock.setblocking(False)
            out += self.assembler.feed(self.clock(), view[:n])
        return out

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> DCA1000Receiver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
