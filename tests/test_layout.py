"""The package's shape (docs/DESIGN.md, "Package layout"): modules split by job, small enough to
read. Ruff holds the complexity (C901, at most 15); this holds the sizes."""

from __future__ import annotations

import ast
from pathlib import Path

import cableref

PACKAGE = Path(cableref.__file__).parent
MAX_MODULE_LINES = 700
MAX_FUNCTION_LINES = 80  # in the device modules (plc/): the ones three threads share


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def test_no_module_is_past_its_size() -> None:
    modules = _modules()
    assert len(modules) > 50  # the package, not an empty folder
    long = {
        str(p.relative_to(PACKAGE)): n
        for p in modules
        if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_MODULE_LINES
    }
    assert not long, f"modules over {MAX_MODULE_LINES} lines (split them by job): {long}"


def test_no_function_of_the_device_modules_is_past_its_size() -> None:
    long = {}
    for p in _modules():
        if "plc" not in p.relative_to(PACKAGE).parts:
            continue
        for node in ast.walk(ast.parse(p.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = (node.end_lineno or node.lineno) - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long[f"{p.relative_to(PACKAGE)}:{node.name}"] = n
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines in plc/: {long}"
