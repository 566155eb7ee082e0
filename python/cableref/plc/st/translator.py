"""Statements of the Structured Text as Python source: assignments, calls, IF / CASE / FOR /
WHILE / REPEAT / EXIT / CONTINUE / RETURN, and the initial values of declarations. Every
generated line remembers the ST line it came from (``line_map``), for run-time errors."""

from __future__ import annotations

import itertools
from collections.abc import Callable
from pathlib import Path

from blark import transform as tf

from cableref.plc.st.expressions import (
    ConstantOverrides,
    ExprTranslator,
    Scope,
)
from cableref.plc.st.types import (
    ArrayT,
    MethodParts,
    Node,
    Sources,
    StructT,
    StType,
    int_literal,
    is_int,
    is_real,
    type_name,
    unsupported,
)


class Translator(ExprTranslator):
    """The Python source of one FB of ``path``, line by line (:attr:`lines`)."""

    def __init__(
        self,
        src: Sources,
        path: Path,
        fb_vars: dict[str, StType],
        fb_methods: dict[str, MethodParts],
        constants_override: ConstantOverrides | None,
    ) -> None:
        super().__init__(src, path, fb_vars, fb_methods, constants_override)
        self.lines: list[str] = []
        self.line_map: dict[int, int] = {}  # generated line -> ST line
        self.line_text: dict[int, str] = {}  # ST line -> its statement's first line
        self.tmp = itertools.count()
        self._statements: dict[type, Callable[[Node, int, bool], None]] = {
            tf.AssignmentStatement: self._assignment,
            tf.FunctionCallStatement: self._call_statement,
            tf.IfStatement: self._if,
            tf.CaseStatement: self._case,
            tf.ForStatement: self._for,
            tf.WhileStatement: self._while,
            tf.RepeatStatement: self._repeat,
            tf.ExitStatement: self._exit_continue,
            tf.ContinueStatement: self._exit_continue,
            tf.ReturnStatement: self._return,
            tf.NoOpStatement: lambda s, ind, in_loop: self.emit(ind, "pass", s),
        }

    def reset_scope(self, scope: Scope | None = None) -> None:
        self.scope = scope or Scope({}, self.fb_vars)

    def emit(self, indent: int, text: str, node: Node = None) -> None:
        self.lines.append("    " * indent + text)
        line = getattr(getattr(node, "meta", None), "line", None)
        if line is not None:
            self.line_map[len(self.lines)] = line
            self.line_text.setdefault(line, str(node).strip().splitlines()[0][:80])

    def block(self, stl: Node | None, indent: int, in_loop: bool = False) -> None:
        stmts = list(stl.statements) if stl is not None else []
        if not stmts:
            self.emit(indent, "pass")
        for s in stmts:
            self.statement(s, indent, in_loop)

    def statement(self, s: Node, ind: int, in_loop: bool) -> None:
        for cls in type(s).__mro__:  # as isinstance: a subclass is handled as its base
            handler = self._statements.get(cls)
            if handler is not None:
                handler(s, ind, in_loop)
                return
        raise unsupported(s, self.path)

    def init_statement(self, target: str, t: StType, init: Node, ind: int) -> None:
        """``target := init`` for a declaration's initial value (``[1, 2(0)]`` for arrays)."""
        if isinstance(init, tf.ArrayInitialization):
            if not isinstance(t, ArrayT) or len(t.dims) != 1:
                raise unsupported(init, self.path, "array initialisers of 1-D arrays only")
            parts = []
            for el in init.elements:
                code, _ = self.expr(el.element)
                count = int_literal(el.count) if el.count is not None else 1
                parts.append(f"[{code}] * {count}")
            self.emit(ind, f"_acopy({target}, {' + '.join(parts)})", init)
            return
        if isinstance(t, ArrayT | StructT):
            raise unsupported(init, self.path, "this initialiser")
        code, tv = self.expr(init)
        self._check_assign(init, t, tv)
        self.emit(ind, f"{target} = {code}", init)

    # -- one method per statement
    def _assignment(self, s: Node, ind: int, in_loop: bool) -> None:
        value, tv = self.expr(s.expression)
        for target in s.variables:
            prop = self.property_target(target)
            if prop is not None:
                self._check_assign(s, self.fb_props[prop][0], tv)
                self.emit(ind, f"self.{prop}__set({value})", s)
                continue
            code, t = self.variable(target)
            self._check_assign(s, t, tv)
            if isinstance(t, ArrayT):
                self.emit(ind, f"_acopy({code}, {value})", s)
            elif isinstance(t, StructT):
                self.emit(ind, f"_acopy_struct({code}, {value})", s)
            elif code.startswith("self."):
                raise unsupported(s, self.path, "assigning an interface variable")
            else:
                self.emit(ind, f"{code} = {value}", s)

    def _call_statement(self, s: Node, ind: int, in_loop: bool) -> None:
        code, _ = self.call(s, statement=True)
        self.emit(ind, code, s)

    def _condition(self, node: Node, e: Node) -> str:
        c, t = self.expr(e)
        if t != "BOOL":
            raise unsupported(node, self.path, f"a condition of type {type_name(t)}")
        return c

    def _if(self, s: Node, ind: int, in_loop: bool) -> None:
        self.emit(ind, f"if {self._condition(s, s.if_expression)}:", s)
        self.block(s.statements, ind + 1, in_loop)
        for ei in s.else_ifs:
            self.emit(ind, f"elif {self._condition(s, ei.if_expression)}:", ei)
            self.block(ei.statements, ind + 1, in_loop)
        if s.else_clause is not None:
            self.emit(ind, "else:", s.else_clause)
            self.block(s.else_clause.statements, ind + 1, in_loop)

    def _case(self, s: Node, ind: int, in_loop: bool) -> None:
        c, _ = self.expr(s.expression)
        tmp = f"_case{next(self.tmp)}"
        self.emit(ind, f"{tmp} = {c}", s)
        kw = "if"
        for el in s.cases:
            conds = []
            for match in el.matches:
                if isinstance(match, tf.PartialSubrange):
                    lo, _ = self.expr(match.start)
                    hi, _ = self.expr(match.stop)
                    conds.append(f"{lo} <= {tmp} <= {hi}")
                else:
                    mc, _ = self.expr(match)
                    conds.append(f"{tmp} == {mc}")
            self.emit(ind, f"{kw} {' or '.join(conds)}:", el)
            self.block(el.statements, ind + 1, in_loop)
            kw = "elif"
        if s.else_clause is not None:
            self.emit(ind, "else:" if s.cases else "if True:", s.else_clause)
            self.block(s.else_clause.statements, ind + 1, in_loop)

    def _for(self, s: Node, ind: int, in_loop: bool) -> None:
        ctl, t = self.variable(s.control)
        if not is_int(t):
            raise unsupported(s, self.path, "a non-integer FOR variable")
        lo, _ = self.expr(s.from_)
        hi, _ = self.expr(s.to)
        step = 1
        if s.step is not None:
            if not isinstance(s.step, tf.Integer):
                raise unsupported(s, self.path, "a FOR step other than an integer literal")
            step = int_literal(s.step)
        end = f"({hi}) + 1" if step > 0 else f"({hi}) - 1"
        tmp = f"_i{next(self.tmp)}"
        self.emit(ind, f"for {tmp} in range({lo}, {end}, {step}):", s)
        self.emit(ind + 1, f"{ctl} = {tmp}", s)
        self.block(s.statements, ind + 1, True)

    def _while(self, s: Node, ind: int, in_loop: bool) -> None:
        self.emit(ind, f"while {self._condition(s, s.expression)}:", s)
        self.block(s.statements, ind + 1, True)

    def _repeat(self, s: Node, ind: int, in_loop: bool) -> None:
        self.emit(ind, "while True:", s)
        self.block(s.statements, ind + 1, True)
        self.emit(ind + 1, f"if {self._condition(s, s.expression)}:", s)
        self.emit(ind + 2, "break", s)

    def _exit_continue(self, s: Node, ind: int, in_loop: bool) -> None:
        if not in_loop:
            raise unsupported(s, self.path, "outside a loop")
        self.emit(ind, "break" if isinstance(s, tf.ExitStatement) else "continue", s)

    def _return(self, s: Node, ind: int, in_loop: bool) -> None:
        rn = self.scope.return_name
        if self.scope.return_code is not None:
            self.emit(ind, f"return {self.scope.return_code}", s)
        else:
            self.emit(ind, f"return m.{rn}" if rn else "return", s)

    def _check_assign(self, node: Node, t: StType, tv: StType) -> None:
        if isinstance(t, ArrayT | StructT) or isinstance(tv, ArrayT | StructT):
            if t != tv:
                raise unsupported(node, self.path, f"{type_name(tv)} into {type_name(t)}")
            return
        if tv == "VOID":
            raise unsupported(node, self.path, "the value of a call without a result")
        if is_real(tv) and is_int(t):
            raise unsupported(node, self.path, "a REAL into an integer without conversion")
        if (t == "BOOL") != (tv == "BOOL"):
            raise unsupported(node, self.path, f"{type_name(tv)} into {type_name(t)}")
