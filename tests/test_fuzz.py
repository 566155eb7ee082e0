"""A fuzz pass over the loaders and parsers (issue 18, item 7).

Random and mutated robot files, cell files, pattern specs, poses and MJPEG byte streams: each
either loads or raises a ``CablerefError`` (never another exception, never a hang), within a time
bound per example (hypothesis' deadline, generous: the CI cores are shared) and, for the parts in
Python, a memory bound (tracemalloc's peak). The example counts keep the whole file well under a
minute of CI time.
"""

from __future__ import annotations

import math
import tracemalloc
from collections.abc import Callable
from datetime import timedelta
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import cableref as cr
from cableref.app.cell import PACKAGE_DATA, default_cell, load_cell
from cableref.camera import MultipartParser
from cableref.vision import Pattern

T = TypeVar("T")
ROBOT_TEXT = (PACKAGE_DATA / "robots" / "ipanema3.toml").read_text(encoding="utf-8")
#: Bytes of Python allocations one example may peak at: the inputs are at most a few KB.
MEMORY_BOUND = 64 * 1024 * 1024

FUZZ = settings(
    deadline=timedelta(seconds=5),
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,  # the same examples on every run: a failure in CI reproduces locally
)

#: Fragments that make TOML (and cableref's keys) interesting when spliced into a file.
TOKENS = [
    "[",
    "]",
    "[[",
    "]]",
    "{",
    "}",
    "=",
    ",",
    '"',
    "'",
    "\n",
    "#",
    "0",
    "-1",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "true",
    '"x"',
    "[]",
    "[1, 2]",
    "[[1, 0], [0, 1]]",
    "9223372036854775807",
    "[[cables]]\n",
    "[sim]\n",
    "[ads]\n",
    "pulley_radius = 0\n",
    "\x00",
    "é",
    "[bold]",
]


def bounded(fn: Callable[[], T]) -> T | cr.CablerefError:
    """``fn()``'s result, or the CablerefError it raised; any other exception fails the test,
    and so does a Python allocation peak above MEMORY_BOUND."""
    tracemalloc.start()
    try:
        try:
            return fn()
        except cr.CablerefError as exc:
            assert str(exc), "an error names what is wrong"
            return exc
        finally:
            _, peak = tracemalloc.get_traced_memory()
            assert peak < MEMORY_BOUND, f"peak {peak / 1e6:.1f} MB"
    finally:
        tracemalloc.stop()


@st.composite
def mutated(draw: st.DrawFn, text: str) -> str:
    """``text`` with 1 to 4 edits: a span deleted, a token inserted, a span replaced."""
    s = text
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(s)))
        j = min(len(s), i + draw(st.integers(0, 40)))
        op = draw(st.sampled_from(["delete", "insert", "replace"]))
        tok = draw(st.sampled_from(TOKENS) | st.text(max_size=8))
        if op == "delete":
            s = s[:i] + s[j:]
        elif op == "insert":
            s = s[:i] + tok + s[i:]
        else:
            s = s[:i] + tok + s[j:]
    return s


# --- robot files ---------------------------------------------------------------------------------


@settings(FUZZ, max_examples=150)
@given(st.one_of(mutated(ROBOT_TEXT), st.text(max_size=300)))
@pytest.mark.slow
def test_robot_files(text: str) -> None:
    r = bounded(lambda: cr.Robot.from_toml_str(text))
    if isinstance(r, cr.Robot):
        assert r.n_cables >= 6
        assert np.all(np.isfinite(r.base)) and np.all(r.pulley_radius >= 0)
    else:
        assert "\n" not in str(r), str(r)  # one line


# --- cell files ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cell_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzzcells")


def _cell_text(d: Path) -> str:
    text = default_cell("homing").read_text(encoding="utf-8")
    robot = (PACKAGE_DATA / "robots" / "ipanema3.toml").as_posix()
    text = text.replace('robot = "../robots/ipanema3.toml"', f'robot = "{robot}"')
    return text.replace('data_dir = "cableref-data"', f'data_dir = "{(d / "data").as_posix()}"')


@settings(
    FUZZ,
    max_examples=80,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(data=st.data())
def test_cell_files(cell_dir: Path, data: st.DataObject) -> None:
    text = data.draw(mutated(_cell_text(cell_dir)))
    p = cell_dir / "cell.toml"
    p.write_text(text, encoding="utf-8")
    r = bounded(lambda: load_cell(p))
    if isinstance(r, cr.CablerefError):
        assert isinstance(r, cr.ConfigError), repr(r)  # a bad file is a config error
        assert "\n" not in str(r), str(r)
    else:
        assert r.procedure.window_s <= 600 and r.sim.fps <= 240  # the bounds hold


# --- pattern specs -------------------------------------------------------------------------------

SPEC = st.builds(
    lambda kind, c, r, s, rest: f"{kind}:{c}x{r}:{s}{rest}",
    st.sampled_from(["chessboard", "charuco", "circles", "x", ""]),
    # Up to 3000 a side: past the bound, yet a regression shows as the memory bound failing
    # (3000 x 3000 object points are ~200 MB), not as the OOM killer ending the machine's work.
    st.integers(-3, 3000),
    st.integers(-3, 3000),
    st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10, 10**9)),
    st.sampled_from(["", ":", ":DICT_4X4_50", ":16.0", ":DICT_4X4_50:x", ":0:1e308"]),
)


@settings(FUZZ, max_examples=200)
@given(st.one_of(SPEC, st.text(max_size=60)))
def test_pattern_specs(spec: str) -> None:
    r = bounded(lambda: Pattern.parse(spec))
    if isinstance(r, Pattern):
        assert r.object_points.shape[0] >= 4


# --- poses ---------------------------------------------------------------------------------------

NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-3.0, 3.0),
    st.sampled_from([1e300, -1e154, 1e-320, 0.0]),
)


@settings(FUZZ, max_examples=300)
@given(st.lists(NUMBER, min_size=0, max_size=8))
def test_poses(ipanema: cr.Robot, pose: list[float]) -> None:
    lengths = bounded(lambda: ipanema.ik(pose))
    if not isinstance(lengths, cr.CablerefError):
        assert len(pose) == 6 and np.all(np.isfinite(lengths)) and np.all(lengths > 0)
    details = bounded(lambda: ipanema.ik_details(pose))
    if not isinstance(details, cr.CablerefError):
        assert np.all(np.isfinite(details.lengths)) and np.all(np.isfinite(details.directions))
    assert isinstance(lengths, cr.CablerefError) == isinstance(details, cr.CablerefError)


# --- MJPEG byte streams --------------------------------------------------------------------------

JPEG = b"\xff\xd8\xff\xe0" + bytes(range(256)) * 4 + b"\xff\xd9"


def _part(boundary: bytes, body: bytes, length: int | None) -> bytes:
    head = b"--" + boundary + b"\r\nContent-Type: image/jpeg\r\n"
    if length is not None:
        head += b"Content-Length: " + str(length).encode() + b"\r\n"
    return head + b"\r\n" + body + b"\r\n"


@st.composite
def mjpeg_stream(draw: st.DrawFn) -> tuple[bytes | None, bytes, list[int]]:
    boundary = draw(st.sampled_from([b"frame", b"--myboundary", b"x" * 70, b"a b"]))
    parts = []
    for _ in range(draw(st.integers(0, 5))):
        body = draw(st.sampled_from([JPEG, b"", b"--" + boundary, draw(st.binary(max_size=300))]))
        length = draw(st.sampled_from([None, len(body), 0, -1, 10**12, len(body) + 7]))
        parts.append(_part(boundary.lstrip(b"-"), body, length))
    stream = bytearray(b"".join(parts))
    for _ in range(draw(st.integers(0, 4))):  # corrupt it: flipped, cut and spliced bytes
        if not stream:
            break
        i = draw(st.integers(0, len(stream) - 1))
        op = draw(st.sampled_from(["flip", "cut", "splice"]))
        if op == "flip":
            stream[i] ^= draw(st.integers(1, 255))
        elif op == "cut":
            del stream[i : i + draw(st.integers(1, 64))]
        else:
            stream[i:i] = draw(st.sampled_from([b"\r\n\r\n", b"--", b"--" + boundary, b"\n" * 9]))
    raw = draw(st.binary(max_size=200))
    data = bytes(stream) if draw(st.booleans()) else raw + bytes(stream)
    given_boundary = draw(st.sampled_from([None, boundary, b'"' + boundary + b'"']))
    cuts = sorted(draw(st.lists(st.integers(0, len(data)), max_size=12)))
    return given_boundary, data, cuts


@settings(FUZZ, max_examples=300)
@given(mjpeg_stream(), st.sampled_from([64, 2048, 1 << 20]))
@pytest.mark.slow
def test_mjpeg_streams(stream: tuple[bytes | None, bytes, list[int]], max_part: int) -> None:
    boundary, data, cuts = stream

    def parse() -> list[tuple[bytes, dict[str, str]]]:
        parser = MultipartParser(boundary, max_part)
        out: list[tuple[bytes, dict[str, str]]] = []
        last = 0
        for cut in [*cuts, len(data)]:
            chunk = data[last:cut]
            last = cut
            out += parser.feed(chunk)
            # the documented bound: one part's bytes plus one chunk (plus its delimiter and
            # headers, 16 KB at most)
            assert len(parser._buf) <= max_part + len(chunk) + 16 * 1024 + 200
        return out

    parts = bounded(parse)
    if not isinstance(parts, cr.CablerefError):
        for body, headers in parts:
            assert len(body) <= max_part and isinstance(headers, dict)


def test_fuzz_helpers_see_non_cableref_errors() -> None:
    """The harness itself: any other exception escapes ``bounded`` (and fails a test)."""

    def boom() -> Any:
        raise ZeroDivisionError

    with pytest.raises(ZeroDivisionError):
        bounded(boom)
    assert isinstance(bounded(lambda: cr.Robot.from_toml_str("x")), cr.ConfigError)
    assert math.isfinite(1.0)
