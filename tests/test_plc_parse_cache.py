"""The cache of blark's parses: a miss parses and writes an entry (atomically), a second call
is answered from memory, a new process from disk; a corrupt entry is ignored and rebuilt; a
changed file is a new entry; a project with one file changed re-parses that file only."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from cableref.plc.project import CODE_SUFFIXES, compiled_files, default_project
from cableref.plc.st import load_sources, parse_cache
from cableref.plc.st.parse_cache import STATS, cache_dir, cache_key, clear_memory, parse_file

SMALL = default_project().parent / "DUTs" / "E_CableRefState.TcDUT"


@pytest.fixture
def private_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """An empty cache directory of the test's own and an empty memory cache."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setattr(parse_cache, "_MEMORY", {})
    return cache_dir()


def _counts() -> tuple[int, int, int]:
    return STATS.memory_hits, STATS.disk_hits, STATS.parses


def _delta(before: tuple[int, int, int]) -> tuple[int, int, int]:
    after = _counts()
    return (after[0] - before[0], after[1] - before[1], after[2] - before[2])


def test_cache_dir_follows_xdg(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache_dir() == tmp_path / "cableref" / "st-parse"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/dir")  # not absolute: ignored, as XDG says
    assert cache_dir() == Path.home() / ".cache" / "cableref" / "st-parse"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_dir() == Path.home() / ".cache" / "cableref" / "st-parse"


def test_miss_then_memory_then_disk(private_cache: Path) -> None:
    before = _counts()
    parts = parse_file(SMALL)
    assert _delta(before) == (0, 0, 1)
    assert [p.identifier for p in parts] == ["E_CableRefState/declaration"]
    entry = private_cache / f"{cache_key(SMALL, SMALL.read_bytes())}.pickle"
    assert entry.is_file()
    assert [p.name for p in private_cache.iterdir()] == [entry.name]  # no temporary file left
    before = _counts()
    assert parse_file(SMALL) is parts
    assert _delta(before) == (1, 0, 0)
    clear_memory()  # as a new process: the entry on disk answers
    before = _counts()
    again = parse_file(SMALL)
    assert _delta(before) == (0, 1, 0)
    assert repr(again) == repr(parts)


def test_corrupt_entry_is_ignored_and_rebuilt(private_cache: Path) -> None:
    parts = parse_file(SMALL)
    entry = private_cache / f"{cache_key(SMALL, SMALL.read_bytes())}.pickle"
    for garbage in (b"", b"not a pickle", entry.read_bytes()[:40], b"\x80\x04K\x01."):
        entry.write_bytes(garbage)  # empty, junk, truncated, a pickle of something else (1)
        clear_memory()
        before = _counts()
        rebuilt = parse_file(SMALL)
        assert _delta(before) == (0, 0, 1), garbage
        assert repr(rebuilt) == repr(parts)
        clear_memory()
        before = _counts()
        parse_file(SMALL)  # the rebuilt entry is good
        assert _delta(before) == (0, 1, 0)


def test_changed_file_is_a_new_entry(private_cache: Path, tmp_path: Path) -> None:
    copy = tmp_path / SMALL.name
    shutil.copy(SMALL, copy)
    parse_file(copy)
    text = copy.read_text(encoding="utf-8")
    copy.write_text(text.replace("IDLE  := 0,", "IDLE  := 0, // changed"), encoding="utf-8")
    before = _counts()
    parse_file(copy)
    assert _delta(before) == (0, 0, 1)
    assert len(list(private_cache.iterdir())) == 2


def test_unwritable_cache_costs_only_the_parse(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    monkeypatch.setattr(parse_cache, "_MEMORY", {})
    before = _counts()
    assert parse_file(SMALL)
    assert _delta(before) == (0, 0, 1)


def test_a_project_with_one_changed_file_reparses_that_file_only(tmp_path: Path) -> None:
    n_files = sum(p.suffix in CODE_SUFFIXES for p in compiled_files(default_project()))
    load_sources(default_project())  # every file of the shipped project in memory
    shutil.copytree(default_project().parent, tmp_path / "CableRef")
    changed = tmp_path / "CableRef" / "DUTs" / SMALL.name
    text = changed.read_text(encoding="utf-8")
    changed.write_text(text.replace("IDLE  := 0,", "IDLE  := 0, // moved"), encoding="utf-8")
    before = _counts()
    src = load_sources(tmp_path / "CableRef" / default_project().name)
    memory, disk, parses = _delta(before)
    assert (memory, disk + parses) == (n_files - 1, 1)
    assert src.paths["E_CableRefState"] == changed


@pytest.mark.slow
def test_a_changed_body_reparses_that_part_only(private_cache: Path, tmp_path: Path) -> None:
    main = default_project().parent / "POUs" / "MAIN.TcPOU"
    copy = tmp_path / main.name
    shutil.copy(main, copy)
    first = parse_file(copy)
    text = copy.read_text(encoding="utf-8")
    assert "bInit := FALSE;" in text
    copy.write_text(text.replace("bInit := FALSE;", "bInit := 0 > 1;"), encoding="utf-8")
    before = STATS.part_parses
    second = parse_file(copy)
    assert STATS.part_parses - before == 1  # the body; the declaration from its part's entry
    assert [p.identifier for p in second] == [p.identifier for p in first]
    assert repr(second[0]) == repr(first[0]) and repr(second[1]) != repr(first[1])
