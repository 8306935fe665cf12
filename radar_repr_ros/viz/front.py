"""The view's front door: the port the user connects to, in front of the Foxglove SDK server.

The SDK's WebSocket server (Rust) accepts every handshake, whatever its ``Origin`` or ``Host``
(a web page open in the user's browser could read every stream: cross-site WebSocket, DNS
rebinding), has no client limit, and its ``stop()`` waits until every client's pending sends
are written: a client that never reads holds it, and the Python thread calling it, forever.
It has no hook for any of this, so :class:`Front` sits in front of it:

* the SDK server binds a private loopback address (``127.x.y.z``, random, and an ephemeral
  port: a web page cannot guess it, and a browser sends no request anywhere else), the front
  binds the user's ``host:port``;
* the front reads each connection's HTTP upgrade request (at most :data:`MAX_REQUEST_BYTES`,
  within :data:`HANDSHAKE_TIMEOUT_S`) and answers ``403`` to an ``Origin`` or ``Host`` it does
  not allow (:class:`Gate`) and ``503`` beyond ``max_clients``; the others are relayed to the
  SDK server byte for byte, request included, so the protocol stays the SDK's own;
* each direction buffers at most ``buffer_bytes``; beyond that it stops reading the other
  side, so a slow client's backlog stays in the SDK's bounded queue (the oldest messages
  dropped there), never in this process; a client whose buffer is full and that has not taken
  one byte for :data:`STALL_TIMEOUT_S` is closed (event ``stalled``): it frees its place;
* :meth:`Front.close` closes every socket at once, so the SDK's ``stop()`` that follows finds
  no client left to wait for.

No rclpy, no foxglove: plain sockets on one thread (``selectors``).
"""

from __future__ import annotations

import ipaddress
import os
import selectors
import socket
import threading
import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass, field
from urllib.parse import urlsplit

#: the most bytes of an upgrade request (request line and headers) the front reads
MAX_REQUEST_BYTES = 16 * 1024
#: a connection that has not sent its whole upgrade request by then is closed
HANDSHAKE_TIMEOUT_S = 5.0
DEFAULT_MAX_CLIENTS = 8  #: clients served at a time by default
MAX_CLIENTS = 1000  #: the largest client limit one may set
#: what a closing front waits for its thread
CLOSE_TIMEOUT_S = 2.0
#: a relayed client whose buffer is full and that took no byte for this long is closed, s
STALL_TIMEOUT_S = 10.0
#: Origins a browser page may connect from besides loopback and the configured host: the
#: Foxglove web app (its "Open connection" runs in the browser, with this Origin)
FOXGLOVE_APP_ORIGINS = ("https://app.foxglove.dev",)
_WILDCARD_HOSTS = ("0.0.0.0", "::", "")


def _is_loopback_name(name: str) -> bool:
    if name == "localhost" or name.endswith(".localhost"):
        return True  # RFC 6761: always loopback, browsers resolve it themselves
    try:
        return ipaddress.ip_address(name).is_loopback
    except ValueError:
        return False


def _is_ip_literal(name: str) -> bool:
    try:
        ipaddress.ip_address(name)
    except ValueError:
        return False
    return True


def host_name(header: str) -> str:
    """The host of a ``Host`` header or of a URL's authority, lower case, without port or
    brackets: ``"[::1]:8765"`` -> ``"::1"``, ``"LocalHost:80"`` -> ``"localhost"``."""
    text = header.strip().lower()
    if text.startswith("["):
        return text[1 : text.find("]")] if "]" in text else text[1:]
    if text.count(":") == 1:
        text = text.split(":", 1)[0]
    return text.rstrip(".")


@dataclass(frozen=True)
class Gate:
    """Which handshakes the front lets through.

    ``host``: the address the front binds; a ``Host`` header must name loopback or that host
    (for a wildcard bind, ``0.0.0.0`` or ``::``, any IP literal or this machine's name: a DNS
    rebinding attack needs a domain name of its own).  ``Origin``: absent (a program, not a
    browser page), a loopback or allowed host's origin, ``file://`` (a local app such as an
    Electron one; no web page has that origin), or one of ``origins`` exactly."""

    host: str = "127.0.0.1"
    origins: tuple[str, ...] = FOXGLOVE_APP_ORIGINS
    hostnames: frozenset[str] = field(default_factory=frozenset)

    @classmethod
    def for_host(cls, host: str, origins: Iterable[str] = FOXGLOVE_APP_ORIGINS) -> Gate:
        names = set()
        if host in _WILDCARD_HOSTS:
            fqdn = socket.getfqdn()
            names = {n.lower() for n in (socket.gethostname(), fqdn) if n}
            names |= {n.split(".")[0] + ".local" for n in names}  # mDNS
        return cls(
            host=host, origins=tuple(o.rstrip("/") for o in origins), hostnames=frozenset(names)
        )

    def host_ok(self, name: str) -> bool:
        if _is_loopback_name(name) or name == host_name(self.host):
            return True
        return self.host in _WILDCARD_HOSTS and (_is_ip_literal(name) or name in self.hostnames)

    def refusal(self, headers: dict[str, str]) -> str | None:
        """Why a handshake with these (lower-case) ``headers`` is refused, None to accept."""
        host = headers.get("host")
        if host is None:
            return "no Host header"
        if not self.host_ok(host_name(host)):
            return f"Host {host!r} is not this server"
        origin = headers.get("origin")
        if origin is None:
            return None
        if origin.rstrip("/") in self.origins:
            return None
        parts = urlsplit(origin)
        if parts.scheme in ("http", "https") and parts.hostname and self.host_ok(parts.hostname):
            return None
        if origin.lower() == "file://":  # a local app (Electron from file://): no web page's
            return None
        # "null" too: a sandboxed frame of any web page sends it (allow it by name if need be)
        return f"Origin {origin!r} is not allowed (viz_node parameter allowed_origins)"


def parse_request(head: bytes) -> tuple[str, dict[str, str]]:
    """The request line and the headers (names lower case; a repeated header keeps its first
    value) of an HTTP request head; ValueError when it is not one."""
    lines = head.decode("latin-1").split("\r\n")
    parts = lines[0].split(" ")
    if len(parts) != 3 or not parts[2].startswith("HTTP/"):
        raise ValueError("not an HTTP request")
    headers: dict[str, str] = {}
    for line in lines[1:]:
        name, sep, value = line.partition(":")
        if not sep or not name or name != name.strip():
            raise ValueError("a malformed header line")
        headers.setdefault(name.lower(), value.strip())
    return lines[0], headers


def http_response(status: str, reason: str) -> bytes:
    body = (reason + "\n").encode()
    return (
        f"HTTP/1.1 {status}\r\nContent-Type: text/plain\r\nContent-Length: {len(body)}\r\n"
        "Connection: close\r\n\r\n"
    ).encode() + body


def private_loopback_address() -> str:
    """A random address in 127.0.0.0/8 (Linux routes the whole block to ``lo``), so that the
    SDK's port is not one a web page can find by scanning 127.0.0.1; 127.0.0.1 where the
    block is not routed."""
    a, b, c = os.urandom(3)
    address = f"127.{a}.{b}.{max(c, 2)}"
    probe = socket.socket()
    try:
        probe.bind((address, 0))
    except OSError:
        return "127.0.0.1"
    finally:
        probe.close()
    return address


class _Link:
    """One client connection: its socket, the SDK side once accepted, a buffer each way."""

    def __init__(self, client: socket.socket, peer: str) -> None:
        self.client = client
        self.peer = peer
        self.upstream: socket.socket | None = None
        self.request = bytearray()
        self.to_client = bytearray()
        self.to_upstream = bytearray()
        self.deadline = time.monotonic() + HANDSHAKE_TIMEOUT_S
        self.sent_at = time.monotonic()  # when the client last took a byte (or connected)
        self.closing = False  # answered (refused): close once to_client is written

    def sockets(self) -> list[socket.socket]:
        return [s for s in (self.client, self.upstream) if s is not None]


class Front:
    """Listens on ``host:port`` (0: any free port, :attr:`port`), lets the handshakes ``gate``
    allows through to ``upstream`` (the SDK server's ``(address, port)``), at most
    ``max_clients`` at a time.  :meth:`events` hands out what happened since its last call,
    ``(key, text)``: ``connected``, ``left``, ``stalled`` (closed: it stopped reading), and the
    refusals ``refused_origin``, ``refused_host``, ``refused_full``, ``refused_request``."""

    def __init__(
        self,
        host: str,
        port: int,
        upstream: tuple[str, int],
        *,
        gate: Gate,
        max_clients: int = DEFAULT_MAX_CLIENTS,
        buffer_bytes: int = 256 * 1024,
        stall_timeout_s: float = STALL_TIMEOUT_S,
    ) -> None:
        if not 1 <= max_clients <= MAX_CLIENTS:
            raise ValueError(f"max_clients must be 1..{MAX_CLIENTS}, got {max_clients}")
        self.gate = gate
        self.upstream = upstream
        self.max_clients = int(max_clients)
        self.buffer_bytes = int(buffer_bytes)
        self.stall_timeout_s = float(stall_timeout_s)
        # filled by the front's thread, drained by the caller's (deque: thread-safe appends)
        self._events: deque[tuple[str, str]] = deque(maxlen=1000)
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.listener = socket.socket(family, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.listener.bind((host, int(port)))
            self.listener.listen(16)
        except OSError:
            self.listener.close()
            raise
        self.listener.setblocking(False)
        self.port = int(self.listener.getsockname()[1])
        self._links: list[_Link] = []
        self._wake_r, self._wake_w = socket.socketpair()
        self._stop = threading.Event()
        # rebuilt every round: poll's registrations are plain dict entries, epoll's syscalls
        self._selector = selectors.PollSelector()
        self._thread = threading.Thread(target=self._serve, name="radar-view-front", daemon=True)
        self._thread.start()

    @property
    def clients(self) -> int:
        """Connections relayed to the SDK server now."""
        return sum(link.upstream is not None for link in list(self._links))

    def events(self) -> list[tuple[str, str]]:
        """``[(key, text)]`` since the last call, oldest first."""
        out = []
        while self._events:
            out.append(self._events.popleft())
        return out

    def close(self, timeout_s: float = CLOSE_TIMEOUT_S) -> None:
        """Close the port and every connection (idempotent); returns within ``timeout_s``."""
        if self._stop.is_set():
            return
        self._stop.set()
        try:
            self._wake_w.send(b"x")
        except OSError:
            pass
        self._thread.join(timeout_s)

    # --- the thread ------------------------------------------------------------------------
    def _event(self, key: str, text: str) -> None:
        self._events.append((key, text))

    def _serve(self) -> None:
        try:
            while not self._stop.is_set():
                self._step()
        finally:  # every socket, whatever ended the loop
            for link in self._links:
                for s in link.sockets():
                    _close(s)
            self._links = []
            for s in (self.listener, self._wake_r, self._wake_w):
                _close(s)
            self._selector.close()

    def _step(self) -> None:
        sel = self._selector
        for s in list(sel.get_map() or {}):
            sel.unregister(s)
        sel.register(self._wake_r, selectors.EVENT_READ, None)
        sel.register(self.listener, selectors.EVENT_READ, None)  # beyond the limit: a 503
        for link in self._links:
            self._register(link)
        now = time.monotonic()
        waits = [link.deadline - now for link in self._links if link.upstream is None]
        for key, events in sel.select(timeout=max(0.0, min(waits, default=1.0))):
            if self._stop.is_set():
                return
            if key.fileobj is self.listener:
                self._accept()
            elif key.fileobj is not self._wake_r:
                self._service(key.data, key.fileobj, events)
        now = time.monotonic()
        for link in list(self._links):
            if link.upstream is None and now > link.deadline:
                if not link.closing:  # an answered one was counted already
                    self._event("refused_request", f"{link.peer} sent no upgrade request in time")
                self._drop(link)
            elif link.upstream is not None and len(link.to_client) < self.buffer_bytes:
                link.sent_at = now  # not behind: the SDK's queue is not held up by it
            elif link.upstream is not None and now - link.sent_at > self.stall_timeout_s:
                self._event(
                    "stalled",
                    f"closed client {link.peer}: it took no data for {self.stall_timeout_s:g} s",
                )
                self._drop(link)

    def _register(self, link: _Link) -> None:
        sel = self._selector
        client_events = 0
        if not link.closing and len(link.to_upstream) < self.buffer_bytes:
            client_events |= selectors.EVENT_READ
        if link.to_client:
            client_events |= selectors.EVENT_WRITE
        if client_events:
            sel.register(link.client, client_events, link)
        if link.upstream is not None:
            up_events = 0
            if len(link.to_client) < self.buffer_bytes:
                up_events |= selectors.EVENT_READ
            if link.to_upstream:
                up_events |= selectors.EVENT_WRITE
            if up_events:
                sel.register(link.upstream, up_events, link)

    def _accept(self) -> None:
        try:
            sock, address = self.listener.accept()
        except OSError:
            return
        sock.setblocking(False)
        self._links.append(_Link(sock, f"{address[0]}:{address[1]}"))

    def _service(self, link: _Link, sock, events: int) -> None:
        if link not in self._links:
            return  # dropped earlier in this round
        try:
            if events & selectors.EVENT_WRITE:
                out = link.to_client if sock is link.client else link.to_upstream
                sent = sock.send(out)
                del out[:sent]
                if sent and sock is link.client:
                    link.sent_at = time.monotonic()
                if link.closing and not link.to_client:
                    return self._drop(link)
            if events & selectors.EVENT_READ:
                data = sock.recv(65536)
                if not data:
                    return self._drop(link)
                if sock is link.upstream:
                    link.to_client += data
                elif link.upstream is not None:
                    link.to_upstream += data
                else:
                    self._handshake(link, data)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            self._drop(link)

    def _handshake(self, link: _Link, data: bytes) -> None:
        link.request += data
        end = link.request.find(b"\r\n\r\n")
        if end < 0:
            if len(link.request) > MAX_REQUEST_BYTES:
                self._refuse(
                    link,
                    "refused_request",
                    "431 Request Header Fields Too Large",
                    "request too large",
                )
            return
        try:
            _line, headers = parse_request(bytes(link.request[:end]))
        except ValueError as exc:
            return self._refuse(link, "refused_request", "400 Bad Request", str(exc))
        reason = self.gate.refusal(headers)
        if reason is not None:
            key = "refused_host" if reason.startswith(("Host", "no Host")) else "refused_origin"
            return self._refuse(link, key, "403 Forbidden", reason)
        if self.clients >= self.max_clients:
            return self._refuse(
                link,
                "refused_full",
                "503 Service Unavailable",
                f"the view serves at most {self.max_clients} clients at a time",
            )
        try:
            upstream = socket.create_connection(self.upstream, timeout=1.0)
        except OSError as exc:
            return self._refuse(link, "refused_request", "502 Bad Gateway", f"no server: {exc}")
        upstream.setblocking(False)
        link.upstream = upstream
        link.to_upstream += link.request  # the SDK server reads the request itself
        link.request = bytearray()
        self._event("connected", f"client {link.peer} connected")

    def _refuse(self, link: _Link, key: str, status: str, reason: str) -> None:
        self._event(key, f"refused a connection from {link.peer}: {reason} ({status[:3]})")
        link.to_client += http_response(status, reason)
        link.closing = True

    def _drop(self, link: _Link) -> None:
        for s in link.sockets():
            _close(s)
        if link in self._links:
            self._links.remove(link)
        if link.upstream is not None:
            self._event("left", f"client {link.peer} left")


def _close(sock: socket.socket) -> None:
    try:
        sock.shutdown(socket.SHUT_RDWR)
    except OSError:
        pass
    sock.close()
