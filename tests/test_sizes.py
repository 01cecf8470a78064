"""The size limits of issue 21, kept: no module of the package over 600 lines, no class over 250,
no function (or method) over 80, each counted from its ``def``/``class`` line to its last line,
docstring and nested definitions included (the ``ast`` line numbers)."""

from __future__ import annotations

import ast
import pathlib

import mpdem_petsc

MODULE_LINES, CLASS_LINES, FUNCTION_LINES = 600, 250, 80
ROOT = pathlib.Path(mpdem_petsc.__file__).parent


def oversized(text: str, where: str) -> list[str]:
    """Every module, class and function of the source ``text`` above its limit."""
    found = []
    n = len(text.splitlines())
    if n > MODULE_LINES:
        found.append(f"MODULE {where} {n}")
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ClassDef):
            kind, limit = "CLASS", CLASS_LINES
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            kind, limit = "FUNC", FUNCTION_LINES
        else:
            continue
        size = node.end_lineno - node.lineno + 1
        if size > limit:
            found.append(f"{kind} {where}:{node.name} {size}")
    return found


def test_no_module_class_or_function_is_over_its_limit():
    files = sorted(ROOT.rglob("*.py"))
    assert len(files) > 50  # the whole package is measured
    found = [f for p in files for f in oversized(p.read_text(), str(p.relative_to(ROOT.parent)))]
    assert not found, "\n".join(found)


def test_the_measure_finds_what_is_over_and_counts_to_the_last_line():
    body = "".join(f"    x{i} = {i}\n" for i in range(FUNCTION_LINES - 1))
    at_limit = f"def f():\n{body}"  # FUNCTION_LINES lines
    assert oversized(at_limit, "m") == []
    over = f"class C:\n    def g(self):\n        '''doc'''\n{''.join('    ' + ln for ln in body.splitlines(True))}"
    assert oversized(over, "m") == [f"FUNC m:g {FUNCTION_LINES + 1}"]
    big_class = "class C:\n" + "".join(f"    def m{i}(self):\n        return {i}\n" for i in range(CLASS_LINES // 2))
    assert oversized(big_class, "m") == [f"CLASS m:C {2 * (CLASS_LINES // 2) + 1}"]
    long_module = "x = 0\n" * (MODULE_LINES + 1)
    assert oversized(long_module, "m") == [f"MODULE m {MODULE_LINES + 1}"]
    assert oversized("x = 0\n" * MODULE_LINES, "m") == []
