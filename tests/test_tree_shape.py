"""The shape of the tree: no module over 400 lines, no function over 80 lines without a reason.

A function may run longer when its ``def`` line carries a ``# long: <reason>`` comment (one line that
says why it reads better whole). Packages are listed in ROOTS; the numbers are lines of the file as
stored (decorators and docstring included).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
ROOTS = ("core",)
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80
REASON_TAG = "# long:"
# Known offenders, each with its reason; the tests fail on any other, and on an entry that no longer offends.
ALLOWED_MODULES = {
}
ALLOWED_FUNCTIONS: dict[str, str] = {}


def module_lines(path: Path) -> int:
    return len(path.read_text().splitlines())


def long_functions(path: Path, limit: int = MAX_FUNCTION_LINES) -> list[tuple[str, int, int]]:
    """(qualified name, first line, length) of the functions in ``path`` longer than ``limit`` lines whose
    ``def`` line (or, for a signature over several lines, its last line) has no ``# long:`` reason."""
    text = path.read_text()
    lines = text.splitlines()
    out = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}{child.name}"
                start = min([child.lineno] + [d.lineno for d in child.decorator_list])
                length = (child.end_lineno or child.lineno) - start + 1
                body_first = child.body[0].lineno
                header = lines[child.lineno - 1:max(body_first - 1, child.lineno)]
                if length > limit and not any(REASON_TAG in h for h in header):
                    out.append((name, child.lineno, length))
                visit(child, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")

    visit(ast.parse(text), "")
    return out


def _files() -> list[Path]:
    return sorted(p for root in ROOTS for p in (REPO / root).rglob("*.py"))


def test_measures_what_it_claims(tmp_path):
    short = "def f():\n" + "    x = 1\n" * 10  # lines 1-11
    long_body = "    x = 1\n" * 90
    (tmp_path / "m.py").write_text(short + "\n\ndef g(\n    a,\n):\n" + long_body  # g: lines 14-106
                                   + "\n\nclass C:\n    def h(self):  # long: one table, row by row\n"
                                   + "    " + long_body.replace("\n    ", "\n        "))  # h: lines 110-200
    found = long_functions(tmp_path / "m.py")
    assert [(n, ln) for n, ln, _ in found] == [("g", 14)] and found[0][2] == 93
    assert module_lines(tmp_path / "m.py") == 11 + 2 + 93 + 2 + 92


@pytest.mark.parametrize("root", ROOTS)
def test_no_module_over_400_lines(root):
    big = {str(p.relative_to(REPO)): n for p in _files() if p.is_relative_to(REPO / root)
           and (n := module_lines(p)) > MAX_MODULE_LINES}
    assert not set(big) - set(ALLOWED_MODULES), f"modules over {MAX_MODULE_LINES} lines: {big}"
    stale = [m for m in ALLOWED_MODULES if m.startswith(f"{root}/") and m not in big]
    assert not stale, f"allowed but no longer over {MAX_MODULE_LINES} lines (remove from ALLOWED_MODULES): {stale}"


@pytest.mark.parametrize("root", ROOTS)
def test_no_function_over_80_lines_without_a_reason(root):
    found = {f"{p.relative_to(REPO)}:{name}": f"{p.relative_to(REPO)}:{ln} {name} ({n} lines)"
             for p in _files() if p.is_relative_to(REPO / root) for name, ln, n in long_functions(p)}
    new = [v for k, v in found.items() if k not in ALLOWED_FUNCTIONS]
    assert not new, (f"functions over {MAX_FUNCTION_LINES} lines without a '{REASON_TAG} <reason>' comment on "
                     f"their def line:\n" + "\n".join(new))
    stale = [f for f in ALLOWED_FUNCTIONS if f.startswith(f"{root}/") and f not in found]
    assert not stale, f"allowed but no longer over {MAX_FUNCTION_LINES} lines (remove from ALLOWED_FUNCTIONS): {stale}"


# radarviz/: the same rule, with its own allow-list (long functions there carry `# long:` reasons).
RADARVIZ_ALLOWED_MODULES = {
}


def test_radarviz_modules_and_functions():
    files = sorted((REPO / "radarviz").rglob("*.py"))
    big = {str(p.relative_to(REPO)): n for p in files if (n := module_lines(p)) > MAX_MODULE_LINES}
    assert not set(big) - set(RADARVIZ_ALLOWED_MODULES), f"modules over {MAX_MODULE_LINES} lines: {big}"
    stale = [m for m in RADARVIZ_ALLOWED_MODULES if m not in big]
    assert not stale, (f"allowed but no longer over {MAX_MODULE_LINES} lines (remove from "
                       f"RADARVIZ_ALLOWED_MODULES): {stale}")
    long = [f"{p.relative_to(REPO)}:{ln} {name} ({n} lines)" for p in files for name, ln, n in long_functions(p)]
    assert not long, (f"functions over {MAX_FUNCTION_LINES} lines without a '{REASON_TAG} <reason>' comment on "
                      f"their def line:\n" + "\n".join(long))
