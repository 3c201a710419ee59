"""Count code lines of the Python files under a folder: blank, comment and docstring lines excluded.

Usage: ``python scripts/count_code_lines.py [FOLDER] [-v]`` (default ``bayes_gpdm``); ``-v`` lists
every file. A line counts when it holds a token other than a comment, a newline or indentation,
and is not part of a module, class or function docstring (multi-line strings that are not
docstrings, e.g. CSS or HTML templates, count).
"""

from __future__ import annotations

import ast
import io
import pathlib
import sys
import tokenize

SKIPPED = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT}


def docstring_lines(tree: ast.AST) -> set[int]:
    lines = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            body = node.body
            first = body[0] if body else None
            if (
                isinstance(first, ast.Expr)
                and isinstance(first.value, ast.Constant)
                and isinstance(first.value.value, str)
            ):
                lines.update(range(first.lineno, first.end_lineno + 1))
    return lines


def code_lines(path: pathlib.Path) -> int:
    src = path.read_text(encoding="utf-8")
    doc = docstring_lines(ast.parse(src))
    lines = set()
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type in SKIPPED or tok.type == tokenize.ENDMARKER:
            continue
        lines.update(n for n in range(tok.start[0], tok.end[0] + 1) if n not in doc)
    return len(lines)


def main(argv: list[str]) -> int:
    folders = [a for a in argv if not a.startswith("-")] or ["bayes_gpdm"]
    files = sorted(f for folder in folders for f in pathlib.Path(folder).rglob("*.py"))
    total = 0
    for f in files:
        n = code_lines(f)
        total += n
        if "-v" in argv:
            print(f"{n:6d} {f}")
    print(f"{total} code lines in {len(files)} files")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
