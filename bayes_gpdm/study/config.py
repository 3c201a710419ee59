"""A study's TOML configuration: the sources, the grid and the output folder, checked whole.

Example (``studies/bundled_walks.toml`` is the one ``make study`` runs)::

    out = "../reports/study-walks"      # relative paths: from the config file's folder

    [[source]]
    clips = ["walk", "walker/turn_left0"]   # bundled clip names
    # heldout = "walker/0walk_forward"      # default: the clip's bundled partner walk

    [[source]]
    paths = ["takes/*.bvh", "more_takes/"]  # files, globs and folders (every .bvh / .amc)
    units = "cm"
    fps = 30
    heldout = ["takes/held/07_01.bvh"]      # or "none"

    [grid]                                  # every combination is one cell
    seed = [0, 1, 2]
    latent_dim = ["auto"]
    preset = ["quick"]

    [settings]                              # optional: the preset's numbers, overridden
    draws = 40

Every clip a source names is a clip of the study: one cell per clip and grid point, each
training on that clip alone and scored on the source's held-out clips. A ``[[source]]`` table
takes ``clips`` (bundled names) or ``paths`` (files, globs, folders), or both, and the options
of the command line that apply to its files: ``heldout`` (a clip, a list, or ``"none"``),
``labels`` (a frame,state CSV, for a source of one clip), ``asf`` (the skeleton of ``.amc``
files), ``units`` / ``scale`` (BVH), ``fps``, ``amc_rate``, ``amc_missing``,
``drop_first_frame``, ``cyclic``, ``end_effector`` (a table ``{left_foot = "LeftToeBase"}``) and
``rename`` (a table of state renames).

``[grid]`` keys (each a non-empty list): ``seed``, ``latent_dim`` (integers or ``"auto"``),
``preset`` (``"quick"`` or ``"default"``, :data:`PRESETS`), ``models`` (the models each cell
compares; every cell fits unswitched and switched together on one latent map, so that their
difference is paired), ``difference``, ``feature_scaling``, ``independent_states`` and
``point_estimate``. ``[settings]`` keys (scalars, applied to every cell): :data:`SETTING_KEYS`;
``states = "infer"`` or ``"infer:K"`` runs ``report --states`` in every cell (the third model, on
learned states, beside the two; ``sweeps``, ``chains``, ``kappa`` and ``arhmm_restarts`` set its
stage, :data:`STATES_KEYS`). The pooled effects compare the two models every cell has.

:func:`load_config` reads and checks everything before anything runs: an unknown key, a value
of the wrong type, a file or glob that does not exist, an empty grid or no source is a
:class:`~bayes_gpdm.errors.BayesGPDMError` naming the config file and the key or file.
"""

from __future__ import annotations

import glob
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import BayesGPDMError
from ..experiment import MODELS

#: Presets a grid may name: the report's defaults and its ``--quick`` preset.
PRESETS = ("default", "quick")
#: File suffixes a folder source contributes (an ``.amc`` needs the source's ``asf``).
MOTION_SUFFIXES = (".bvh", ".amc")

#: ``[[source]]`` keys and the types their values must have.
SOURCE_KEYS: dict[str, tuple[type, ...]] = {
    "clips": (list, str),
    "paths": (list, str),
    "heldout": (list, str),
    "labels": (str,),
    "asf": (str,),
    "units": (str,),
    "scale": (float, int),
    "fps": (float, int),
    "amc_rate": (float, int),
    "amc_missing": (str,),
    "drop_first_frame": (bool,),
    "cyclic": (bool,),
    "end_effector": (dict,),
    "rename": (dict,),
}
#: ``[grid]`` keys, the type of each entry of their lists, and the default list.
GRID_KEYS: dict[str, tuple[tuple[type, ...], list]] = {
    "seed": ((int,), [0]),
    "latent_dim": ((int, str), ["auto"]),
    "preset": ((str,), ["default"]),
    "models": ((str,), list(MODELS)),
    "difference": ((bool,), [False]),
    "feature_scaling": ((str,), ["feet"]),
    "independent_states": ((bool,), [False]),
    "point_estimate": ((str,), ["map"]),
}
#: ``[settings]`` keys (the report's option names) and their types.
SETTING_KEYS: dict[str, tuple[type, ...]] = {
    "draws": (int,),
    "steps": (int,),
    "max_steps": (int,),
    "check_every": (int,),
    "ensembles": (int,),
    "ess_target": (float, int),
    "max_refits": (int,),
    "sample_classifier": (bool, str),
    "simulation": (str,),
    "inducing": (int, str),
    # report --states in every cell: the third model on learned states (and its options)
    "states": (str,),
    "sweeps": (int,),
    "chains": (int,),
    "kappa": (float, int),
    "arhmm_restarts": (int,),
}
#: ``[settings]`` keys that set the learned states' stage, given only with ``states``.
STATES_KEYS = ("sweeps", "chains", "kappa", "arhmm_restarts")
TOP_KEYS = ("out", "source", "grid", "settings")
UNITS = ("m", "cm", "mm", "inch", "cmu")
FEATURE_SCALINGS = ("none", "std", "feet")
POINT_ESTIMATES = ("map", "ml")


@dataclass(frozen=True)
class Source:
    """One clip of the study with the options its file is read with.

    Attributes:
        clip: a bundled clip name or an absolute file path.
        heldout: the held-out clips (bundled names or absolute paths), possibly none.
        options: the reading options (:data:`SOURCE_KEYS` but ``clips``, ``paths`` and
            ``heldout``), file paths absolute.
        entry: which ``[[source]]`` table named it (1-based, for messages).
    """

    clip: str
    heldout: tuple[str, ...] = ()
    options: dict = field(default_factory=dict)
    entry: int = 1


@dataclass(frozen=True)
class StudyConfig:
    """A checked study configuration (:func:`load_config`).

    Attributes:
        path: the config file.
        out: the output folder (absolute).
        sources: every clip of the study, in the config's order.
        grid: ``{key: values}`` for every key of :data:`GRID_KEYS` (defaults filled in).
        settings: the ``[settings]`` overrides.
    """

    path: Path
    out: Path
    sources: tuple[Source, ...]
    grid: dict
    settings: dict = field(default_factory=dict)


def _fail(path: Path, where: str, message: str) -> BayesGPDMError:
    return BayesGPDMError(f"{path}: {where}: {message}")


def _check_type(path, where, value, types) -> None:
    ok = isinstance(value, types) and not (isinstance(value, bool) and bool not in types)
    if not ok:
        names = " or ".join("a list" if t is list else t.__name__ for t in types)
        raise _fail(path, where, f"expected {names}, got {value!r}")


def _check_keys(path, where, table: dict, allowed) -> None:
    for k in table:
        if k not in allowed:
            raise _fail(path, f"{where}{k}", f"unknown key; expected one of {', '.join(allowed)}")


def _as_list(path, where, value, types) -> list:
    values = value if isinstance(value, list) else [value]
    for i, v in enumerate(values):
        _check_type(path, f"{where}[{i}]" if isinstance(value, list) else where, v, types)
    return values


def _resolve_file(path: Path, where: str, name: str) -> str:
    """An existing file, absolute (relative names from the config file's folder)."""
    p = Path(name).expanduser()
    p = p if p.is_absolute() else path.parent / p
    if not p.is_file():
        what = "is a folder, expected a file" if p.is_dir() else "no such file"
        raise _fail(path, where, f"{name!r}: {what} ({p})")
    return str(p.resolve())


def _expand_path(path: Path, where: str, name: str) -> list[str]:
    """The motion files a ``paths`` entry names: a file, a folder's .bvh / .amc files (sorted),
    or a glob's matches (sorted); absolute.
    """
    p = Path(name).expanduser()
    p = p if p.is_absolute() else path.parent / p
    if p.is_file():
        return [str(p.resolve())]
    if p.is_dir():
        found = sorted(
            f for f in p.iterdir() if f.is_file() and f.suffix.lower() in MOTION_SUFFIXES
        )
        if not found:
            raise _fail(path, where, f"the folder {name!r} ({p}) holds no .bvh or .amc file")
        return [str(f.resolve()) for f in found]
    if set("*?[") & set(name):
        found = sorted(Path(f) for f in glob.glob(str(p), recursive=True) if Path(f).is_file())
        if not found:
            raise _fail(path, where, f"the glob {name!r} matches no file")
        return [str(f.resolve()) for f in found]
    raise _fail(path, where, f"{name!r}: no such file or folder ({p})")


def _clip_or_file(path: Path, where: str, name: str, bundled) -> str:
    return name if name in bundled else _resolve_file(path, where, name)


def _source_options(path: Path, where: str, table: dict) -> dict:
    opts = {k: v for k, v in table.items() if k not in ("clips", "paths", "heldout")}
    for k in ("asf",):
        if k in opts:
            opts[k] = _resolve_file(path, f"{where}.{k}", opts[k])
    if "units" in opts and opts["units"] not in UNITS:
        raise _fail(
            path, f"{where}.units", f"expected one of {', '.join(UNITS)}, got {opts['units']!r}"
        )
    if "units" in opts and "scale" in opts:
        raise _fail(path, where, "give units or scale, not both")
    for k in ("scale", "fps", "amc_rate"):
        if k in opts and not opts[k] > 0:
            raise _fail(path, f"{where}.{k}", f"expected a number > 0, got {opts[k]!r}")
    if opts.get("amc_missing", "error") not in ("error", "zero"):
        raise _fail(
            path, f"{where}.amc_missing", f"expected 'error' or 'zero', got {opts['amc_missing']!r}"
        )
    for k in ("end_effector", "rename"):
        for name, value in opts.get(k, {}).items():
            if not (isinstance(value, str) and value):
                raise _fail(path, f"{where}.{k}.{name}", f"expected a name, got {value!r}")
    return opts


def _sources(path: Path, tables) -> tuple[Source, ...]:
    from ..motion.deepmimic import list_clips

    bundled = set(list_clips())
    if not isinstance(tables, list) or not tables:
        raise _fail(path, "source", "no source: add at least one [[source]] table")
    out: list[Source] = []
    for n, table in enumerate(tables, start=1):
        where = f"source {n}"
        if not isinstance(table, dict):
            raise _fail(path, where, "expected a [[source]] table")
        _check_keys(path, f"{where}: ", table, SOURCE_KEYS)
        for k, v in table.items():
            _check_type(path, f"{where}.{k}", v, SOURCE_KEYS[k])
        clips: list[str] = []
        for i, c in enumerate(_as_list(path, f"{where}.clips", table.get("clips", []), (str,))):
            if c not in bundled:
                raise _fail(
                    path,
                    f"{where}.clips[{i}]",
                    f"{c!r} is not a bundled clip (bayes-gpdm clips lists them; files go in paths)",
                )
            clips.append(c)
        for i, p in enumerate(_as_list(path, f"{where}.paths", table.get("paths", []), (str,))):
            clips.extend(_expand_path(path, f"{where}.paths[{i}]", p))
        if not clips:
            raise _fail(path, where, "names no clip: give clips (bundled names) or paths (files)")
        opts = _source_options(path, where, table)
        if "labels" in opts:
            if len(clips) != 1:
                raise _fail(
                    path,
                    f"{where}.labels",
                    f"one labels CSV for {len(clips)} clips; give a source of one clip for it",
                )
            opts["labels"] = _resolve_file(path, f"{where}.labels", opts["labels"])
        for c in clips:
            if c.lower().endswith(".amc") and "asf" not in opts:
                raise _fail(path, where, f"{c}: an .amc motion needs asf (its skeleton file)")
        held = _heldout(path, f"{where}.heldout", table.get("heldout"), bundled)
        for c in clips:
            h = held if held is not None else _default_heldout(c)
            if c in h:
                raise _fail(path, f"{where}.heldout", f"{c!r} is also a training clip")
            out.append(Source(c, tuple(h), opts, n))
    seen: set[str] = set()
    for s in out:
        if s.clip in seen:
            raise _fail(path, f"source {s.entry}", f"the clip {s.clip!r} is named twice")
        seen.add(s.clip)
    return tuple(out)


def _default_heldout(clip: str) -> list[str]:
    from ..motion.deepmimic import PARTNER_WALK

    h = PARTNER_WALK.get(clip)
    return [h] if h else []


def _heldout(path: Path, where: str, value, bundled) -> list[str] | None:
    if value is None:
        return None
    names = _as_list(path, where, value, (str,))
    if "none" in names:
        if len(names) > 1:
            raise _fail(path, where, "'none' goes alone")
        return []
    return [_clip_or_file(path, where, h, bundled) for h in names]


def _grid(path: Path, table) -> dict:
    if not isinstance(table, dict):
        raise _fail(path, "grid", "expected a [grid] table")
    _check_keys(path, "grid.", table, GRID_KEYS)
    grid = {}
    for k, (types, default) in GRID_KEYS.items():
        v = table.get(k, default)
        if not isinstance(v, list):
            raise _fail(path, f"grid.{k}", f"expected a list, got {v!r}")
        if not v:
            raise _fail(path, f"grid.{k}", "is empty: the grid has no cell")
        for i, x in enumerate(v):
            _check_type(path, f"grid.{k}[{i}]", x, types)
        if len(set(map(repr, v))) != len(v):
            raise _fail(path, f"grid.{k}", f"repeats a value: {v!r}")
        grid[k] = list(v)
    for i, d in enumerate(grid["latent_dim"]):
        if isinstance(d, str) and d != "auto" or isinstance(d, int) and d < 1:
            raise _fail(
                path, f"grid.latent_dim[{i}]", f"expected an integer >= 1 or 'auto', got {d!r}"
            )
    for key, allowed in (
        ("preset", PRESETS),
        ("feature_scaling", FEATURE_SCALINGS),
        ("point_estimate", POINT_ESTIMATES),
    ):
        for i, x in enumerate(grid[key]):
            if x not in allowed:
                raise _fail(
                    path, f"grid.{key}[{i}]", f"expected one of {', '.join(allowed)}, got {x!r}"
                )
    if sorted(grid["models"]) != sorted(MODELS):
        raise _fail(
            path,
            "grid.models",
            f"expected {list(MODELS)}: every cell fits both models together on one latent map "
            f"(their difference is paired), got {grid['models']!r}",
        )
    return grid


def _settings(path: Path, table) -> dict:
    if not isinstance(table, dict):
        raise _fail(path, "settings", "expected a [settings] table")
    _check_keys(path, "settings.", table, SETTING_KEYS)
    for k, v in table.items():
        _check_type(path, f"settings.{k}", v, SETTING_KEYS[k])
    for k in ("draws", "steps", "max_steps", "check_every", "ensembles"):
        if k in table and table[k] < 1:
            raise _fail(path, f"settings.{k}", f"expected an integer >= 1, got {table[k]!r}")
    if table.get("steps", 2) < 2:
        raise _fail(path, "settings.steps", "a rollout needs at least 2 steps")
    for k in STATES_KEYS:
        if k in table and "states" not in table:
            raise _fail(path, f"settings.{k}", "sets the learned states: give settings.states too")
    for k, low in (("sweeps", 1), ("chains", 1), ("kappa", 0), ("arhmm_restarts", 0)):
        if k in table and table[k] < low:
            raise _fail(path, f"settings.{k}", f"expected a number >= {low}, got {table[k]!r}")
    if "states" in table:
        from ..experiment.states import parse_states_option

        try:
            parse_states_option(table["states"])
        except BayesGPDMError as e:
            raise _fail(path, "settings.states", str(e)) from None
    return dict(table)


def load_config(path: str | Path, out: str | Path | None = None) -> StudyConfig:
    """Read and check the study configuration ``path`` (see the module docstring); ``out``
    overrides its output folder.

    Raises:
        BayesGPDMError: the file is missing or not TOML, or any key or value is wrong (the
            message names the file and the key), or a named file does not exist.
    """
    from ..files import read_input_text

    path = Path(path)
    text = read_input_text(path, "study config")
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise BayesGPDMError(f"{path}: not a valid TOML file: {e}") from None
    _check_keys(path, "", doc, TOP_KEYS)
    if out is None:
        if "out" not in doc:
            raise _fail(path, "out", "missing: name the output folder (or give --out)")
        _check_type(path, "out", doc["out"], (str,))
        out_path = Path(doc["out"]).expanduser()
        out_path = out_path if out_path.is_absolute() else path.parent / out_path
    else:
        out_path = Path(out)
    sources = _sources(path, doc.get("source"))
    grid = _grid(path, doc.get("grid", {}))
    settings = _settings(path, doc.get("settings", {}))
    from .cells import grid_points

    for point in grid_points(grid):  # the settings' own checks, before any work
        try:
            settings_for(settings, point)
        except BayesGPDMError as e:
            raise _fail(path, "settings", str(e)) from None
    return StudyConfig(path.resolve(), out_path.resolve(), sources, grid, settings)


def settings_for(
    config_settings: dict, grid_point: dict, cyclic: bool | None = None, rename=None
) -> Any:
    """The :class:`~bayes_gpdm.experiment.sample.PosteriorSettings` of one cell: its preset's,
    the grid point's fit options, the ``[settings]`` overrides and the source's ``cyclic`` and
    ``rename`` (as ``report`` builds them from its options).
    """
    from dataclasses import replace

    from ..experiment.fit import CompareSettings
    from ..experiment.sample import QUICK, PosteriorSettings
    from ..experiment.states import StatesSettings, parse_states_option

    s = config_settings
    states = None
    if "states" in s:
        default = StatesSettings()
        states = StatesSettings(
            parse_states_option(s["states"]),
            s.get("sweeps", default.num_sweeps),
            s.get("chains", default.num_chains),
            float(s.get("kappa", default.kappa)),
            arhmm_restarts=s.get("arhmm_restarts", default.arhmm_restarts),
        )
    base = QUICK if grid_point["preset"] == "quick" else PosteriorSettings()
    steps = s.get("steps", base.num_steps)
    fit = CompareSettings(
        latent_dim=grid_point["latent_dim"],
        num_steps=steps,
        share_hyperparameters=not grid_point["independent_states"],
        difference=grid_point["difference"],
        feature_scaling=grid_point["feature_scaling"],
        point_estimate=grid_point["point_estimate"],
        cyclic=cyclic,
        rename=dict(rename or {}),
    )
    return replace(
        base,
        fit=fit,
        num_draws=s.get("draws", base.num_draws),
        num_steps=steps,
        max_steps=s.get("max_steps", base.max_steps),
        check_every=s.get("check_every", base.check_every),
        num_ensembles=s.get("ensembles", base.num_ensembles),
        ess_target=float(s.get("ess_target", base.ess_target)),
        max_refits=s.get("max_refits", base.max_refits),
        sample_classifier=s.get("sample_classifier", base.sample_classifier),
        simulation=s.get("simulation", base.simulation),
        inducing=s.get("inducing", base.inducing),
        states=states,
    )


__all__ = [
    "GRID_KEYS",
    "PRESETS",
    "SETTING_KEYS",
    "SOURCE_KEYS",
    "STATES_KEYS",
    "Source",
    "StudyConfig",
    "load_config",
    "settings_for",
]
