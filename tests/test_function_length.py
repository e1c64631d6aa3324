"""No function in ``twin/`` or ``controllers/`` is longer than 80 lines, except where
:data:`ALLOWED` says why (issue 22: "No function in twin/ or controllers/ is over 80
lines, except where the note says why").

How a function is measured: the strict reading. Its length is every source line from its
``def`` line to its last line, inclusive: the signature, the docstring, comments and blank
lines inside it all count (decorators do not). A nested function counts towards its parent
and is also measured on its own, under the qualified name ``outer.inner``; a method is
``Class.method``.

The allowlist holds no stale entries: a named function that is gone, or is no longer over
the limit, fails the test too, so that the list only ever shrinks to what still needs a
reason.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("twin", "controllers")
MAX_LINES = 80

# "path:qualified.name" -> why it is longer than MAX_LINES.
ALLOWED: dict[str, str] = {
    "twin/hal/mavlink/server.py:RigServer.__init__":
        "22 of its lines are the signature, its 18 parameters one per line; the body "
        "(about 60 lines, under 80) sets the server's state, one field per line",
}


def function_lengths() -> dict[str, int]:
    """``{"path:qualified.name": lines}`` for every function under :data:`PACKAGES`."""
    lengths: dict[str, int] = {}

    def walk(node: ast.AST, path: str, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                name = prefix + child.name
                lengths[f"{path}:{name}"] = child.end_lineno - child.lineno + 1
                walk(child, path, name + ".")
            elif isinstance(child, ast.ClassDef):
                walk(child, path, prefix + child.name + ".")
            else:
                walk(child, path, prefix)

    for package in PACKAGES:
        for file in sorted((ROOT / package).rglob("*.py")):
            path = file.relative_to(ROOT).as_posix()
            walk(ast.parse(file.read_text(encoding="utf-8"), filename=path), path, "")
    return lengths


def test_the_measure_counts_signature_docstring_and_blank_lines():
    source = 'def f(\n    a,\n):\n    """Doc.\n\n    More."""\n\n    return a\n'
    (node,) = ast.parse(source).body
    assert node.end_lineno - node.lineno + 1 == len(source.splitlines()) == 8


def test_no_function_is_over_80_lines_unless_allowed():
    lengths = function_lengths()
    too_long = {name: n for name, n in lengths.items()
                if n > MAX_LINES and name not in ALLOWED}
    assert not too_long, (
        f"functions over {MAX_LINES} lines (split them into named steps, or add them to "
        f"ALLOWED with the reason): "
        + ", ".join(f"{name} ({n})" for name, n in sorted(too_long.items())))


def test_the_allowlist_holds_no_stale_entries():
    lengths = function_lengths()
    gone = sorted(name for name in ALLOWED if name not in lengths)
    short = sorted(f"{name} ({lengths[name]})" for name in ALLOWED
                   if name in lengths and lengths[name] <= MAX_LINES)
    assert not gone, f"ALLOWED names functions that no longer exist: {', '.join(gone)}"
    assert not short, (f"ALLOWED names functions now within {MAX_LINES} lines (drop them): "
                       + ", ".join(short))


def test_every_allowance_gives_a_reason():
    assert all(reason.strip() for reason in ALLOWED.values())
    assert not [name for name, reason in ALLOWED.items() if "being split" in reason], (
        "a work-in-progress note is not a reason")
