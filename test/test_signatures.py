"""Functions and modules a newcomer can read (issue 30 part 3): no function of the packages
takes more than 8 positional parameters (a numba kernel, ``@njit``, at most 12: the arm goes as
one ``ArmArrays``, scratch buffers and related scalars as NamedTuples), and no module is over
520 lines, but for the listed exceptions, each with its reason.

Positional parameters: those a call may pass by position (``def f(a, b, /, c, *, d)`` has 3),
``self`` and ``cls`` of methods not counted."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("flexarm_planner", "flexarm_sim")

#: at most this many positional parameters
MAX_POSITIONAL = 8
MAX_POSITIONAL_KERNEL = 12
#: at most this many lines per module
MAX_LINES = 520

#: Modules still over :data:`MAX_LINES`, each with why it is not split yet; one that is split is
#: taken off (test_the_long_module_exceptions_are_still_needed).
LONG_MODULES: dict[str, str] = {
    "flexarm_planner/planning/planner.py":
        "the one planning API: scoring, refinement, safeguards, the band and the rescue search "
        "are modules of their own already; what is left is the selection the three methods "
        "share and the results it builds, to move into a module of its own (2026-12-24)",
}


def _modules() -> list[Path]:
    return sorted(p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py"))


def _is_kernel(fn: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """Whether ``fn`` is decorated with numba's ``njit`` (or ``jit``), called or not."""
    for d in fn.decorator_list:
        target = d.func if isinstance(d, ast.Call) else d
        name = target.attr if isinstance(target, ast.Attribute) else getattr(target, "id", "")
        if name in ("njit", "jit"):
            return True
    return False


def positional_parameters(fn: ast.FunctionDef | ast.AsyncFunctionDef, method: bool) -> int:
    """How many parameters of ``fn`` a call may pass by position (``self``/``cls`` of a method
    not counted)."""
    names = [a.arg for a in fn.args.posonlyargs + fn.args.args]
    if method and names and names[0] in ("self", "cls"):
        names = names[1:]
    return len(names)


def too_many_positional(source: str) -> list[tuple[int, str, int, int]]:
    """(line, qualified name, positional parameters, limit) of every function of ``source``
    over its limit."""
    out = []

    def visit(node: ast.AST, prefix: str, in_class: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                limit = MAX_POSITIONAL_KERNEL if _is_kernel(child) else MAX_POSITIONAL
                count = positional_parameters(child, in_class)
                if count > limit:
                    out.append((child.lineno, prefix + child.name, count, limit))
                visit(child, f"{prefix}{child.name}.", False)
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.", True)
            else:
                visit(child, prefix, in_class)

    visit(ast.parse(source), "", False)
    return out


@pytest.mark.parametrize("path", _modules(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_no_function_takes_too_many_positional_parameters(path: Path) -> None:
    bad = [f"{path.relative_to(ROOT).as_posix()}:{line} {name}: {count} positional parameters "
           f"(at most {limit})" for line, name, count, limit in too_many_positional(
               path.read_text(encoding="utf-8"))]
    assert not bad, ("group related arguments (the arm as ArmArrays, buffers and scalars as a "
                     "NamedTuple) or make the optional ones keyword-only (*,):\n"
                     + "\n".join(bad))


def _lines(path: Path) -> int:
    return len(path.read_text(encoding="utf-8").splitlines())


def test_no_module_is_too_long() -> None:
    long = [f"{p.relative_to(ROOT).as_posix()}: {_lines(p)} lines" for p in _modules()
            if _lines(p) > MAX_LINES and p.relative_to(ROOT).as_posix() not in LONG_MODULES]
    assert not long, (f"modules over {MAX_LINES} lines (split them by concept, or list one in "
                      "LONG_MODULES with the reason it cannot be split now):\n"
                      + "\n".join(long))


def test_the_long_module_exceptions_are_still_needed() -> None:
    """Every listed module exists and is still over the limit: one that was split is taken off
    :data:`LONG_MODULES`."""
    stale = [rel for rel in sorted(LONG_MODULES)
             if not (ROOT / rel).is_file() or _lines(ROOT / rel) <= MAX_LINES]
    assert not stale, "no longer over the limit (remove from LONG_MODULES): " + ", ".join(stale)


@pytest.mark.parametrize("source, found", [
    ("def f(a, b, c, d, e, f, g, h): pass", []),
    ("def f(a, b, c, d, e, f, g, h, i): pass", [(1, "f", 9, 8)]),
    ("def f(a, b, c, d, e, f, g, h, *, i, j): pass", []),
    ("def f(a, b, /, c, d, e, f, g, h, i): pass", [(1, "f", 9, 8)]),
    ("def f(a, b, c, d, e, f, g, h, *args, **kw): pass", []),
    ("class C:\n    def m(self, a, b, c, d, e, f, g, h): pass", []),
    ("class C:\n    def m(self, a, b, c, d, e, f, g, h, i): pass", [(2, "C.m", 9, 8)]),
    ("def outer():\n    def inner(a, b, c, d, e, f, g, h, i): pass", [(2, "outer.inner", 9, 8)]),
    ("def f(self, a, b, c, d, e, f, g, h): pass", [(1, "f", 9, 8)]),  # not a method
    ("@njit(cache=True)\ndef k(a, b, c, d, e, f, g, h, i, j, k, l): pass", []),
    ("@numba.njit\ndef k(a, b, c, d, e, f, g, h, i, j, k, l, m): pass", [(2, "k", 13, 12)]),
    ("@functools.cache\ndef k(a, b, c, d, e, f, g, h, i): pass", [(2, "k", 9, 8)]),
])
def test_the_count(source: str, found: list) -> None:
    assert too_many_positional(source) == found
