"""Opening the CAN bus of the bench link: python-can's ``virtual`` and ``socketcan`` interfaces, and
``tcp``, a CAN FD segment carried over TCP on the loopback address (a small bridge of our own:
python-can's ``udp_multicast`` is multicast and its ``socketcand`` client is classic CAN only).

The ``tcp`` segment: a hub (``CanTcpHub``) listens on HOST:PORT (127.0.0.1 unless told otherwise)
and forwards every frame a client sends to every other client, as a bus does (no echo to the
sender). Each frame on the stream is ``<d I B B`` (timestamp, identifier, flags, length) followed
by ``length`` data bytes; flags bit 0 extended identifier, 1 FD, 2 bit-rate switch, 3 error frame,
4 remote frame. ``./hhbus can-bench --can-interface tcp`` serves the hub; the gateway is a client.
"""
from __future__ import annotations

import ipaddress
import selectors
import socket
import struct
import threading
import time

import can

from hhbus_can_bench.interfaces import INTERFACES
from hhbus_can_bench.protocol import CanProtocolError
DEFAULT_TCP_PORT = 29536
_HEADER = struct.Struct("<dIBB")


def parse_tcp_channel(channel: str) -> tuple[str, int]:
    """HOST:PORT (HOST defaults to 127.0.0.1, PORT to 29536)."""
    host, _, port = (channel or "").rpartition(":")
    if not _:
        host, port = channel, ""
    host = host or "127.0.0.1"
    try:
        port_number = int(port) if port else DEFAULT_TCP_PORT
    except ValueError:
        raise CanProtocolError(f"argument --can-channel: {channel!r} is not HOST:PORT") from None
    if not 0 <= port_number <= 65535:
        raise CanProtocolError(f"argument --can-channel: port {port_number} is outside 0..65535")
    return host, port_number


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _pack(msg: can.Message) -> bytes:
    flags = (1 if msg.is_extended_id else 0) | (2 if msg.is_fd else 0) | (4 if msg.bitrate_switch else 0) \
        | (8 if msg.is_error_frame else 0) | (16 if msg.is_remote_frame else 0)
    data = bytes(msg.data)
    return _HEADER.pack(msg.timestamp or time.time(), msg.arbitration_id, flags, len(data)) + data


def _split(buffer: bytearray) -> list[bytes]:
    """Complete records at the front of ``buffer`` (removed from it)."""
    out = []
    while len(buffer) >= _HEADER.size:
        length = buffer[_HEADER.size - 1]
        end = _HEADER.size + length
        if len(buffer) < end:
            break
        out.append(bytes(buffer[:end]))
        del buffer[:end]
    return out


def _unpack(record: bytes) -> can.Message:
    timestamp, frame_id, flags, length = _HEADER.unpack_from(record)
    return can.Message(timestamp=timestamp, arbitration_id=frame_id, is_extended_id=bool(flags & 1),
                       is_fd=bool(flags & 2), bitrate_switch=bool(flags & 4), is_error_frame=bool(flags & 8),
                       is_remote_frame=bool(flags & 16), data=record[_HEADER.size:_HEADER.size + length])


class CanTcpHub:
    """The ``tcp`` segment's hub: a thread forwarding each client's frames to every other client."""

    def __init__(self, host: str = "127.0.0.1", port: int = DEFAULT_TCP_PORT):
        self.server = socket.create_server((host, port), reuse_port=False)
        self.server.setblocking(False)
        self.address = self.server.getsockname()[:2]
        self.selector = selectors.DefaultSelector()
        self.selector.register(self.server, selectors.EVENT_READ)
        self.clients: dict[socket.socket, bytearray] = {}
        self.frames_forwarded = 0
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="can-tcp-hub", daemon=True)
        self.thread.start()

    @property
    def channel(self) -> str:
        return f"{self.address[0]}:{self.address[1]}"

    def _run(self):
        while not self._stop.is_set():
            self._tick()
            for key, _events in self.selector.select(timeout=self._timeout()):
                sock = key.fileobj
                if sock is self.server:
                    try:
                        client, _addr = self.server.accept()
                    except BlockingIOError:
                        continue
                    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    client.setblocking(True)
                    self.clients[client] = bytearray()
                    self.selector.register(client, selectors.EVENT_READ)
                    continue
                try:
                    chunk = sock.recv(65536)
                except OSError:
                    chunk = b""
                if not chunk:
                    self._drop(sock)
                    continue
                buffer = self.clients[sock]
                buffer.extend(chunk)
                records = _split(buffer)
                if records:
                    self._forward(sock, records)

    # hooks of a hub that does more than forward (hhbus_can_bench.faults.FaultyHub)
    def _timeout(self) -> float:
        return 0.1

    def _tick(self) -> None:
        """Called before each wait for frames."""

    def _forward(self, sender, records: list[bytes]) -> None:
        """The records ``sender`` sent, to every other client."""
        self._send_to_others(sender, b"".join(records))
        self.frames_forwarded += len(records)

    def _send_to_others(self, sender, payload: bytes) -> None:
        for other in list(self.clients):
            if other is not sender:
                try:
                    other.sendall(payload)
                except OSError:
                    self._drop(other)

    def _drop(self, sock):
        self.clients.pop(sock, None)
        try:
            self.selector.unregister(sock)
        except (KeyError, ValueError):
            pass
        sock.close()

    def close(self):
        self._stop.set()
        self.thread.join(timeout=2.0)
        for sock in list(self.clients):
            self._drop(sock)
        self.selector.close()
        self.server.close()


class TcpBus(can.BusABC):
    """A python-can bus on the ``tcp`` segment: a client of ``CanTcpHub`` at HOST:PORT."""

    def __init__(self, channel: str, connect_timeout_s: float = 5.0, **kwargs):
        host, port = parse_tcp_channel(channel)
        deadline = time.monotonic() + connect_timeout_s
        while True:
            try:
                self._sock = socket.create_connection((host, port), timeout=1.0)
                break
            except OSError as exc:
                if time.monotonic() > deadline:
                    raise CanProtocolError(f"argument --can-channel: no CAN hub at {host}:{port} ({exc}); "
                                           "start './hhbus can-bench --can-interface tcp' first") from None
                time.sleep(0.05)
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._buffer = bytearray()
        self._pending: list[can.Message] = []
        self.channel_info = f"tcp {host}:{port}"
        super().__init__(channel=channel, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        try:
            self._sock.settimeout(timeout)
            self._sock.sendall(_pack(msg))
        except (TimeoutError, socket.timeout):
            raise can.CanOperationError("the CAN hub did not take the frame in time") from None
        except OSError as exc:
            raise can.CanOperationError(f"the CAN hub connection failed: {exc}") from None

    def _recv_internal(self, timeout):
        if not self._pending:
            self._sock.settimeout(timeout if timeout is None or timeout > 0 else 0.0)
            try:
                chunk = self._sock.recv(65536)
            except (TimeoutError, BlockingIOError, socket.timeout):
                return None, False
            except OSError as exc:
                raise can.CanOperationError(f"the CAN hub connection failed: {exc}") from None
            if not chunk:
                raise can.CanOperationError("the CAN hub closed the connection")
            self._buffer.extend(chunk)
            self._pending.extend(_unpack(r) for r in _split(self._buffer))
        if self._pending:
            return self._pending.pop(0), False
        return None, False

    def shutdown(self) -> None:
        super().shutdown()
        try:
            self._sock.close()
        except OSError:
            pass


def open_bus(interface: str, channel: str, receive_own_messages: bool = False) -> can.BusABC:
    """The bus of the bench link (CAN FD). ``virtual``: python-can's in-process bus (channel = its
    name); ``socketcan``: a Linux CAN interface (e.g. can0, vcan0) opened with FD frames;
    ``tcp``: a client of the loopback hub at HOST:PORT."""
    if interface not in INTERFACES:
        raise CanProtocolError(f"argument --can-interface: {interface!r} is not one of {', '.join(INTERFACES)}")
    if not channel:
        raise CanProtocolError("argument --can-channel: empty")
    if interface == "tcp":
        return TcpBus(channel)
    try:
        return can.Bus(interface=interface, channel=channel, fd=True, receive_own_messages=receive_own_messages)
    except (OSError, can.CanError, ValueError) as exc:
        raise CanProtocolError(f"argument --can-channel: cannot open {interface} channel {channel!r}: {exc}") from None


def drain(bus: can.BusABC) -> int:
    """Discard every frame already received (start of a run); the count."""
    n = 0
    while bus.recv(timeout=0.0) is not None:
        n += 1
    return n
