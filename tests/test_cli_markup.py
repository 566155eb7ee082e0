"""Console markup (issue 25, item 8): user text that rich renders is escaped by one helper.

rich reads ``[...]`` in what it prints as markup: a robot named ``[/x] close`` is a MarkupError
traceback, ``[bold]RB[/bold]`` loses its brackets, and an image path with ``[red]`` changes the
table. Every string that the command line hands rich is built from constants (whose tags must be
real styles: ``[mm]`` in a header is eaten too), numbers with a format (``{v:.3f}``), and user
text through ``cableref.cli._common.literal``. The check reads the command line's source, and
the commands are run as a user runs them.
"""

from __future__ import annotations

import ast
from pathlib import Path

from rich.markup import _parse as parse_markup
from rich.style import Style

import cableref.cli

CLI = Path(cableref.cli.__file__).parent
UI = CLI.parent / "ui"
#: The calls through which rich renders a string as markup.
RICH_CALLS = {"print", "add_row", "add_column", "log", "rule", "update", "Table", "grid", "Live"}
#: Keywords of those calls that are rendered as markup too (the others are styles, sizes).
RICH_KEYWORDS = {"title", "caption"}
#: Functions whose result is a renderable (a table, a grid), not markup text.
RENDERABLE_FUNCS = {"eq16_rich_table", "_coverage_table", "view", "Table", "grid", "ProgressBar"}
PRAGMA = "# markup: ours"


def _tags_are_styles(text: str) -> str | None:
    """None when every tag rich finds in ``text`` is a style (or its closing tag)."""
    for _, _, tag in parse_markup(text):
        if tag is None:
            continue
        name = tag.name.lstrip("/")
        if not name or tag.name.startswith("/"):
            continue
        try:
            Style.parse(tag.markup.strip("[]"))
        except Exception:  # noqa: BLE001 - rich's own error classes
            return f"[{tag.markup.strip('[]')}] is no style: rich eats it (write \\[)"
    return None


class _Checker(ast.NodeVisitor):
    def __init__(self, path: Path, source: str) -> None:
        self.path = path
        self.lines = source.splitlines()
        self.faults: list[str] = []
        self.renderables: set[str] = set()

    def fault(self, node: ast.AST, why: str) -> None:
        line = self.lines[node.lineno - 1]  # type: ignore[attr-defined]
        if PRAGMA in line:
            return
        self.faults.append(f"{self.path.name}:{node.lineno}: {why}: {line.strip()}")  # type: ignore[attr-defined]

    def collect(self, tree: ast.AST) -> None:
        """Names bound to renderables (a table), wherever in the module they are bound."""
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Assign)
                and isinstance(node.value, ast.Call)
                and _name(node.value.func) in RENDERABLE_FUNCS
            ):
                self.renderables |= {t.id for t in node.targets if isinstance(t, ast.Name)}

    def visit_Call(self, node: ast.Call) -> None:
        if _name(node.func) in RICH_CALLS and not _markup_off(node):
            for arg in node.args:
                self.check(arg)
            for kw in node.keywords:
                if kw.arg in RICH_KEYWORDS:
                    self.check(kw.value)
        self.generic_visit(node)

    def check(self, e: ast.expr) -> None:
        if isinstance(e, ast.Constant):
            if isinstance(e.value, str) and (why := _tags_are_styles(e.value)):
                self.fault(e, why)
        elif isinstance(e, ast.JoinedStr):
            text = "".join(v.value for v in e.values if isinstance(v, ast.Constant))
            if why := _tags_are_styles(text):
                self.fault(e, why)
            for v in e.values:
                if isinstance(v, ast.FormattedValue) and not _safe_value(v):
                    self.fault(e, f"{{{ast.unparse(v.value)}}} interpolated without literal()")
        elif isinstance(e, ast.BinOp) and isinstance(e.op, ast.Add):
            self.check(e.left)
            self.check(e.right)
        elif isinstance(e, ast.IfExp):
            self.check(e.body)
            self.check(e.orelse)
        elif isinstance(e, ast.Call):
            name = _name(e.func)
            if name == "literal" or name in RENDERABLE_FUNCS:
                return
            if name == "join" and len(e.args) == 1:
                arg = e.args[0]
                elt = arg.elt if isinstance(arg, ast.GeneratorExp | ast.ListComp) else arg
                self.check(elt)
                return
            self.fault(e, f"{ast.unparse(e)} rendered as markup without literal()")
        elif isinstance(e, ast.Name) and e.id in self.renderables:
            return
        elif isinstance(e, ast.Starred):
            self.check(e.value)
        else:
            self.fault(e, f"{ast.unparse(e)} rendered as markup without literal()")


def _name(f: ast.expr) -> str:
    if isinstance(f, ast.Attribute):
        return f.attr
    if isinstance(f, ast.Name):
        return f.id
    return ""


def _markup_off(node: ast.Call) -> bool:
    return any(
        kw.arg == "markup" and isinstance(kw.value, ast.Constant) and kw.value.value is False
        for kw in node.keywords
    )


def _safe_value(v: ast.FormattedValue) -> bool:
    if v.format_spec is not None and v.conversion == -1:
        return True  # a number's format ({v:.3f}, {n:2d}): no brackets in it
    return isinstance(v.value, ast.Call) and _name(v.value.func) == "literal"


def markup_faults(paths: list[Path]) -> list[str]:
    faults: list[str] = []
    for path in paths:
        source = path.read_text(encoding="utf-8")
        checker = _Checker(path, source)
        tree = ast.parse(source)
        checker.collect(tree)
        checker.visit(tree)
        faults += checker.faults
    return faults


def _sources() -> list[Path]:
    paths = sorted(CLI.glob("*.py"))
    paths += [p for p in sorted(UI.glob("*.py")) if "rich" in p.read_text(encoding="utf-8")]
    return paths


def test_rich_markup_gets_user_text_only_through_literal() -> None:
    faults = markup_faults(_sources())
    assert not faults, "\n".join(faults)


def test_the_check_finds_what_it_is_for(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text(
        "console.print(f'stored {path}')\n"
        "table.add_row(r['image'], 'yes')\n"
        "Table(title=f'{robot.name}: IK')\n"
        "table.add_column('length [m]')\n"
        "console.print(f'[bold]{n:2d}[/bold] {literal(name)}')\n"  # fine
        "console.print(f'{path}', markup=False)\n",  # fine
        encoding="utf-8",
    )
    faults = markup_faults([bad])
    assert [f.split(":")[1] for f in faults] == ["1", "2", "3", "4"], faults
