"""Many viewers of a live view, in a process of their own (their reading takes none of the
measured process's CPU): ``python tests/_viewers.py HOST PORT N_EVENTS N_STREAMS``.

A line ``open`` on stdin opens every client (``/events`` or ``/stream.mjpg``), each reading all
it is sent; once each has its answer's status line, one JSON line says how many were accepted
(200) and refused (503). A line ``close`` closes them all and answers ``{"closed": N}`` with the
bytes read; the end of stdin ends the process.
"""

from __future__ import annotations

import json
import queue
import selectors
import socket
import sys
import threading


def _read(sel: selectors.BaseSelector, status: dict[int, str]) -> int:
    """Read what has come (bytes read); a client's first line gives its status."""
    received = 0
    for key, _ in sel.select(timeout=0.05):
        i, head = key.data
        try:
            data = key.fileobj.recv(65536)  # type: ignore[union-attr]
        except OSError:
            data = b""
        received += len(data)
        if i not in status:
            head += data
            if b"\r\n" in head or not data:
                status[i] = head.split(b" ", 2)[1].decode() if b" " in head else "closed"
        if not data:
            sel.unregister(key.fileobj)
            key.fileobj.close()  # type: ignore[union-attr]
    return received


def main() -> None:
    host, port, n_events, n_streams = sys.argv[1], int(sys.argv[2]), *map(int, sys.argv[3:5])
    paths = ["/events"] * n_events + ["/stream.mjpg"] * n_streams
    commands: queue.Queue[str] = queue.Queue()

    def read_commands() -> None:
        for line in sys.stdin:
            commands.put(line.strip())
        commands.put("exit")

    threading.Thread(target=read_commands, daemon=True).start()
    sel = selectors.DefaultSelector()
    status: dict[int, str] = {}
    received = 0
    reported = True
    while True:
        try:
            cmd = commands.get(timeout=0.0 if sel.get_map() else None)
        except queue.Empty:
            cmd = ""
        if cmd in ("close", "exit"):
            for key in list(sel.get_map().values()):
                sel.unregister(key.fileobj)
                key.fileobj.close()  # type: ignore[union-attr]
            print(json.dumps({"closed": len(status), "bytes": received}), flush=True)
            status.clear()
            if cmd == "exit":
                return
        elif cmd == "open":
            for i, path in enumerate(paths):
                s = socket.create_connection((host, port))
                s.sendall(f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n".encode())
                s.setblocking(False)
                sel.register(s, selectors.EVENT_READ, (i, bytearray()))
            reported = False
        received += _read(sel, status)
        if not reported and len(status) == len(paths):
            reported = True
            codes = list(status.values())
            print(json.dumps({"accepted": codes.count("200"), "refused": codes.count("503")}),
                  flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
