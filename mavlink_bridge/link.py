"""Byte transports chosen by URL scheme, behind one small protocol.

``udpin:HOST:PORT``   bind there, answer whoever sent last (a GCS listening for a vehicle)
``udpout:HOST:PORT``  send there from an ephemeral port, or ``local_port`` when given
``tcp:HOST:PORT``     a TCP client (ArduPilot SITL serves 5760 + 10 i)

Every transport is non-blocking: :meth:`recv` returns the datagrams (or stream chunks)
waiting now. Endpoints bind to 127.0.0.1 unless a URL names another address.
"""

from __future__ import annotations

import errno
import random
import socket
from typing import Protocol

from mavlink_bridge.errors import BadUrl, BridgeError, short

MAX_DATAGRAM = 65535


class Transport(Protocol):
    url: str
    addressed: bool  # datagrams come with their sender's address (UDP)

    def send(self, data: bytes) -> bool: ...

    def recv(self) -> list[bytes]: ...

    def sender(self, index: int) -> tuple[str, int] | None:
        """Where datagram ``index`` of the last :meth:`recv` came from (None: a stream, or
        a transport without addresses)."""

    def offer(self, addr: tuple[str, int]) -> None:
        """A sender of the vehicle's valid frames, before the link is locked: a listening
        endpoint sends to every one offered (one of them is the vehicle)."""

    def lock(self, addr: tuple[str, int]) -> None:
        """The vehicle is at ``addr``: a listening endpoint sends there only, from now on."""

    def send_to(self, data: bytes, addr: tuple[str, int]) -> bool:
        """``data`` to ``addr`` only (a probe of another sender)."""

    def fileno(self) -> int: ...

    def close(self) -> None: ...


def parse_url(url: str) -> tuple[str, str, int]:
    """``scheme:host:port`` to its parts; raises :class:`BadUrl`. ``udp:`` is MAVProxy's
    and mavutil's spelling of ``udpin:`` (listen there)."""
    parts = url.split(":")
    if len(parts) == 3 and parts[0] == "udp":
        parts[0] = "udpin"
    if len(parts) != 3 or parts[0] not in ("udpin", "udpout", "tcp"):
        raise BadUrl("expected udpin:HOST:PORT (or udp:), udpout:HOST:PORT or tcp:HOST:PORT",
                     url=url)
    scheme, host, port_s = parts
    try:
        port = int(port_s)
    except ValueError:
        raise BadUrl(f"port {short(port_s, 20)!r} is not a number", url=url) from None
    if not 0 <= port <= 65535 or (port == 0 and scheme != "udpin"):
        raise BadUrl(f"port {short(port_s, 20)} out of range", url=url)
    return scheme, host or "127.0.0.1", port


def udp_port_holder(port: int) -> str | None:
    """Which process holds UDP ``port`` on this machine, as "pid N (command)" (Linux, from
    /proc; None when it cannot be told, e.g. another user's process)."""
    import os

    inodes = set()
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(table) as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            cols = row.split()
            if len(cols) > 9 and int(cols[1].rsplit(":", 1)[1], 16) == port:
                inodes.add(cols[9])
    if not inodes:
        return None
    targets = {f"socket:[{i}]" for i in inodes}
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            fds = os.listdir(f"/proc/{pid}/fd")
            if any(os.readlink(f"/proc/{pid}/fd/{fd}") in targets for fd in fds):
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    cmd = " ".join(f.read().replace(b"\0", b" ").decode(errors="replace")
                                   .split())
                return f"pid {pid} ({cmd[:80]})"
        except OSError:
            continue
    return None


def free_tcp_port(bind: str, preferred: int) -> int:
    """``preferred`` if it can be bound on ``bind``, else a free TCP port the system picks
    (for a server this tool starts, e.g. Rerun's viewer)."""
    for port in (preferred, 0):
        with socket.socket(socket.AF_INET6 if ":" in bind else socket.AF_INET) as sock:
            try:
                sock.bind((bind, port))
                return sock.getsockname()[1]
            except OSError:
                continue
    raise BridgeError(f"no free TCP port on {bind}")


def tcp_listening(host: str, port: int) -> bool:
    """Whether something accepts TCP connections on ``host:port``."""
    try:
        with socket.create_connection((host, port), timeout=0.2):
            return True
    except OSError:
        return False


class UdpTransport:
    """UDP, either bound (``udpin``) or aimed (``udpout``).

    A bound endpoint learns its peer: until :meth:`lock`, it sends to every address
    offered (each sender of the vehicle's valid frames, one of which is the vehicle); once
    locked, to the locked address only. Which sender is the vehicle is the channel's call
    (:class:`mavlink_bridge.channel.Channel`)."""

    def __init__(self, url: str, local_port: int | None = None) -> None:
        self.url = url
        scheme, host, port = parse_url(url)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        try:
            if scheme == "udpin":
                self.sock.bind((host, port))
                self.peer: tuple[str, int] | None = None
                self._fixed = False
            else:
                self.sock.bind(("127.0.0.1" if host.startswith("127.") else "0.0.0.0",
                                local_port or 0))
                self.peer = (host, port)
                self._fixed = True
        except OSError as exc:
            self.sock.close()
            where = host if scheme == "udpin" else "127.0.0.1"
            bound = port if scheme == "udpin" else (local_port or 0)
            holder = udp_port_holder(bound) if exc.errno == errno.EADDRINUSE else None
            who = f" (held by {holder})" if holder else ""
            raise BridgeError(f"cannot bind {where}:{bound}: {exc.strerror}{who}",
                              url=url) from None
        self.sock.setblocking(False)
        self.dropped = 0
        self.addressed = True
        self.locked = self._fixed
        self._candidates: list[tuple[str, int]] = []
        self._senders: list[tuple[str, int]] = []

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def send(self, data: bytes) -> bool:
        if self.locked or len(self._candidates) < 2:
            return self.send_to(data, self.peer)
        sent = False
        for addr in self._candidates:
            sent = self.send_to(data, addr) or sent
        return sent

    def send_to(self, data: bytes, addr: tuple[str, int] | None) -> bool:
        if addr is None:
            self.dropped += 1
            return False
        try:
            self.sock.sendto(data, addr)
            return True
        except OSError as exc:
            if exc.errno in (errno.ECONNREFUSED, errno.EAGAIN, errno.ENOBUFS):
                self.dropped += 1  # nobody listening (yet), or a full buffer: UDP drops
                return False
            raise BridgeError(f"send failed: {exc.strerror}", url=self.url) from None

    def recv(self) -> list[bytes]:
        out: list[bytes] = []
        self._senders = []
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:  # ICMP from an earlier send: nobody there
                continue
            self._senders.append(addr)
            out.append(data)

    def sender(self, index: int) -> tuple[str, int] | None:
        return self._senders[index]

    def offer(self, addr: tuple[str, int]) -> None:
        if self.locked:
            return
        if addr not in self._candidates:
            self._candidates.append(addr)
        self.peer = addr

    def lock(self, addr: tuple[str, int]) -> None:
        if not self._fixed:
            self.peer = addr
        self.locked = True
        self._candidates = []

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()


class TcpTransport:
    """A TCP client; the MAVLink parser reassembles the stream."""

    def __init__(self, url: str, timeout: float = 5.0) -> None:
        self.url = url
        _, host, port = parse_url(url)
        try:
            self.sock = socket.create_connection((host, port), timeout=timeout)
        except OSError as exc:
            raise BridgeError(f"cannot connect: {exc.strerror or exc}", url=url) from None
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)
        self.dropped = 0
        self.addressed = False

    def send(self, data: bytes) -> bool:
        try:
            self.sock.sendall(data)
            return True
        except BlockingIOError:
            self.dropped += 1
            return False
        except OSError as exc:
            raise BridgeError(f"connection lost: {exc.strerror}", url=self.url) from None

    def recv(self) -> list[bytes]:
        out: list[bytes] = []
        while True:
            try:
                data = self.sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            if not data:
                return out
            out.append(data)

    def sender(self, index: int) -> tuple[str, int] | None:
        return None  # one stream, one peer

    def offer(self, addr: tuple[str, int]) -> None:
        pass

    def lock(self, addr: tuple[str, int]) -> None:
        pass

    def send_to(self, data: bytes, addr: tuple[str, int]) -> bool:
        return self.send(data)  # one peer

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()


class MemoryTransport:
    """An in-memory datagram pipe end, for unit tests: :func:`memory_pair` makes two."""

    def __init__(self, url: str) -> None:
        self.url = url
        self.inbox: list[bytes] = []
        self.peer: MemoryTransport | None = None
        self.dropped = 0
        self.addressed = False

    def send(self, data: bytes) -> bool:
        if self.peer is None:
            self.dropped += 1
            return False
        self.peer.inbox.append(bytes(data))
        return True

    def recv(self) -> list[bytes]:
        out, self.inbox = self.inbox, []
        return out

    def sender(self, index: int) -> tuple[str, int] | None:
        return None

    def offer(self, addr: tuple[str, int]) -> None:
        pass

    def lock(self, addr: tuple[str, int]) -> None:
        pass

    def send_to(self, data: bytes, addr: tuple[str, int]) -> bool:
        return self.send(data)  # one peer

    def fileno(self) -> int:
        raise OSError("a memory transport has no file descriptor")

    def close(self) -> None:
        self.peer = None


def memory_pair(name: str = "mem") -> tuple[MemoryTransport, MemoryTransport]:
    a, b = MemoryTransport(f"{name}:a"), MemoryTransport(f"{name}:b")
    a.peer, b.peer = b, a
    return a, b


def udp_ports_free(ports: list[int], host: str = "127.0.0.1") -> bool:
    """Whether every UDP port in ``ports`` can be bound on ``host`` now."""
    socks = []
    try:
        for port in ports:
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks.append(sock)
            sock.bind((host, port))
        return True
    except OSError:
        return False
    finally:
        for sock in socks:
            sock.close()


def free_port_base(offsets: list[int], preferred: int, tries: int = 200,
                   seed: int | None = None) -> int:
    """A base port ``b`` with every ``b + offset`` free on 127.0.0.1: ``preferred`` when
    it is, else one drawn from 20000-59999 (for a private run, such as ``demo``'s, whose
    two sides agree on the ports between themselves)."""
    rng = random.Random(seed)
    span = max(offsets) + 1
    candidates = [preferred] + [rng.randrange(20000, 60000 - span) for _ in range(tries)]
    for base in candidates:
        if udp_ports_free([base + o for o in offsets]):
            return base
    raise BridgeError(f"no block of {span} free UDP ports on 127.0.0.1")


def open_transport(url: str, local_port: int | None = None) -> Transport:
    """The transport for ``url`` (see the module docstring)."""
    scheme, _, _ = parse_url(url)
    if scheme == "tcp":
        return TcpTransport(url)
    return UdpTransport(url, local_port)
