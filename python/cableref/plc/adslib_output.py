"""AdsLib's own output, kept off the user's terminal.

AdsLib (the C++ library inside pyads) logs to ``std::cerr``, i.e. file descriptor 2, from C:
"Socket(): connect failed" once per connection attempt, hundreds of lines while a PLC is
unreachable. ``contextlib.redirect_stderr`` cannot catch that (it swaps ``sys.stderr`` only), and
AdsLib writes from the threads of every ADS call (the bridge's heartbeat thread too), so a capture
around single calls would race. Instead one process-wide capture is held while any
:class:`~cableref.plc.ads.controller.AdsController` is open: fd 2 goes into a pipe, a reader
thread logs AdsLib's lines (recognised by their ``<ISO time> <Level>: `` prefix) at debug level on
the ``cableref.plc.adslib`` logger and forwards every other line unchanged to the original stderr,
so the program's own messages (progress lines, warnings, tracebacks) still reach the user.
"""

from __future__ import annotations

import logging
import os
import re
import sys
import threading

log = logging.getLogger("cableref.plc.adslib")

#: AdsLib's log line: ``2024-05-01T12:00:00+0000 Warning: Socket(): connect failed``.
ADSLIB_LINE = re.compile(rb"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\S* (Verbose|Info|Warning|Error): ")
#: Its time stamp alone, and the rest of its line alone: AdsLib writes a line in pieces
#: (``std::cerr << stamp << level << text``), so another thread's whole line can land between
#: the stamp and the level; the pipe then holds ``STAMP <our line>`` and ``Error: ...`` apart.
ADSLIB_STAMP = re.compile(rb"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\S* ")
ADSLIB_REST = re.compile(rb"^(Verbose|Info|Warning|Error): ")


class _Fd2Capture:
    """The reference-counted capture of fd 2 (see the module's docstring)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._users = 0
        self._saved: int | None = None
        self._thread: threading.Thread | None = None
        #: AdsLib lines captured since the process started.
        self.adslib_lines = 0
        #: AdsLib's stamp was seen with another line spliced in: its rest is still to come.
        self._split = False

    @property
    def active(self) -> bool:
        return self._users > 0

    def acquire(self) -> None:
        with self._lock:
            self._users += 1
            if self._users > 1:
                return
            try:
                _flush_stderr()
                r, w = os.pipe()
                saved = os.dup(2)
                os.dup2(w, 2)
                os.close(w)
            except OSError:
                self._users -= 1
                raise
            self._saved = saved
            self._thread = threading.Thread(
                target=self._pump, args=(r, saved), name="adslib-stderr", daemon=True
            )
            self._thread.start()

    def release(self) -> None:
        with self._lock:
            if self._users == 0:
                return
            self._users -= 1
            if self._users > 0 or self._saved is None:
                return
            _flush_stderr()
            saved, self._saved = self._saved, None
            # fd 2 was the pipe's only write end: restoring it ends the reader at EOF.
            os.dup2(saved, 2)
            if self._thread is not None:
                self._thread.join(timeout=2.0)
                self._thread = None
            os.close(saved)

    def _pump(self, r: int, out: int) -> None:
        pending = b""
        try:
            while True:
                chunk = os.read(r, 65536)
                if not chunk:
                    break
                pending += chunk
                *lines, pending = pending.split(b"\n")
                for line in lines:
                    self._line(line + b"\n", out)
                # A partial line that cannot be AdsLib's (it starts with its time stamp) goes
                # out now: a prompt or a progress bar must not wait for its newline.
                if pending and not pending[:1].isdigit():
                    _write_all(out, pending)
                    pending = b""
            if pending:
                self._line(pending, out)
        finally:
            os.close(r)

    def _line(self, line: bytes, out: int) -> None:
        if ADSLIB_LINE.match(line) or (self._split and ADSLIB_REST.match(line)):
            self._split = False
            self.adslib_lines += 1
            log.debug("AdsLib said: %s", line.decode("utf-8", "replace").rstrip())
            return
        stamp = ADSLIB_STAMP.match(line)
        if stamp is not None:  # AdsLib's stamp, then another writer's whole line: keep that
            self._split = True
            line = line[stamp.end() :]
        if line.strip():
            _write_all(out, line)


def _flush_stderr() -> None:
    try:
        sys.stderr.flush()
    except (AttributeError, OSError, ValueError):
        pass


def _write_all(fd: int, data: bytes) -> None:
    try:
        while data:
            data = data[os.write(fd, data) :]
    except OSError:
        pass


#: The one capture of this process.
CAPTURE = _Fd2Capture()

__all__ = ["ADSLIB_LINE", "CAPTURE"]
