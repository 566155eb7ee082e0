"""AMS/TCP on port 48898 as a TwinCAT router serves it for one PLC runtime: frames to the
configured net id and AMS port go to the :class:`~cableref.plc.ams.device.AdsDevice`; a frame to
another port of that net id is answered "target port not found" (0x6), one to another net id
"target machine not found" (0x7), in the AMS header's error code as the router does. The
router's port service (an AMS/TCP frame with reserved value 0x1000, what a client on the PLC's
own machine sends to be given a port) is answered with the net id and a fresh port.

One thread accepts; each connection has a thread that reads its frames and answers them in
order; notifications are sent from the PLC's cycle (each connection's sends are serialised)."""

from __future__ import annotations

import contextlib
import socket
import struct
import threading

from cableref.plc.ams import protocol as p
from cableref.plc.ams.device import AdsDevice

_FIRST_CLIENT_PORT = 32905
_SEND_TIMEOUT = struct.pack("@ll", 1, 0)  # struct timeval: 1 s


class _Connection:
    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.closed = False
        self._send_lock = threading.Lock()

    def send(self, data: bytes) -> None:
        with self._send_lock:
            if self.closed:
                return
            try:
                self.sock.sendall(data)
            except OSError:
                self.close()

    def recv_exact(self, n: int) -> bytes | None:
        buf = bytearray()
        while len(buf) < n:
            try:
                chunk = self.sock.recv(n - len(buf))
            except OSError:
                return None
            if not chunk:
                return None
            buf += chunk
        return bytes(buf)

    def close(self) -> None:
        self.closed = True
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            self.sock.close()


class AmsServer:
    """The router of one simulated PLC: listens on ``ip_address:port`` (bound at creation,
    OSError when taken) for the device at AMS address ``net_id:ams_port``."""

    def __init__(
        self, device: AdsDevice, ip_address: str, port: int, net_id: str, ams_port: int
    ) -> None:
        self.device = device
        self.net_id = p.parse_net_id(net_id)
        self.ams_port = ams_port
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind((ip_address, port))
            self._listener.listen(8)
        except OSError:
            self._listener.close()
            raise
        self._conns: list[_Connection] = []
        self._lock = threading.Lock()
        self._closing = False
        self._next_port = _FIRST_CLIENT_PORT
        self._thread = threading.Thread(target=self._accept, name="ams-accept", daemon=True)
        self._threads: list[threading.Thread] = []

    def start(self) -> AmsServer:
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop listening and drop every connection (their notifications go with them)."""
        self._closing = True
        with contextlib.suppress(OSError):
            self._listener.shutdown(socket.SHUT_RDWR)
        with contextlib.suppress(OSError):
            self._listener.close()
        with self._lock:
            conns, self._conns = self._conns, []
        for c in conns:
            c.close()
            self.device.drop_peer(c)
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        for t in self._threads:
            t.join(timeout=1.0)

    @property
    def connections(self) -> int:
        with self._lock:
            return sum(not c.closed for c in self._conns)

    def _accept(self) -> None:
        while not self._closing:
            try:
                sock, _ = self._listener.accept()
            except OSError:
                return
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            # a client that stops reading is dropped after this long: notifications are sent
            # from the PLC's cycle, which must not wait on it
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, _SEND_TIMEOUT)
            conn = _Connection(sock)
            t = threading.Thread(target=self._serve, args=(conn,), name="ams-conn", daemon=True)
            with self._lock:
                if self._closing:
                    conn.close()
                    return
                self._conns = [c for c in self._conns if not c.closed] + [conn]
                self._threads = [x for x in self._threads if x.is_alive()] + [t]
            t.start()

    def _serve(self, conn: _Connection) -> None:
        try:
            while not conn.closed:
                head = conn.recv_exact(p.TCP_HEADER.size)
                if head is None:
                    return
                reserved, length = p.TCP_HEADER.unpack(head)
                if length > p.MAX_FRAME:
                    return  # not AMS: TwinCAT's router drops such a connection too
                body = conn.recv_exact(length) if length else b""
                if body is None:
                    return
                self._frame(conn, reserved, body)
        finally:
            conn.close()
            self.device.drop_peer(conn)

    def _frame(self, conn: _Connection, reserved: int, body: bytes) -> None:
        if reserved == p.TCP_PORT_CONNECT:  # a local client asks the router for a port
            with self._lock:
                port, self._next_port = self._next_port, self._next_port + 1
            reply = self.net_id + struct.pack("<H", port)
            conn.send(p.TCP_HEADER.pack(p.TCP_PORT_CONNECT, len(reply)) + reply)
            return
        if reserved != 0 or len(body) < p.AMS_HEADER.size:
            return  # a port close, or not an AMS packet: nothing to answer
        head = p.AmsHeader.unpack(body)
        if head.state_flags & p.SF_RESPONSE:
            return  # a client's answer (to a notification): nothing to do
        data = body[p.AMS_HEADER.size : p.AMS_HEADER.size + head.length]
        if head.target_net_id != self.net_id:
            conn.send(p.response(head, b"", p.ERR_TARGET_MACHINE_NOT_FOUND))
        elif head.target_port != self.ams_port:
            conn.send(p.response(head, b"", p.ERR_TARGET_PORT_NOT_FOUND))
        else:
            conn.send(p.response(head, self.device.request(conn, head, data)))


__all__ = ["AmsServer"]
