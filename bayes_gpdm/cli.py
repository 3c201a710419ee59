"""The ``bayes-gpdm`` command line.

Subcommands: ``inspect`` (a motion's frames, skeleton, contacts and foot heights), ``clips``
(the bundled clips with their frames, rate and whether they loop), ``compare`` (fit unswitched
and switched GP dynamics, roll both out, print every metric), ``report`` (the Bayesian
experiment and its HTML page), ``study`` (the experiment over many clips and settings on Dask,
pooled; :mod:`bayes_gpdm.study`) and ``bench``; ``--version`` prints the package version.
``compare`` and ``report`` train on one or more sources (bundled clip names, files, file globs;
:func:`expand_sources`) and score one or more ``--heldout`` clips. Bad
input ends with a one-line ``error: ...`` on stderr and exit status 2. Every option is checked
before any file is read or any model fitted: numbers by their argparse types, the rest by
:func:`check_options`.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from dataclasses import replace
from pathlib import Path

from .errors import BayesGPDMError
from .version import __version__


def _pairs(pairs, option: str, form: str) -> dict[str, str]:
    """``["A=B", ...]`` of a repeatable ``option`` as ``{"A": "B"}``; both sides non-empty."""
    out = {}
    for p in pairs or []:
        k, eq, v = (s.strip() for s in p.partition("="))
        if not (eq and k and v):
            raise BayesGPDMError(f"{option} expects {form}, got {p!r}")
        if k in out:
            raise BayesGPDMError(f"{option} names {k!r} twice")
        out[k] = v
    return out


def _end_effector_map(pairs) -> dict[str, str]:
    return _pairs(pairs, "--end-effector", "NAME=JOINT")


def _rename_map(pairs) -> dict[str, str]:
    return _pairs(pairs, "--rename", "OLD=NEW")


def _states_option(text: str) -> int:
    """``--states infer`` (``0``: as many states as the switched model keeps) or ``infer:K``
    (:func:`~bayes_gpdm.experiment.states.parse_states_option`).
    """
    from .experiment.states import parse_states_option

    try:
        return parse_states_option(text)
    except BayesGPDMError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def _add_state_sampler_args(p: argparse.ArgumentParser, *, seed: bool = True) -> None:
    """The learned-state sampler's options (``states``, ``compare`` and ``report --states``;
    ``report`` has its own ``--seed``).
    """
    p.add_argument(
        "--sweeps",
        type=_positive_int,
        default=400,
        help="learned states: kept sweeps per chain (default 400)",
    )
    p.add_argument(
        "--chains", type=_positive_int, default=4, help="learned states: chains (default 4)"
    )
    p.add_argument(
        "--kappa",
        type=_non_negative_float,
        default=10.0,
        help="learned states: extra prior weight on staying in a state (sticky Dirichlet; "
        "default 10)",
    )
    if seed:
        p.add_argument("--seed", type=_seed, default=0, help="learned states: seed (default 0)")


def _add_arhmm_args(p: argparse.ArgumentParser) -> None:
    """The AR-HMM baseline's options (``states`` and ``report --states``)."""
    p.add_argument(
        "--arhmm-restarts",
        type=_non_negative_int,
        default=8,
        metavar="N",
        help="EM restarts of the autoregressive-HMM baseline on the same latents (default 8; "
        "0: no baseline)",
    )
    p.add_argument(
        "--arhmm-covariance",
        choices=("full", "diagonal"),
        default="full",
        help="the baseline's noise covariance per state (default full; diagonal: one variance "
        "per latent coordinate)",
    )


def _add_states_option(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument(
        "--states",
        type=_states_option,
        metavar="infer[:K]",
        help=f"also learn K states without labels (MCMC, as the states command) and {what} "
        "(K default: the contact states the switched model keeps)",
    )


def _add_source_args(p: argparse.ArgumentParser, several: bool = False) -> None:
    if several:
        p.add_argument(
            "--config",
            dest="config_file",
            metavar="FILE.toml",
            help="options from a TOML file, one key per option (draws = 40, heldout = [...], "
            "[rename] none = 'flight', source = [...]); options given here override it",
        )
        p.add_argument(
            "source",
            nargs="*",
            help="training clips: bundled clip names (e.g. walk walker/turn_left0), .bvh files, "
            ".amc files with --asf, or file globs (quoted, e.g. 'walks/*.bvh'); one latent map "
            "for all, one segment per clip",
        )
    else:
        p.add_argument(
            "source", help="bundled clip name (e.g. walk), a .bvh file, or an .amc with --asf"
        )
    p.add_argument("--asf", help="ASF skeleton for an AMC motion")
    p.add_argument("--units", choices=["m", "cm", "mm", "inch", "cmu"], help="BVH length unit")
    p.add_argument(
        "--scale", type=_positive_float, help="BVH length factor to metres (instead of --units)"
    )
    first = p.add_mutually_exclusive_group()
    first.add_argument(
        "--drop-first-frame",
        action="store_const",
        const=True,
        default=None,
        help="drop the first frame (default: dropped when it is a T-pose, with a warning)",
    )
    first.add_argument(
        "--keep-first-frame",
        dest="drop_first_frame",
        action="store_const",
        const=False,
        help="keep the first frame even when it looks like a T-pose",
    )
    p.add_argument("--amc-rate", type=_positive_float, help="AMC frame rate (default 120)")
    p.add_argument(
        "--amc-missing",
        choices=["error", "zero"],
        help="an AMC frame without a line for a bone: error (default) or zero (warns)",
    )
    p.add_argument("--fps", type=_positive_float, help="resample to this frame rate")
    p.add_argument(
        "--end-effector",
        action="append",
        metavar="NAME=JOINT",
        help="name an end effector's joint, e.g. left_foot=LeftAnkle (repeatable)",
    )
    if several:
        p.add_argument(
            "--labels",
            action="append",
            metavar="CSV",
            help="state labels from a frame,state CSV instead of contacts; with several sources "
            "one --labels per source, in the sources' order",
        )
        p.add_argument(
            "--cyclic",
            action=argparse.BooleanOptionalAction,
            default=None,
            help="close every training clip into a cycle (its last frame leads into its first) "
            "or not; default: each clip's own (bundled clips know theirs, files are not cyclic), "
            "a clip whose closing step is a jump left open with a warning",
        )
        p.add_argument(
            "--heldout",
            nargs="+",
            action="extend",
            metavar="CLIP",
            help="held-out clips or files (globs too) for held-out scores, repeatable; 'none' "
            "to skip (default: for a bundled walk another bundled walk not trained on)",
        )
    else:
        p.add_argument("--labels", help="state labels from a frame,state CSV instead of contacts")


def _latent_dim(text: str):
    if text == "auto":
        return text
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'auto', got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a number >= 1 or 'auto', got {value}")
    return value


def _int_at_least(minimum: int, maximum: int | None = None):
    """An argparse type: a whole number ``>= minimum`` (and ``<= maximum`` if given)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if value < minimum or (maximum is not None and value > maximum):
            bound = f">= {minimum}" if maximum is None else f"from {minimum} to {maximum}"
            raise argparse.ArgumentTypeError(f"expected a number {bound}, got {value}")
        return value

    return parse


_non_negative_int = _int_at_least(0)
#: A seed feeds numpy's SeedSequence (>= 0) and a JAX key (a signed 64-bit number).
_seed = _int_at_least(0, 2**63 - 1)
_positive_int = _int_at_least(1)
#: A rollout needs two steps: speeds and contacts are differences of frames.
_rollout_steps = _int_at_least(2)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text}")
    return value


def _non_negative_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value >= 0):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text}")
    return value


_GLOB_CHARS = frozenset("*?[")


def expand_sources(patterns, option: str = "source") -> list[str]:
    """Sources as given, each file glob (a pattern with ``*``, ``?`` or ``[`` that is neither a
    bundled clip nor an existing file) replaced by the files it matches, sorted; a source named
    twice is an error.

    Raises:
        BayesGPDMError: a glob matches nothing (naming it), or a source is repeated.
    """
    import glob

    from .motion.deepmimic import list_clips

    bundled = set(list_clips())
    out: list[str] = []
    for p in patterns:
        if p in bundled or Path(p).exists() or not (_GLOB_CHARS & set(p)):
            found = [p]
        else:
            found = sorted(glob.glob(p))
            if not found:
                raise BayesGPDMError(f"{option} {p!r}: the glob matches no file")
        for f in found:
            if f in out:
                raise BayesGPDMError(f"{option} {f!r} is given twice")
            out.append(f)
    return out


def default_heldout(sources: list[str]) -> list[str]:
    """The held-out clips used when ``--heldout`` is not given: for the first training source
    that is a bundled walk, its partner walk
    (:data:`~bayes_gpdm.motion.deepmimic.PARTNER_WALK`), when it is not a training clip too; else
    none.
    """
    from .motion.deepmimic import PARTNER_WALK

    for src in sources:
        h = PARTNER_WALK.get(src)
        if h is not None and h not in sources:
            return [h]
    return []


def heldout_sources(args) -> list[str]:
    """The held-out clips of ``compare`` / ``report`` as resolved: ``--heldout`` expanded (none
    for ``none``) or :func:`default_heldout` of the training sources.

    Raises:
        BayesGPDMError: a held-out clip is also a training clip, or ``none`` beside clips.
    """
    sources = getattr(args, "sources", None) or _source_list(args)
    given = args.heldout
    if given is None:
        return default_heldout(sources)
    if "none" in given:
        if len(given) > 1:
            raise BayesGPDMError("--heldout none goes alone (no held-out clip)")
        return []
    held = expand_sources(given, "--heldout")
    both = [h for h in held if h in sources]
    if both:
        raise BayesGPDMError(
            f"--heldout {both[0]!r} is also a training clip; a held-out clip must not be trained on"
        )
    return held


def _source_list(args) -> list[str]:
    return list(args.source) if isinstance(args.source, list | tuple) else [args.source]


def check_options(args) -> None:
    """Every option that argparse's types cannot check alone, before any file is read.

    Sets ``args.sources`` (the sources with their globs expanded, :func:`expand_sources`) and,
    for ``compare`` / ``report``, ``args.heldout_sources`` (:func:`heldout_sources`).

    Raises:
        BayesGPDMError: naming the option, what it got and what it expects.
    """
    from .motion.skeleton import EFFECTOR_ORDER

    several = isinstance(args.source, list | tuple)
    if several and not args.source:
        raise BayesGPDMError(
            "no training clip: give one or more sources (bundled clip names, files, globs), "
            "or source = [...] in --config"
        )
    args.sources = expand_sources(_source_list(args)) if several else [args.source]
    if several:
        args.heldout_sources = heldout_sources(args)
        labels = args.labels or []
        if labels and len(labels) != len(args.sources):
            raise BayesGPDMError(
                f"--labels: {len(labels)} CSV file(s) for {len(args.sources)} training clips "
                f"({', '.join(args.sources)}); give one --labels per source, in the sources' "
                "order, or none for automatic contact labels"
            )
    for src in args.sources + list(getattr(args, "heldout_sources", [])):
        _check_source_options(args, src)
    for name in _end_effector_map(args.end_effector):
        if name not in EFFECTOR_ORDER:
            raise BayesGPDMError(
                f"--end-effector {name}=...: unknown end effector {name!r}; expected one of "
                f"{', '.join(EFFECTOR_ORDER)}"
            )
    if args.units is not None and args.scale is not None:
        raise BayesGPDMError("give --units or --scale, not both")
    for option, value in (("--amc-rate", args.amc_rate), ("--amc-missing", args.amc_missing)):
        if value is not None and args.asf is None:
            raise BayesGPDMError(f"{option} applies to an .amc motion (with --asf) only")
    _rename_map(getattr(args, "rename", None))
    plot = getattr(args, "plot", None)
    if plot:
        _check_plot_path(Path(plot))


def _check_source_options(args, source: str) -> None:
    """The file options that apply to ``source`` (``--units`` to BVH, ``--asf`` to AMC)."""
    suffix = Path(source).suffix.lower()
    if (args.units is not None or args.scale is not None) and suffix != ".bvh":
        raise BayesGPDMError(f"--units and --scale apply to a .bvh file only, not to {source!r}")
    if args.asf is not None and suffix != ".amc":
        raise BayesGPDMError(f"--asf goes with an .amc motion, not with {source!r}")


def _check_plot_path(path: Path) -> None:
    """``--plot``: a file name with an image suffix matplotlib writes, in an existing folder."""
    from matplotlib.figure import Figure

    kinds = Figure().canvas.get_supported_filetypes()
    if path.suffix.lower().lstrip(".") not in kinds:
        raise BayesGPDMError(
            f"--plot {path}: expected an image file name ending in one of "
            f"{', '.join('.' + k for k in sorted(kinds))}"
        )
    parent = path.parent
    if not parent.is_dir():
        raise BayesGPDMError(f"--plot {path}: the folder {parent} does not exist")
    if path.is_dir():
        raise BayesGPDMError(f"--plot {path}: is a folder, expected an image file name")


def model_settings(args, **command):
    """The :class:`~bayes_gpdm.experiment.fit.CompareSettings` of the model options
    (:func:`_add_model_args`, ``--cyclic``, ``--rename``); ``command``: the command's own fields
    (``num_steps``, ``method``).
    """
    from .experiment.fit import CompareSettings

    return CompareSettings(
        latent_dim=args.latent_dim,
        difference=args.difference,
        share_hyperparameters=not args.independent_states,
        despike=not args.no_despike,
        feature_scaling=args.feature_scaling,
        point_estimate=args.point_estimate,
        cyclic=args.cyclic,
        rename=_rename_map(getattr(args, "rename", None)),
        **command,
    )


def _add_model_args(p: argparse.ArgumentParser) -> None:
    """The target form, the latent map's options and whether the states share θ."""
    p.add_argument("--difference", action="store_true", help="GPs predict z_{t+1} - z_t")
    _add_fit_args(p)
    p.add_argument(
        "--independent-states",
        action="store_true",
        help="one θ per state (default: shared by the states)",
    )


def _add_fit_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--latent-dim",
        type=_latent_dim,
        default="auto",
        metavar="N|auto",
        help="PCA components, or 'auto' (default): the smallest number whose reconstruction "
        "skates at most 0.1 more than the clip, with 90%% of the energy",
    )
    p.add_argument(
        "--feature-scaling",
        choices=["none", "std", "feet"],
        default="feet",
        help="column scales before PCA: none, std (z-scores) or feet (default: each column "
        "weighted by how far it moves the feet)",
    )
    p.add_argument(
        "--no-despike",
        action="store_true",
        help="keep isolated one-frame glitches of the root's rates (default: replace them by "
        "their local median, see bayes_gpdm.features.clean)",
    )
    p.add_argument(
        "--point-estimate",
        choices=["map", "ml"],
        default="map",
        help="how the point fit estimates θ: map (default; the posterior mode under the "
        "samplers' priors, whose small linear variance keeps the dynamics bounded) or ml "
        "(maximum likelihood, the paper's)",
    )


def load_motion_of(args, source: str):
    """The motion ``source`` read with the common source options (resampled with ``--fps``)."""
    from .motion.io import load_motion
    from .motion.resample import resample

    m = load_motion(
        source,
        asf=args.asf,
        end_effectors=_end_effector_map(args.end_effector),
        bvh_units=args.units,
        bvh_scale=args.scale,
        drop_first_frame=args.drop_first_frame,
        amc_frame_rate=120.0 if args.amc_rate is None else args.amc_rate,
        amc_missing_bones=args.amc_missing or "error",
    )
    if args.fps is not None:
        m = resample(m, args.fps)
    return m


def load_source(args):
    """The motion and its labels named by the common source arguments (one source)."""
    from .contacts import label_contacts, read_labels_csv

    m = load_motion_of(args, args.source)
    auto = label_contacts(m)
    labels = read_labels_csv(args.labels, m.num_frames) if args.labels else auto
    return m.with_contacts(labels), auto


def load_sources(args) -> list:
    """``[(motion with its labels, automatic labels)]`` of every training source (``--labels``:
    one CSV per source, in order), ``--rename`` applied to the labels.
    """
    from .contacts import label_contacts, read_labels_csv, rename_states

    sources = getattr(args, "sources", None) or _source_list(args)
    csvs = list(args.labels or [None] * len(sources))
    out = []
    for src, csv in zip(sources, csvs, strict=True):
        m = load_motion_of(args, src)
        auto = label_contacts(m)
        labels = read_labels_csv(csv, m.num_frames) if csv else auto
        if getattr(args, "rename", None):
            labels = rename_states(labels, _rename_map(args.rename))
        out.append((m.with_contacts(labels), auto))
    return out


def load_heldout(args) -> list:
    """The held-out motions (:func:`heldout_sources`), read like the training sources."""
    names = getattr(args, "heldout_sources", None)
    if names is None:
        names = heldout_sources(args)
    return [load_motion_of(args, h) for h in names]


def inspect_summary(motion, contacts) -> dict:
    """The facts ``inspect`` prints, as a JSON-ready dict."""
    from .contacts import contact_signals, stance_fraction, state_summary

    sk = motion.skeleton
    labels = motion.contacts
    y, _ = contact_signals(motion, contacts.end_effectors)
    sf = stance_fraction(contacts)
    return {
        "name": motion.name,
        "frames": motion.num_frames,
        "frame_rate": motion.frame_rate,
        "duration_s": motion.duration,
        "skeleton": sk.name,
        "joints": [
            {"name": n, "parent": (sk.names[p] if p >= 0 else None), "kind": k}
            for n, p, k in zip(sk.names, sk.parents, sk.kinds, strict=True)
        ],
        "end_effectors": {e.name: sk.names[e.joint] for e in sk.end_effectors},
        "length_unit": None if motion.length_unit is None else motion.length_unit._asdict(),
        "first_frame": motion.first_frame or "kept",
        "stance_fraction": {n: sf[n] for n in contacts.end_effectors},
        "side_stance_fraction": {s: sf[s] for s in ("left", "right") if s in sf},
        "states": state_summary(labels, motion.frame_time, cyclic=motion.loop),
        "state_sequence": "".join(
            labels.alphabet[s][0].upper()
            if len(set(a[0] for a in labels.alphabet)) == len(labels.alphabet)
            else str(s)
            for s in labels.states
        ),
        "foot_height_m": {
            n: {"min": float(y[:, k].min()), "max": float(y[:, k].max())}
            for k, n in enumerate(contacts.end_effectors)
        },
    }


def _print_inspect(s: dict) -> None:
    print(
        f"{s['name']}: {s['frames']} frames at {s['frame_rate']:.2f} Hz "
        f"({s['duration_s']:.3f} s), skeleton {s['skeleton']}"
    )
    print(f"joints ({len(s['joints'])}):")
    for j in s["joints"]:
        print(f"  {j['name']:<24} {j['kind']:<10} parent {j['parent']}")
    print("end effectors: " + ", ".join(f"{k} ({v})" for k, v in s["end_effectors"].items()))
    u = s["length_unit"]
    if u is not None:
        how = "guessed from the rest skeleton's size" if u["guessed"] else "given"
        print(
            f"length unit: {u['unit']} ({u['metres_per_unit']:.4g} m per unit, {how}; "
            f"rest skeleton {u['rest_size_m']:.2f} m)"
        )
    print(f"first frame: {s['first_frame']}")
    print("stance fraction:")
    for k, v in {**s["stance_fraction"], **s["side_stance_fraction"]}.items():
        print(f"  {k:<12} {v:6.1%}")
    print("states:")
    for k, v in s["states"].items():
        print(
            f"  {k:<10} {v['frames']:5d} frames {v['fraction']:6.1%}  {v['runs']:3d} runs, "
            f"mean {v['mean_duration_s']:.3f} s"
        )
    print(f"  sequence: {s['state_sequence']}")
    print("foot height (world y, m):")
    for k, v in s["foot_height_m"].items():
        print(f"  {k:<12} {v['min']:+.3f} .. {v['max']:+.3f}")


def cmd_inspect(args) -> int:
    motion, auto = load_source(args)
    s = inspect_summary(motion, auto)
    if args.json:
        print(json.dumps(s, indent=2))
    else:
        _print_inspect(s)
    return 0


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    if isinstance(v, dict):
        return ", ".join(f"{k} {_fmt(x)}" for k, x in v.items())
    return str(v)


def _print_compare(r: dict) -> None:
    print(
        f"{r['clip']}: {r['frames']} frames at {r['frame_rate']:.2f} Hz, states "
        f"{', '.join(r['states'])}; latent_dim {r['latent']['latent_dim']}"
        f"{' (auto)' if r['latent'].get('auto') else ''} captures "
        f"{r['latent']['energy']:.1%} of the energy (feature scaling "
        f"{r['latent'].get('feature_scaling')}); cyclic {r['cyclic']}"
    )
    if len(r.get("clips", [])) > 1:
        print(
            "  training clips: "
            + ", ".join(
                f"{c['name']} ({c['frames']}{', cyclic' if c['cyclic'] else ''})"
                for c in r["clips"]
            )
            + "; references pooled over the clips, rollouts from the first clip's first frame"
        )
    if r["latent"].get("auto") and not r["latent"]["auto"]["met"]:
        print(f"  no latent dimension met the rule ({r['latent']['auto']['rule']})")
    if r.get("despiked"):
        print(f"  despiked frames: {r['despiked']}")
    rows = [
        ("log-likelihood (train)", lambda d: d.get("log_likelihood")),
        ("foot-skating ratio", lambda d: d["foot_skating_ratio"]),
        ("foot-skating by side", lambda d: d["foot_skating_ratio_by_side"]),
        ("mean contact speed (m/s)", lambda d: d["mean_contact_speed_m_s"]),
        ("cycle persistence", lambda d: d["cycle_persistence"]),
        ("distance to training curve", lambda d: d["distance_to_training_curve"]["mean"]),
        ("contact-state fraction", lambda d: d["contact_state_fraction"]),
        (
            "mean contact-state duration (s)",
            lambda d: {k: v["mean"] for k, v in d["contact_durations_s"].items()},
        ),
        (
            "held-out one-step log density / transition (nats)",
            lambda d: d.get("heldout", {}).get("one_step_log_density_per_transition"),
        ),
        (
            "  per held-out clip",
            lambda d: (
                {
                    k: v["one_step_log_density_per_transition"]
                    for k, v in d.get("heldout", {}).get("per_clip", {}).items()
                }
                or None
            ),
        ),
        (
            "classifier accuracy (train / held-out)",
            lambda d: (
                f"{d['classifier_train_accuracy']:.3f} / "
                f"{_fmt(d.get('classifier_heldout_accuracy'))}"
                if "classifier_train_accuracy" in d
                else None
            ),
        ),
    ]
    notes = {
        "training": " (the clip itself)",
        "reconstruction": " (the clip through f and f⁻¹, no dynamics)",
    }
    keys = ["training", "reconstruction", "unswitched", "switched"]
    if "learned" in r:
        ls = r["learned"]["learned_states"]
        a = ls["agreement"]
        notes["learned"] = (
            f" (the switched model on learned states: K = {ls['num_states']}, the posterior "
            f"mode's labels of {ls['chains']} chains x {ls['draws_per_chain']} sweeps; "
            f"agreement with the contact labels: matched accuracy {a['accuracy']['mean']:.2f} "
            f"[{a['accuracy']['q05']:.2f}, {a['accuracy']['q95']:.2f}], ARI "
            f"{a['ari']['mean']:.2f} [{a['ari']['q05']:.2f}, {a['ari']['q95']:.2f}])"
        )
        keys.append("learned")
        rows = [
            *rows,
            (
                "held-out, learned states' posterior (labels, θ, P)",
                lambda d: (d.get("learned_states", {}).get("heldout") or {}).get(
                    "one_step_log_density_per_transition"
                ),
            ),
        ]
    for key in keys:
        print(f"\n[{key}]{notes.get(key, '')}")
        for label, get in rows:
            try:
                v = get(r[key])
            except KeyError:
                continue
            if v is not None:
                print(f"  {label:<50} {_fmt(v)}")
    if r["switched"].get("dropped_states"):
        print(f"\nstates too rare for their own GP: {', '.join(r['switched']['dropped_states'])}")


def learned_states_row(args, fm, heldout) -> dict:
    """``compare --states``: the learned states and the switched model fitted on their
    posterior mode (:func:`~bayes_gpdm.experiment.states.learn_states`, the report's stage),
    measured as ``compare`` measures the others; ``learned_states`` holds the states' posterior
    (agreement with the contact labels, mixing, and the held-out density averaged over labels,
    θ and ``P``).
    """
    from .experiment.states import StatesSettings, learn_states

    # no AR-HMM here: compare's table has no row for it (the states command fits it)
    settings = StatesSettings(args.states, args.sweeps, args.chains, args.kappa, arhmm_restarts=0)
    ls = learn_states(fm, settings, seed=args.seed, heldout=heldout or None)
    return ls.metrics | {"learned_states": ls.inferred.summary()}


def cmd_compare(args) -> int:
    from .contacts import label_contacts
    from .experiment import MODELS
    from .experiment.fit import compare_fitted, fit_models, generate, renamed

    loaded = load_sources(args)
    motions = [m for m, _ in loaded]
    labels = [m.contacts for m in motions]
    settings = model_settings(args, num_steps=args.steps, method=args.method)
    heldout = load_heldout(args)
    heldout_labels = [renamed(label_contacts(h), settings.rename) for h in heldout]
    fm = fit_models(motions, labels, settings)
    r = compare_fitted(fm, heldout or None, heldout_labels or None)
    if args.states is not None:
        r["learned"] = learned_states_row(args, fm, heldout)
    if args.plot:
        from .report.latent_plot import plot_latent_states

        plot_latent_states(
            fm.latents,
            fm.labels.states,
            fm.labels.alphabet,
            args.plot,
            rollouts={m: generate(fm, m).latents for m in MODELS},
            title=f"{fm.motion.name}: latent trajectory by contact state",
        )
        r["plot"] = str(args.plot)
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        _print_compare(r)
    return 0


#: Options of ``report`` not echoed into ``summary.json`` (how the run is shown, not what it is).
NOT_ECHOED = ("no_progress",)


#: Attributes :func:`check_options` adds to the parsed arguments (echoed under their options).
RESOLVED = ("sources", "heldout_sources")


def default_out(names) -> str:
    """``report``'s default output folder: ``reports/<training set>`` (one clip: its name, e.g.
    ``reports/walk``; several: the first's with how many more, ``reports/walk_and_4_more``).
    """
    from .report.build import training_slug

    return f"reports/{training_slug(names)}"


def report_inputs(args, clip_names=None) -> dict:
    """Every option of ``report`` as used, for ``summary.json`` (``report.inputs``).

    Resolved where the command resolves them: ``source`` the training clips (globs expanded),
    ``heldout`` the held-out clips (``[]`` for none, the default for the clips when not given),
    the AMC rate and missing-bone rule their defaults, ``labels`` the CSV per source (or
    automatic contacts), ``cyclic`` each clip's own when not given, the output folder its
    default (from ``clip_names``, the loaded clips' names, else the sources); the settings that
    reach the model are in ``settings`` (:class:`PosteriorSettings`) instead.
    """
    sources = getattr(args, "sources", None) or expand_sources(_source_list(args))
    heldout = getattr(args, "heldout_sources", None)
    if heldout is None:
        heldout = heldout_sources(args)
    skip = ("command", "func", *NOT_ECHOED, *RESOLVED)
    out = {k: v for k, v in vars(args).items() if k not in skip}
    out.update(
        source=list(sources),
        amc_rate=120.0 if args.amc_rate is None else args.amc_rate,
        amc_missing=args.amc_missing or "error",
        end_effector=_end_effector_map(args.end_effector),
        rename=_rename_map(args.rename),
        labels=list(args.labels) if args.labels else "contacts (automatic)",
        cyclic="each clip's own" if args.cyclic is None else args.cyclic,
        heldout=list(heldout),
        out=args.out or default_out(clip_names or sources),
    )
    return out


def clips_table() -> list[dict]:
    """Each bundled clip's name, frames, frame rate (frames/s), duration (s) and ``cyclic``."""
    from .motion.deepmimic import list_clips, load_clip

    rows = []
    for name in list_clips():
        m = load_clip(name)
        rows.append(
            {
                "name": name,
                "frames": m.num_frames,
                "frame_rate": round(float(m.frame_rate), 6),
                "duration_s": round(m.num_frames / float(m.frame_rate), 6),
                "cyclic": bool(m.loop),
            }
        )
    return rows


def cmd_clips(args) -> int:
    rows = clips_table()
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    width = max(len(r["name"]) for r in rows)
    print(f"{'clip':<{width}}  frames  rate (1/s)  duration (s)  cyclic")
    for r in rows:
        print(
            f"{r['name']:<{width}}  {r['frames']:>6}  {r['frame_rate']:>10.1f}  "
            f"{r['duration_s']:>12.2f}  {'yes' if r['cyclic'] else 'no'}"
        )
    return 0


def cmd_report(args) -> int:
    from .experiment import models_of
    from .experiment.sample import QUICK, PosteriorSettings
    from .experiment.states import StatesSettings
    from .experiment.summary import model_section
    from .report.build import build_report

    motions = [m for m, _ in load_sources(args)]
    labels = [m.contacts for m in motions]
    base = QUICK if args.quick else PosteriorSettings()
    fit = model_settings(args, num_steps=base.num_steps if args.steps is None else args.steps)
    settings = replace(
        base,
        fit=fit,
        num_draws=base.num_draws if args.draws is None else args.draws,
        num_steps=base.num_steps if args.steps is None else args.steps,
        max_refits=base.max_refits if args.max_refits is None else args.max_refits,
        simulation=args.simulation,
        inducing=base.inducing if args.inducing is None else args.inducing,
        states=None
        if args.states is None
        else StatesSettings(
            args.states,
            args.sweeps,
            args.chains,
            args.kappa,
            arhmm_restarts=args.arhmm_restarts,
            arhmm_covariance=args.arhmm_covariance,
        ),
    )
    heldout = load_heldout(args)
    names = [m.name for m in motions]
    out = args.out or default_out(names)
    index = build_report(
        motions if len(motions) > 1 else motions[0],
        labels if len(labels) > 1 else labels[0],
        out,
        seed=args.seed,
        settings=settings,
        heldout=heldout or None,
        preset="quick" if args.quick else "default",
        progress=not args.no_progress,
        inputs=report_inputs(args, names),
        force=args.force,
    )
    summary = json.loads((index.parent / "summary.json").read_text())
    level = settings.verdict_level
    sk = {
        m: model_section(summary, m, "metrics", level, "foot_skating_ratio")["median"]
        for m in models_of(summary)
    }
    held = summary.get("heldout_clips") or []
    print(
        f"trained on {len(motions)} clip(s): {', '.join(names)}; held out: "
        f"{', '.join(held) if held else 'none'}"
    )
    print(
        f"report written to {index} ({summary['overview']['frames']} frames, "
        f"{settings.num_draws} draws x {settings.num_steps} steps; foot skating median "
        f"({level}) " + ", ".join(f"{m} {v:.2f}" for m, v in sk.items()) + "; "
        f"{summary['report']['wall_time_s']:.0f} s)"
    )
    stages = summary["report"].get("stage_seconds") or {}
    if stages:
        print("time per stage: " + ", ".join(f"{k} {v:.1f} s" for k, v in stages.items()))
    return 0


def states_summary(args) -> dict:
    """What ``states`` prints: the learned states (:func:`~bayes_gpdm.experiment.states.
    infer_states`), the AR-HMM baseline on the same latents (``--arhmm-restarts 0``: none) and,
    with held-out clips, the held-out one-step density of the GP models and the baseline.
    """
    from .contacts import write_labels_csv
    from .experiment import MODELS
    from .experiment.fit import fit_models, heldout_metrics
    from .experiment.states import arhmm_baseline, infer_states, mode_labels

    motions = [m for m, _ in load_sources(args)]
    heldout = load_heldout(args)
    fm = fit_models(motions, [m.contacts for m in motions], model_settings(args))
    inf = infer_states(
        fm,
        args.num_states,
        num_sweeps=args.sweeps,
        num_chains=args.chains,
        seed=args.seed,
        kappa=args.kappa,
        heldout=heldout or None,
    )
    written = []
    if args.write_labels:
        out = Path(args.write_labels)
        labels = mode_labels(inf, fm)
        for clip, lab in zip(fm.clips, labels, strict=True):
            path = out if len(labels) == 1 else out.with_name(f"{out.stem}_{clip.name}{out.suffix}")
            written.append(str(write_labels_csv(lab, path)))
    baseline = None
    if args.arhmm_restarts:
        baseline = arhmm_baseline(
            fm,
            args.num_states,
            heldout or None,
            kappa=args.kappa,
            num_restarts=args.arhmm_restarts,
            seed=args.seed,
            covariance=args.arhmm_covariance,
        ).summary()
    held = {}
    if heldout:
        held = {m: heldout_metrics(fm, heldout, m) for m in MODELS} | {"learned": inf.heldout}
    return inf.summary() | {
        "clips": [c.name for c in fm.clips],
        "latent_dim": fm.latent_map.latent_dim,
        "transitions": int(sum(inf.lengths)),
        "labels_written": written,
        "heldout_clips": [h.name for h in heldout],
        "heldout": held,
        "arhmm": baseline,
    }


def _print_states_table(s: dict) -> None:
    """The comparison table of ``states``: agreement with the contact labels and held-out nats."""
    a, b = s["agreement"], s["arhmm"]
    held = s["heldout"]
    if b and b["heldout"]:
        held = held | {"arhmm": b["heldout"]}
    K = s["num_states"]
    rows = [
        ("unswitched GP", None, None),
        ("switched GP (contact labels)", None, None),
        (
            f"learned states (K = {K}, MCMC)",
            f"{a['accuracy']['mean']:.2f} [{a['accuracy']['q05']:.2f}, {a['accuracy']['q95']:.2f}]",
            f"{a['ari']['mean']:.2f} [{a['ari']['q05']:.2f}, {a['ari']['q95']:.2f}]",
        ),
    ]
    keys = ["unswitched", "switched", "learned"]
    if b:
        rows.append(
            (
                f"AR-HMM (K = {K}, EM, {b['covariance']} Σ)",
                f"{b['agreement']['accuracy']:.2f}",
                f"{b['agreement']['ari']:.2f}",
            )
        )
        keys.append("arhmm")
    if held:
        h = next(iter(held.values()))
        print(
            f"\nheld-out one-step log density on {h['clip']} ({h['num_transitions']} transitions):"
        )
    else:
        print()
    print(f"  {'model':<30} {'matched acc.':>18} {'ARI':>18} {'nats/transition':>16}")
    for (name, acc, ari), key in zip(rows, keys, strict=True):
        if key is not None and key not in held and acc is None:
            continue  # a GP model without held-out clips says nothing here
        nats = held.get(key, {}).get("one_step_log_density_per_transition") if key else None
        print(
            f"  {name:<30} {acc or '-':>18} {ari or '-':>18} "
            f"{'-' if nats is None else f'{nats:.3f}':>16}"
        )
    if b:
        names = ", ".join(
            f"{st['state']} ~ {st['matches'] or '-'} {st['fraction']:.0%}" for st in b["states"]
        )
        print(
            f"  AR-HMM states (Viterbi): {names};\n  its training log likelihood "
            f"{b['log_likelihood_per_transition']:.3f} nats/transition, best of "
            f"{b['restarts']} EM restarts"
        )
    if held:
        print(
            "  (GP models: log p(z_t+1 | z_t) at the fit; learned states: log p(z_t+1 | z_1..z_t),"
            f"\n  filtered over the states, averaged over {held['learned']['num_draws']} posterior "
            "draws; AR-HMM: the same filter at its MAP fit)"
        )


def cmd_states(args) -> int:
    s = states_summary(args)
    if args.json:
        print(json.dumps(s, indent=2))
        return 0
    a = s["agreement"]
    print(
        f"{s['transitions']} transitions of {', '.join(s['clips'])} (d = {s['latent_dim']}): "
        f"K = {s['num_states']}, {s['chains']} chains x {s['draws_per_chain']} sweeps after as "
        f"many warm-up; {s['sweep_ms']['median']:.0f} ms per sweep"
    )
    for st in s["states"]:
        f = st["fraction"]
        if st["empty"]:
            print(f"  state {st['state']}: empty in every draw")
            continue
        tau = st["tau_sweeps"]
        mixing = (
            "the same in every draw"
            if st["r_hat"] is None
            else f"R-hat {st['r_hat']:.3f}, autocorrelation "
            + ("not estimable" if tau is None else f"{tau:.1f} sweeps")
        )
        print(
            f"  state {st['state']} ~ {st['matches'] or '(no contact state left)':<8} "
            f"{f['mean']:6.1%} of transitions [{f['q05']:.1%}, {f['q95']:.1%}]; {mixing}"
        )
    print(
        f"agreement with the contact labels: matched accuracy {a['accuracy']['mean']:.2f} "
        f"[{a['accuracy']['q05']:.2f}, {a['accuracy']['q95']:.2f}], adjusted Rand index "
        f"{a['ari']['mean']:.2f} [{a['ari']['q05']:.2f}, {a['ari']['q95']:.2f}] (90 % intervals)"
    )
    worst = max((st["r_hat"] for st in s["states"] if st["r_hat"] is not None), default=None)
    if worst is not None and worst > 1.01:
        print(
            f"not converged: the chains disagree (R-hat up to {worst:.2f} > 1.01); the numbers "
            "above are not a posterior yet: run more --sweeps or --chains"
        )
    _print_states_table(s)
    for w in s["labels_written"]:
        print(f"labels written to {w} (use with report --labels)")
    return 0


def cmd_study(args) -> int:
    from .study.config import load_config
    from .study.run import run

    config = load_config(args.config, out=args.out)  # every key and file, before any work
    index = run(
        config,
        scheduler=args.scheduler,
        workers=args.workers,
        progress=not args.no_progress,
        force=args.force,
    )
    doc = json.loads((index.parent / "study.json").read_text(encoding="utf-8"))
    failed = [c for c in doc["cells"] if c["status"] == "error"]
    print(
        f"study written to {index} ({len(doc['cells'])} cells, {len(failed)} failed; "
        f"{doc['wall_time_s']:.0f} s wall, {doc['cell_seconds_sum']:.0f} s of cell time)"
    )
    for v in doc["variants"]:
        p = (v.get("pooled") or {}).get("foot_skating_ratio")
        if p is not None:
            mu = p["mu"]
            print(
                f"pooled switched - unswitched foot-skating ratio: {mu['median']:+.3f} "
                f"[90% {mu['q05']:+.3f}, {mu['q95']:+.3f}] over {p['num_clips']} clip(s)"
            )
    return 1 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bayes-gpdm", description="Bayesian GP dynamical models of human motion with contact"
    )
    parser.add_argument("--version", action="version", version=f"bayes-gpdm {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("clips", help="the bundled clips: frames, frame rate, whether cyclic")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_clips)
    p = sub.add_parser("inspect", help="frames, skeleton, contacts and foot heights of a motion")
    _add_source_args(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_inspect)
    p = sub.add_parser("compare", help="fit unswitched and switched GP dynamics and compare them")
    _add_source_args(p, several=True)
    p.add_argument(
        "--steps", type=_rollout_steps, default=1000, help="rollout length (default 1000)"
    )
    p.add_argument("--method", choices=["scg", "lbfgs"], default="scg", help="optimiser")
    p.add_argument("--difference", action="store_true", help="GPs predict z_{t+1} - z_t")
    _add_fit_args(p)
    p.add_argument(
        "--independent-states",
        action="store_true",
        help="fit each state's GP hyperparameters on its own (default: shared)",
    )
    p.add_argument(
        "--rename",
        action="append",
        metavar="OLD=NEW",
        help="rename or merge states, e.g. none=flight (repeatable)",
    )
    p.add_argument("--plot", metavar="PNG", help="save the latent trajectory coloured by state")
    _add_states_option(p, "compare the switched model fitted on their posterior mode")
    _add_state_sampler_args(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_compare)
    p = sub.add_parser(
        "states",
        help="learn K contact states without labels (MCMC over the switching sequence) and "
        "compare them with the contact labels",
    )
    _add_source_args(p, several=True)
    p.add_argument(
        "-K", "--num-states", type=_positive_int, default=3, help="states to learn (default 3)"
    )
    _add_state_sampler_args(p)
    _add_arhmm_args(p)
    _add_model_args(p)
    p.add_argument(
        "--write-labels",
        metavar="CSV",
        help="write the posterior mode's labels (frame,state; one file per clip, the clip's "
        "name added when several) for report --labels",
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_states)
    p = sub.add_parser(
        "report",
        help="fit both models with MCMC and write an HTML report with posterior spread",
    )
    _add_source_args(p, several=True)
    p.add_argument("--quick", action="store_true", help="small preset for CI and smoke runs")
    p.add_argument(
        "--seed",
        type=_seed,
        default=0,
        help="seed of every random choice (default 0)",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="output folder (default reports/<clip>/, with several clips "
        "reports/<first clip>_and_<N>_more/)",
    )
    p.add_argument(
        "--draws", type=_positive_int, help="posterior predictive draws (default 200; quick 40)"
    )
    p.add_argument("--steps", type=_rollout_steps, help="rollout length (default 1000; quick 300)")
    _add_model_args(p)
    p.add_argument("--rename", action="append", metavar="OLD=NEW", help="rename or merge states")
    p.add_argument(
        "--max-refits",
        type=_non_negative_int,
        metavar="N",
        help=(
            "most MCMC LOO refits per model, for the points of Pareto k > 0.7 that importance "
            "sampling cannot do (default 8; 0: none)"
        ),
    )
    p.add_argument(
        "--simulation",
        choices=("pathwise", "exact"),
        default="pathwise",
        help="how function draws are simulated: pathwise conditioning (default, linear in the "
        "steps) or exact sequential conditioning (the reference, quadratic)",
    )
    p.add_argument(
        "--inducing",
        type=_non_negative_int,
        metavar="M",
        help="FITC dynamics likelihood with M farthest-point inducing inputs in the emcee runs "
        "(0: exact; default: exact up to 1000 transitions per state, FITC with M = 64 past it)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace --out even when it holds files that are not a report (never the home "
        "folder or one holding the working directory)",
    )
    _add_states_option(p, "report them in a section of their own")
    _add_state_sampler_args(p, seed=False)
    _add_arhmm_args(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=cmd_report)
    p = sub.add_parser(
        "study",
        help="run the experiment over many clips, seeds and settings on Dask, and pool it",
    )
    p.add_argument("config", help="the study's TOML file (see bayes_gpdm.study.config)")
    p.add_argument("--out", metavar="DIR", help="output folder (default: the config's out)")
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="a running Dask scheduler (e.g. tcp://host:8786); default: a local cluster",
    )
    p.add_argument(
        "--workers",
        type=_positive_int,
        metavar="N",
        help="worker processes of the local cluster (default: one per core)",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="use --out even when it holds other files (the study adds its own, removes none)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_study)
    from .bench import add_bench_parser

    add_bench_parser(sub)
    parser.subcommands = sub.choices  # name -> its parser (with_config sets their defaults)
    return parser


#: Config keys whose ``false`` is an option of its own (``true`` is ``--key``).
CONFIG_NEGATIONS = {"drop_first_frame": "--keep-first-frame", "cyclic": "--no-cyclic"}
#: Repeatable options: given on the command line they replace the config file's list.
CONFIG_LISTS = ("heldout", "labels", "rename", "end_effector")


def config_tokens(path: Path) -> tuple[list[str], dict[str, object], list[str]]:
    """A ``--config`` file as command-line tokens: ``(tokens, keys, sources)``.

    Each key is an option of the command, named as its ``--long-option`` with ``_`` for ``-``
    (``latent_dim = 3``, ``draws = 40``); ``true`` and ``false`` are flags (``quick = true``;
    ``false`` of ``drop_first_frame`` and ``cyclic`` is ``--keep-first-frame`` and
    ``--no-cyclic``); a list repeats its option; a table gives ``NAME=VALUE`` pairs
    (``[rename]``, ``[end_effector]``). ``source`` is the training clips and ``preset =
    "quick"`` is ``--quick``, as in a study's config.
    """
    import tomllib

    from .files import read_input_text

    try:
        doc = tomllib.loads(read_input_text(path, "a config file (.toml)"))
    except tomllib.TOMLDecodeError as e:
        raise BayesGPDMError(f"{path}: not valid TOML: {e}") from None
    tokens: list[str] = []
    sources: list[str] = []
    for key, value in doc.items():
        option = "--" + key.replace("_", "-")
        if key == "source":
            sources = [value] if isinstance(value, str) else list(value)
            if not all(isinstance(v, str) for v in sources):
                raise BayesGPDMError(f"{path}: source: expected a clip name or a list of them")
        elif key == "preset":
            if value not in ("quick", "default"):
                raise BayesGPDMError(
                    f"{path}: preset: expected 'quick' or 'default', got {value!r}"
                )
            tokens += ["--quick"] if value == "quick" else []
        elif key in ("config", "config_file", "keep_first_frame"):
            raise BayesGPDMError(f"{path}: {key}: not a key of a config file")
        elif isinstance(value, bool):
            tokens += (
                [option] if value else ([CONFIG_NEGATIONS[key]] if key in CONFIG_NEGATIONS else [])
            )
        elif isinstance(value, dict):
            tokens += [t for k, v in value.items() for t in (option, f"{k}={v}")]
        elif isinstance(value, list):
            tokens += [t for v in value for t in (option, str(v))]
        else:
            tokens += [option, str(value)]
    return tokens, doc, sources


def with_config(parser: argparse.ArgumentParser, argv: list[str], args) -> argparse.Namespace:
    """``args`` with the options of its ``--config`` file under those of the command line."""
    import contextlib
    import io

    path = Path(args.config_file)
    tokens, keys, sources = config_tokens(path)
    captured = io.StringIO()
    try:
        with contextlib.redirect_stderr(captured):
            from_file = parser.parse_args([args.command, *tokens])
    except SystemExit:
        why = captured.getvalue().strip().splitlines()[-1].split("error: ", 1)[-1]
        raise BayesGPDMError(
            f"{path}: {why.replace('unrecognized arguments', 'unknown keys (as options)')} "
            f"(its keys are the options of `bayes-gpdm {args.command} --help`)"
        ) from None
    if from_file.source:  # a value left over: a non-flag value given to a flag
        raise BayesGPDMError(f"{path}: a flag has a value that is not true or false")
    dests = {"quick" if k == "preset" else k for k in keys} - {"source"}
    unknown = sorted(d for d in dests if not hasattr(from_file, d))  # e.g. an abbreviation
    if unknown:
        raise BayesGPDMError(
            f"{path}: unknown key {unknown[0]!r} (its keys are the options of "
            f"`bayes-gpdm {args.command} --help`, written in full with _ for -)"
        )
    parser.subcommands[args.command].set_defaults(**{d: getattr(from_file, d) for d in dests})
    merged = parser.parse_args(argv)
    for d in CONFIG_LISTS:
        mine, theirs = getattr(merged, d, None), getattr(from_file, d, None)
        if d in dests and mine and theirs and len(mine) > len(theirs):
            setattr(merged, d, mine[len(theirs) :])  # the command line's replace the file's
    merged.source = merged.source or sources
    return merged


#: ``BAYES_GPDM_JAX_CACHE``: the folder of the command line's compiled programs, or ``off``.
CACHE_ENV = "BAYES_GPDM_JAX_CACHE"
#: Most bytes the compiled-program cache keeps (JAX evicts the least recently used past it).
CACHE_MAX_BYTES = 2 << 30
#: Programs that compile faster than this (seconds) are not kept: writing every one of a
#: report's ~900 programs, most of them single operations, made a cold five-walk report 19 %
#: slower (333 s against 279 s without the cache, measured back to back).
CACHE_MIN_COMPILE_S = 0.2


def compilation_cache_dir() -> Path | None:
    """Where the command line keeps JAX's compiled programs between runs, or None (off).

    ``$BAYES_GPDM_JAX_CACHE`` when set (``off``, ``0`` or ``none`` turn the cache off), else
    ``$XDG_CACHE_HOME/bayes_gpdm/jax-<jax version>`` (``~/.cache`` without XDG_CACHE_HOME).
    """
    setting = os.environ.get(CACHE_ENV, "").strip()
    if setting.lower() in ("off", "0", "none", "false"):
        return None
    if setting:
        return Path(setting).expanduser()
    import jax

    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "bayes_gpdm" / f"jax-{jax.__version__}"


def use_compilation_cache() -> Path | None:
    """Turn on JAX's persistent compilation cache (:func:`compilation_cache_dir`) for this
    process and the processes it starts (a study's workers), unless one is set already.

    Compiling is a large part of a run's time (about 80 of the 110 s of the smallest report,
    measured on 2 cores), and a researcher reruns the same commands with other seeds, clips or
    options: a second run of a command loads the programs it compiled before. Programs that
    compile in :data:`CACHE_MIN_COMPILE_S` or more are kept; the cache holds at most
    :data:`CACHE_MAX_BYTES`. A folder
    that cannot be made leaves the cache off; so does a call after this process compiled
    something (JAX reads the setting at its first compilation). Returns the folder in use, or
    None.
    """
    import jax

    given = os.environ.get("JAX_COMPILATION_CACHE_DIR") or jax.config.jax_compilation_cache_dir
    if given:  # the user's (or a test run's) own cache
        return Path(given)
    folder = compilation_cache_dir()
    if folder is None:
        return None
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    settings = {
        "JAX_COMPILATION_CACHE_DIR": str(folder),
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": str(CACHE_MIN_COMPILE_S),
        "JAX_COMPILATION_CACHE_MAX_SIZE": str(CACHE_MAX_BYTES),
    }
    os.environ.update(settings)  # read by JAX in the processes this one starts
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHE_MIN_COMPILE_S)
    jax.config.update("jax_compilation_cache_max_size", CACHE_MAX_BYTES)
    return folder


def main(argv=None) -> int:
    use_compilation_cache()
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    try:
        if getattr(args, "config_file", None):  # (study's positional config is its own)
            args = with_config(parser, argv, args)
        if hasattr(args, "source"):
            check_options(args)
        return args.func(args)
    except BayesGPDMError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
