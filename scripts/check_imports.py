"""Import rules of the code base, checked from the source with ``ast`` (nothing is imported).

Usage: ``python scripts/check_imports.py [ROOT]`` (``ROOT`` defaults to the repository); exit
status 1 with one ``file:line: message`` per violation, 0 when there is none. Run by ``make test``
and ``make lint`` after ruff.

Rule 1, private names stay home (``bayes_gpdm/``, ``tests/``, ``scripts/``): no ``from M import
_name`` and no ``X._name`` on a name ``X`` bound by an import, for any module ``M`` other than the
file itself, siblings of one package included. Dunder names are not private, nor the public API
of named tuples (``_fields``, ``_replace``, ``_asdict``, ``_make``, ``_field_defaults``).

Rule 2, the pipeline's layers (``bayes_gpdm/`` only): a *unit* is a subpackage or a top-level
module of ``bayes_gpdm``; a unit may import units of its own layer or of lower layers, never of a
higher one, and no two units may import each other, directly or round a longer cycle. Imports
inside functions count (they are dependencies all the same). The layers, lowest first:

====  =============================================  =========================================
 0    errors, config, files, serialize, version       base: no model, no data
 1    motion                                          clips and their file formats
 2    kinematics                                      forward kinematics
 3    features                                        pose features (encode, decode)
 4    contacts                                        contact labels from kinematics
 5    latent                                          the latent map (PCA)
 6    optim                                           generic optimisers (SCG, L-BFGS)
 7    dynamics                                        the GP core: kernels, solver, likelihood
 8    switching                                       switched dynamics, the GP classifier
 9    inference                                       priors, MCMC, LOO
10    predictive                                      posterior predictive draws
11    metrics                                         scores of those draws
12    experiment                                      the experiment, as stages
13    report                                          figures and the page of an experiment
14    bench, study                                    benchmarks; studies over many clips
15    cli, __main__, __init__ (the package facade)    entry points
====  =============================================  =========================================

``optim`` sits below ``dynamics``: the optimisers maximise any log density of a pytree, and the
GPDM objective they are given lives in ``dynamics.model``. ``metrics`` sits above ``predictive`` (it
scores predictive draws) although today it imports neither. A unit missing from the table is
reported, so that a new subpackage gets a layer.
"""

from __future__ import annotations

import ast
import sys
from collections.abc import Iterator
from pathlib import Path

PACKAGE = "bayes_gpdm"
#: Folders of the repository checked by rule 1.
CHECKED = ("bayes_gpdm", "tests", "scripts")
#: Units of each layer, lowest first (rule 2; see the module docstring).
LAYERS = (
    ("errors", "config", "files", "serialize", "version"),
    ("motion",),
    ("kinematics",),
    ("features",),
    ("contacts",),
    ("latent",),
    ("optim",),
    ("dynamics",),
    ("switching",),
    ("inference",),
    ("predictive",),
    ("metrics",),
    ("experiment",),
    ("report",),
    ("bench", "study"),
    ("cli", "__main__", "__init__"),
)
LAYER = {unit: k for k, units in enumerate(LAYERS) for unit in units}
#: Underscore names that are public API (named tuples).
PUBLIC_UNDERSCORE = frozenset({"_fields", "_replace", "_asdict", "_make", "_field_defaults"})


def is_private(name: str) -> bool:
    """``_name`` but not ``__dunder__`` nor a named tuple's public method."""
    return (
        name.startswith("_")
        and not (name.startswith("__") and name.endswith("__"))
        and name not in PUBLIC_UNDERSCORE
    )


def python_files(root: Path, folders=CHECKED) -> Iterator[Path]:
    """The ``.py`` files under ``root/folder`` for each folder that exists, sorted."""
    for folder in folders:
        yield from sorted((root / folder).rglob("*.py"))


def module_parts(root: Path, path: Path) -> tuple[str, ...]:
    """Dotted module name of ``path`` as parts (``("bayes_gpdm", "motion")`` for an __init__)."""
    parts = path.relative_to(root).with_suffix("").parts
    return parts[:-1] if parts[-1] == "__init__" else parts


def resolve(node: ast.ImportFrom, parts: tuple[str, ...], is_package: bool) -> str:
    """Absolute module name of a ``from ... import`` in the module ``parts``."""
    if not node.level:
        return node.module or ""
    package = parts if is_package else parts[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join((*base, node.module) if node.module else base)


def private_uses(tree: ast.AST) -> Iterator[tuple[int, str]]:
    """``(line, message)`` for each private name imported or read from an imported name."""
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            imported |= {a.asname or a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            imported |= {a.asname or a.name for a in node.names}
            where = "." * node.level + (node.module or "")
            for a in node.names:
                if is_private(a.name):
                    yield node.lineno, f"private name {a.name} imported from {where}"
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and is_private(node.attr):
            base = node.value
            while isinstance(base, ast.Attribute):
                base = base.value
            if isinstance(base, ast.Name) and base.id in imported:
                yield node.lineno, f"private name {node.attr} used as {ast.unparse(node)}"


def imported_modules(tree: ast.AST, parts: tuple[str, ...], is_package: bool):
    """``(line, module)`` for every module an import statement names (and each from-name)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            module = resolve(node, parts, is_package)
            for a in node.names:
                yield node.lineno, f"{module}.{a.name}"


def unit_of(module: str, root: Path) -> str | None:
    """The unit of ``bayes_gpdm`` a dotted name falls in; ``None`` outside the package.

    ``bayes_gpdm.x...`` is unit ``x`` when ``x`` is a module or subpackage, else (a name the
    package's ``__init__`` defines) the facade ``__init__``.
    """
    parts = module.split(".")
    if parts[0] != PACKAGE:
        return None
    if len(parts) > 1 and (
        (root / PACKAGE / parts[1]).is_dir() or (root / PACKAGE / f"{parts[1]}.py").is_file()
    ):
        return parts[1]
    return "__init__"


def unit_edges(root: Path) -> dict[tuple[str, str], str]:
    """``{(importer, imported): "file:line" of the first such import}`` between units."""
    edges: dict[tuple[str, str], str] = {}
    for path in python_files(root, (PACKAGE,)):
        parts = module_parts(root, path)
        source = parts[1] if len(parts) > 1 else "__init__"
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        for line, module in imported_modules(tree, parts, path.name == "__init__.py"):
            target = unit_of(module, root)
            if target is not None and target != source:
                edges.setdefault((source, target), f"{path.relative_to(root)}:{line}")
    return edges


def layer_violations(edges: dict[tuple[str, str], str]) -> list[str]:
    """Units missing from :data:`LAYERS` and imports of a higher layer."""
    out = []
    for (source, target), where in sorted(edges.items(), key=lambda e: e[1]):
        missing = [u for u in (source, target) if u not in LAYER]
        if missing:
            out += [f"{where}: unit {u} has no layer in LAYERS" for u in missing]
        elif LAYER[target] > LAYER[source]:
            out.append(
                f"{where}: upward import: {source} (layer {LAYER[source]}) imports "
                f"{target} (layer {LAYER[target]})"
            )
    return out


def cycles(edges: dict[tuple[str, str], str]) -> list[list[str]]:
    """Groups of two or more units that reach each other (strongly connected), sorted."""
    succ: dict[str, set[str]] = {}
    for source, target in edges:
        succ.setdefault(source, set()).add(target)

    def reach(unit: str) -> set[str]:
        seen, todo = set(), [unit]
        while todo:
            for nxt in succ.get(todo.pop(), ()):
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append(nxt)
        return seen

    reached = {u: reach(u) for u in succ}
    groups = {
        tuple(sorted({u} | {v for v in reached[u] if u in reached.get(v, ())}))
        for u in succ
        if u in reached[u]
    }
    return [list(g) for g in sorted(groups)]


def cycle_violations(edges: dict[tuple[str, str], str]) -> list[str]:
    """One line per import cycle, with the imports that close it."""
    out = []
    for group in cycles(edges):
        inside = sorted(w for (s, t), w in edges.items() if s in group and t in group)
        out.append(f"{inside[0]}: import cycle between {', '.join(group)} ({'; '.join(inside)})")
    return out


def violations(root: Path) -> list[str]:
    """Every ``file:line: message`` of both rules under ``root``."""
    out = []
    for path in python_files(root):
        tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
        found = sorted(set(private_uses(tree)))
        out += [f"{path.relative_to(root)}:{line}: {msg}" for line, msg in found]
    edges = unit_edges(root)
    return out + layer_violations(edges) + cycle_violations(edges)


def main(argv: list[str] | None = None) -> int:
    """Print the violations under the given root (default: this repository); 1 if any."""
    argv = sys.argv[1:] if argv is None else argv
    root = Path(argv[0]) if argv else Path(__file__).resolve().parent.parent
    found = violations(root.resolve())
    for line in found:
        print(line)
    if found:
        print(f"check_imports: {len(found)} violation(s)", file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
