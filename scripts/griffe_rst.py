"""A griffe extension of the documentation site (``mkdocs.yml``): the package's docstrings are
Google style with reStructuredText inline markup, rendered as Markdown by mkdocstrings. Before
they are rendered (the source is not changed):

* a role (``:func:`name```, ``:class:`~pkg.mod.Name```) becomes the name as code (``~`` keeps the
  last component, as Sphinx shows it);
* ``.. math:: tex`` becomes display mathematics (``$$tex$$``, converted to MathML by
  ``scripts/mkdocs_hooks.py``);
* a doctest (a run of lines from one starting ``>>>`` to the next blank line) becomes a fenced
  ``pycon`` block, so that its brackets are not read as Markdown links;
* a simple table (``====  ====`` borders) becomes a fenced ``text`` block, shown as written;
* a literal block's ``::`` becomes ``:`` (alone on its line, it goes): the indented block after
  it is a Markdown code block already.
"""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?:py:)?(?:func|class|data|meth|attr|mod|exc|obj|const):`(~?)([^`]+)`")
_BORDER = re.compile(r"^[ \t]*=+([ \t]+=+)+[ \t]*$")
_LITERAL = re.compile(r"(?m)(\S)::$|^[ \t]*::$")
_MATH = re.compile(r"^(?P<indent>[ \t]*)\.\. math::[ \t]*(?P<tex>.*)$")


def _role(match: re.Match) -> str:
    name = match[2].split(".")[-1] if match[1] else match[2]
    return f"`{name}`"


def _math_blocks(text: str) -> str:
    """``.. math:: tex`` on one line, or followed by an indented block, as ``$$ ... $$``."""
    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        match = _MATH.match(lines[i])
        i += 1
        if match is None:
            out.append(lines[i - 1])
            continue
        indent, tex = match["indent"], [match["tex"].strip()] if match["tex"].strip() else []
        while i < len(lines) and (
            not lines[i].strip() or len(lines[i]) - len(lines[i].lstrip()) > len(indent)
        ):
            tex.append(lines[i].strip())
            i += 1
        while tex and not tex[-1]:
            tex.pop()
        out += [f"{indent}$$", *(f"{indent}{t}" for t in tex if t), f"{indent}$$", ""]
    return "\n".join(out)


def _fence_tables(text: str) -> str:
    """Each reStructuredText simple table as a fenced ``text`` block (borders to last border)."""
    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        if not _BORDER.match(lines[i]):
            out.append(lines[i])
            i += 1
            continue
        end = i + 1
        while end < len(lines) and not (
            _BORDER.match(lines[end]) and (end + 1 == len(lines) or not lines[end + 1].strip())
        ):
            end += 1
        if end == len(lines):  # no closing border: not a table
            out.append(lines[i])
            i += 1
            continue
        indent = lines[i][: len(lines[i]) - len(lines[i].lstrip())]
        block = [ln[len(indent) :] if ln.startswith(indent) else ln for ln in lines[i : end + 1]]
        out += [f"{indent}```text", *(f"{indent}{b}" for b in block), f"{indent}```"]
        i = end + 1
    return "\n".join(out)


def _fence_doctests(text: str) -> str:
    lines, out, i = text.split("\n"), [], 0
    while i < len(lines):
        line = lines[i]
        stripped = line.lstrip()
        if not stripped.startswith(">>>"):
            out.append(line)
            i += 1
            continue
        indent = line[: len(line) - len(stripped)]
        block = []
        while i < len(lines) and lines[i].strip():
            block.append(lines[i][len(indent) :] if lines[i].startswith(indent) else lines[i])
            i += 1
        out += [f"{indent}```pycon", *(f"{indent}{b}" for b in block), f"{indent}```"]
    return "\n".join(out)


def markdown_of(text: str) -> str:
    """The docstring text with the rewrites above."""
    text = _ROLE.sub(_role, text)
    text = _math_blocks(text)
    text = _fence_tables(text)
    text = _LITERAL.sub(lambda m: f"{m[1]}:" if m[1] else "", text)
    return _fence_doctests(text)


class RstToMarkdown(griffe.Extension):
    """Rewrites every docstring with :func:`markdown_of` as it is loaded."""

    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = markdown_of(obj.docstring.value)
