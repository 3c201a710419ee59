"""The report: fit both models to a training set (one clip or several), sample their posteriors
and write the answer to a folder.

``build_report`` runs :func:`~bayes_gpdm.experiment.run.posterior_compare`, draws the figures
(:mod:`.figures`), the animation (:mod:`.animation`) and the page (:mod:`.page`), and writes::

    index.html            self-contained page (figures embedded; no network needed)
    summary.json          every number the page shows; per model under "unswitched"/"switched"
                          (and "learned" with --states)
    unswitched.nc         arviz InferenceData (posterior, sample_stats, observed_data,
    switched.nc             log_likelihood, posterior_predictive), NetCDF4 with zlib; the
    (learned.nc)            posterior_predictive trajectories as float32 (FLOAT32_GROUPS)
    switched_classifier.nc  the classifier's hyperparameter posterior (when sampled; with
                            --states also learned_classifier.nc)
    <clip>_unswitched.bvh  mean rollouts at the posterior median of θ, for any mocap viewer
    <clip>_switched.bvh      (<clip>: :func:`training_slug` of the training clips; with
                             --states also <clip>_learned.bvh)
    animation.gif         every model's rollout side by side
    labels.csv            the state labels used (editable, reusable with --labels); with several
                          training clips one file per clip, labels_<clip>.csv

Atomicity and resuming (:func:`staged_output`). Everything is written into a temporary sibling
folder that is renamed over ``out`` only when complete, so a crash leaves no half-written report
(the previous report, if any, stays until the new one replaces it). The emcee chains go to an
HDF5 file in a hidden work folder keyed by the run's inputs (``.<out>.work-<hash>``): rerunning
the same command after an interruption resumes the chains where they stopped; the folder is
removed once the report is written. The same seed gives the same numbers.

One run per folder. A lock file ``.<out>.lock`` beside ``out`` holds the running report's PID
(:func:`~bayes_gpdm.files.hold_lock`): a second run on the same ``out`` fails at once, and a lock
left by a killed run is taken over. A successful run removes the temporary folders that killed
runs left (``.<out>.tmp-*``); a failed one removes the folders it created, parents of ``out``
included (a work folder with chains to resume from stays).
"""

from __future__ import annotations

import contextlib
import dataclasses
import glob
import hashlib
import json
import os
import shutil
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ..contacts import write_labels_csv
from ..errors import BayesGPDMError
from ..experiment import ALL_MODELS, LEARNED, models_of
from ..experiment.run import PosteriorComparison, posterior_compare
from ..experiment.sample import PosteriorSettings
from ..features.pose import PoseFeatures, decode
from ..files import hold_lock, new_folder, write_text
from ..kinematics.fk import point_index
from ..latent.pca import reconstruct
from ..motion.bvh import write_bvh
from ..motion.motion import ContactLabels, Motion
from ..serialize import to_jsonable


def clip_slug(name: str) -> str:
    """A file-system-safe folder name for a clip: ``walker/turn_left0`` -> ``walker_turn_left0``."""
    stem = Path(name).stem if Path(name).suffix.lower() in (".bvh", ".amc") else name
    slug = "".join(c if c.isalnum() or c in "-_." else "_" for c in stem).strip("._")
    return slug or "clip"


def training_slug(names: Sequence[str]) -> str:
    """A folder / file stem for a training set: the clip's :func:`clip_slug`, or for several
    clips the first's with how many more (``walk`` and four more: ``walk_and_4_more``).
    """
    names = list(names)
    first = clip_slug(names[0])
    return first if len(names) == 1 else f"{first}_and_{len(names) - 1}_more"


def _as_list(x, kind) -> list:
    if x is None:
        return []
    return [x] if isinstance(x, kind) else list(x)


def _run_key(motions, labels, settings, seed, heldout) -> str:
    """Hash of everything that determines the chains (for the resumable work folder)."""
    h = hashlib.sha256()
    for motion, lab in zip(motions, labels, strict=True):
        h.update(np.ascontiguousarray(motion.rotations, dtype=np.float64).data)
        h.update(np.ascontiguousarray(motion.root_translation, dtype=np.float64).data)
        h.update(np.ascontiguousarray(lab.states).data)
    h.update(
        json.dumps(
            {
                "name": motions[0].name if len(motions) == 1 else [m.name for m in motions],
                "frames": motions[0].num_frames
                if len(motions) == 1
                else [m.num_frames for m in motions],
                "alphabet": [list(lab.alphabet) for lab in labels]
                if len(labels) > 1
                else list(labels[0].alphabet),
                "settings": to_jsonable(asdict(settings)),
                "seed": seed,
                "heldout": [m.name for m in heldout]
                if len(heldout) > 1
                else (heldout[0].name if heldout else None),
            },
            sort_keys=True,
            default=str,
        ).encode()
    )
    return h.hexdigest()[:12]


def rollout_motion(pc: PosteriorComparison, model: str) -> Motion:
    """The mean rollout at the posterior median of θ as a :class:`Motion` (for BVH, viewers)."""
    fm = pc.fitted
    mp = pc.models[model]
    values = np.asarray(reconstruct(fm.latent_map, jnp.asarray(mp.median_latents)))
    feats = PoseFeatures(values, fm.features.origin, fm.features.layout)
    return decode(feats, name=f"{training_slug(fm.clip_names)}_{model}")


def build_report(
    motion: Motion | Sequence[Motion],
    labels: ContactLabels | Sequence[ContactLabels],
    out: str | os.PathLike,
    *,
    seed: int,
    settings: PosteriorSettings | None = None,
    heldout: Motion | Sequence[Motion] | None = None,
    preset: str = "custom",
    progress: bool = False,
    inputs: Mapping | None = None,
    force: bool = False,
) -> Path:
    """Fit, sample, draw and write the report folder ``out`` (see the module docstring).

    ``force``: ``out`` may be a folder of other files, which the report replaces
    (:func:`check_replaceable`); without it only a new, empty or earlier report's folder is.

    ``motion`` is the training clip or a list of clips (``labels`` one per clip), ``heldout``
    none, one or a list of held-out clips
    (:func:`~bayes_gpdm.experiment.run.posterior_compare`).

    ``inputs`` (e.g. the command line's options, :func:`bayes_gpdm.cli.report_inputs`) is
    echoed into ``summary.json`` as ``report.inputs``, beside ``report.version`` (the package
    version) and the top-level ``settings`` (every :class:`PosteriorSettings` field).

    Returns:
        The path of ``index.html``.
    """
    from . import page

    settings = settings or PosteriorSettings()
    out = Path(out)
    motions, labs = _as_list(motion, Motion), _as_list(labels, ContactLabels)
    held = _as_list(heldout, Motion)
    key = _run_key(motions, labs, settings, seed, held)
    t0 = time.perf_counter()
    with staged_output(out, key, force=force) as (tmp, work):
        pc = posterior_compare(
            motions if len(motions) > 1 else motions[0],
            labs if len(labs) > 1 else labs[0],
            settings,
            seed=seed,
            heldout=held or None,
            backend_path=work / "chains.h5",
            progress=progress,
        )
        slug = training_slug([m.name for m in motions])
        files = _write_data_files(pc, slug, tmp)
        figs = page.default_figures(pc, seed=seed, figure1_data=pc.references.figure1)
        gif = _write_animation(pc, float(motions[0].frame_rate), tmp / "animation.gif")
        files["animation"] = gif.name
        summary = _summary(pc, files, preset=preset, seed=seed, t0=t0, inputs=inputs)
        pc = dataclasses.replace(pc, summary=summary)
        write_text(tmp / "summary.json", json.dumps(summary, indent=2))
        downloads, reference = _downloads(files), pc.references.training
        html = page.render_page(
            pc, figs, animation_path=gif, extra_files=downloads, reference_metrics=reference
        )
        write_text(tmp / "index.html", html)
    return out / "index.html"


@contextlib.contextmanager
def staged_output(
    out: str | os.PathLike, key: str, *, force: bool = False
) -> Iterator[tuple[Path, Path]]:
    """Yield ``(tmp, work)``: an empty folder to fill and the work folder of run ``key``.

    Before anything is created, ``out`` must be replaceable (:func:`check_replaceable`, with
    ``force``); the
    missing parents of ``out`` are created and the lock ``.<out>.lock`` taken
    (:func:`~bayes_gpdm.files.hold_lock`; another live run on ``out`` raises at once), then
    ``out`` is checked again under the lock. When the block succeeds ``tmp`` is renamed over
    ``out``, the work folder and the ``.<out>.tmp-*`` and ``.<out>.old-*`` folders of killed
    runs are removed. When it fails ``tmp`` is removed, the work folder too unless it holds
    ``chains.h5`` to resume from, and then every parent folder this call created that is empty.
    Folders follow the umask.

    Raises:
        BayesGPDMError: ``out`` holds files that are not a report, or another run holds it.
    """
    out = Path(out)
    check_replaceable(out, force=force)  # before any work: a user's folder is never replaced
    created = _make_parents(out.parent)
    try:
        if not out.parent.is_dir():
            raise BayesGPDMError(f"--out {out}: {out.parent} is not a folder")
        with hold_lock(out.parent / f".{out.name}.lock", f"--out {out}"):
            check_replaceable(out, force=force)
            work = out.parent / f".{out.name}.work-{key}"
            work.mkdir(exist_ok=True)
            tmp = new_folder(out.parent, f".{out.name}.tmp-")
            try:
                yield tmp, work
                _swap_in(tmp, out, key)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                if not (work / "chains.h5").exists():  # nothing to resume from
                    shutil.rmtree(work, ignore_errors=True)
                raise
            shutil.rmtree(work, ignore_errors=True)
            for pattern in (".tmp-*", ".old-*"):  # left by killed runs
                for stale in out.parent.glob(f".{glob.escape(out.name)}{pattern}"):
                    if stale.is_dir() and not stale.is_symlink():
                        shutil.rmtree(stale, ignore_errors=True)
    except BaseException:
        for folder in reversed(created):  # innermost first; only empty ones
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise


def _make_parents(folder: Path) -> list[Path]:
    """Create ``folder`` and its missing parents; return those created, outermost first."""
    missing = []
    while not folder.exists():
        missing.append(folder)
        if folder.parent == folder:
            break
        folder = folder.parent
    created = []
    for f in reversed(missing):
        try:
            f.mkdir()
        except FileExistsError:
            continue
        except OSError as e:
            for c in reversed(created):
                with contextlib.suppress(OSError):
                    c.rmdir()
            raise BayesGPDMError(f"cannot create the folder {f}: {e.strerror}") from None
        created.append(f)
    return created


#: InferenceData groups a report stores as float32: the predictive trajectories (world feet and
#: latents), whose spread over draws is many orders above float32's relative rounding of 6e-8.
FLOAT32_GROUPS = ("posterior_predictive",)


def _write_data_files(pc, slug: str, folder: Path) -> dict:
    """Labels (CSV, one per training clip), InferenceData (NetCDF) and rollouts
    (``<slug>_<model>.bvh``) into ``folder``.

    Returns ``{key: file name}`` for the summary's ``report.files`` (``labels``: one name, or
    ``{clip: name}`` with several clips).
    """
    from ..inference.ensemble import save_netcdf

    clips = pc.fitted.clips
    if len(clips) == 1:
        write_labels_csv(clips[0].labels, folder / "labels.csv")
        files = {"labels": "labels.csv"}
    else:
        names = {c.name: f"labels_{clip_slug(c.name)}.csv" for c in clips}
        for c in clips:
            write_labels_csv(c.labels, folder / names[c.name])
        files = {"labels": names}
    models = models_of(pc.models)
    for m in models:  # trajectories as float32 (FLOAT32_GROUPS); θ draws stay float64
        save_netcdf(pc.models[m].idata, folder / f"{m}.nc", float32_groups=FLOAT32_GROUPS)
        files[f"{m}_netcdf"] = f"{m}.nc"
    for m, key in (("switched", "classifier_netcdf"), (LEARNED, "learned_classifier_netcdf")):
        clf = pc.models[m].classifier if m in pc.models else None
        if clf is not None:
            save_netcdf(clf.to_inference_data(), folder / f"{m}_classifier.nc")
            files[key] = f"{m}_classifier.nc"
    for m in models:
        name = f"{slug}_{m}.bvh"
        write_bvh(rollout_motion(pc, m), folder / name, scale=100.0)
        files[f"{m}_bvh"] = name
    return files


def _write_animation(pc: PosteriorComparison, fps: float, path: Path) -> Path:
    """Every model's median rollout side by side (:func:`~.animation.skeleton_gif`), feet marked.

    A foot counts as in contact below its rest height plus its calibrated ``height_on``.
    """
    from . import animation, figures

    fm = pc.fitted
    sk = fm.features.layout.skeleton
    foot_idx = {e: point_index(sk, e) for e in figures.feet(pc)}
    cal = fm.contact_calibration
    on = (
        np.full(len(fm.effectors), fm.settings.thresholds.height_on)
        if cal is None
        else cal.height_on
    )
    top = dict(zip(fm.effectors, (fm.rest_heights + on).tolist(), strict=True))
    return animation.skeleton_gif(
        {m: pc.models[m].median_positions for m in models_of(pc.models)},
        animation.point_parents(sk),
        path,
        fps=fps,
        foot_points=foot_idx,
        contact_heights={f: top[f] for f in foot_idx if f in top},
    )


def _summary(
    pc: PosteriorComparison,
    files: dict,
    *,
    preset: str,
    seed: int,
    t0: float,
    inputs: Mapping | None = None,
) -> dict:
    """``summary.json``: the run, the pipeline's references and summary, and the verdict.

    ``report`` holds ``preset``, ``seed``, ``version``, ``inputs`` (``{}`` when none were
    given), ``files``, ``wall_time_s``, the time since ``t0`` taken once the verdict is in, and
    ``stage_seconds``, the pipeline's time per stage (fit, sample, predict, score, summarise).
    """
    from ..version import __version__
    from . import verdict

    summary = {
        "report": {
            "preset": preset,
            "seed": seed,
            "version": __version__,
            "inputs": dict(inputs or {}),
            "wall_time_s": None,
            "stage_seconds": pc.stage_seconds,
            "files": files,
        },
        "overview": pc.references.overview,
        "figure1": pc.references.figure1,
        "training": pc.references.training,
        **pc.summary,
    }
    summary["verdict"] = verdict.verdict(summary)
    summary["report"]["wall_time_s"] = round(time.perf_counter() - t0, 1)
    return to_jsonable(summary)


def _downloads(files: dict) -> list[tuple[str, str]]:
    """The page's download list: ``(file name, description)`` of every data file."""
    models = [m for m in ALL_MODELS if f"{m}_netcdf" in files]
    classifier = [  # only when the classifier's θ was sampled (its file written)
        (files[k], f"the {what} hyperparameter posterior")
        for k, what in (
            ("classifier_netcdf", "classifier's"),
            ("learned_classifier_netcdf", f"{LEARNED} model's classifier's"),
        )
        if k in files
    ]
    return [
        ("summary.json", "every number on this page"),
        *[(files[f"{m}_netcdf"], f"InferenceData of the {m} model (NetCDF)") for m in models],
        *classifier,
        *[(files[f"{m}_bvh"], f"the {m} mean rollout at the median θ (BVH, cm)") for m in models],
        *(
            [("labels.csv", "the state labels used (frame,state)")]
            if isinstance(files["labels"], str)
            else [
                (name, f"the state labels of {clip} (frame,state)")
                for clip, name in files["labels"].items()
            ]
        ),
    ]


#: Names a report folder holds (anything else in ``out`` is a user's file).
REPORT_FILES = (
    "index.html",
    "summary.json",
    "labels.csv",
    "labels_*.csv",
    "animation.gif",
    "*.nc",
    "*.bvh",
)


def check_replaceable(out: Path, *, force: bool = False) -> None:
    """``out`` is new, empty, or an earlier report (only report files, a ``summary.json`` with
    ``report`` and ``clip``); otherwise :class:`BayesGPDMError` naming a file that would be lost.

    With ``force`` any folder is replaceable but one that holds the working directory or is the
    home folder (``--out .``, ``--out ~``, ``--out /``): those are refused whatever the flag.
    """
    if not out.exists():
        return
    if not out.is_dir():
        raise BayesGPDMError(f"--out {out}: exists and is not a folder")
    real = out.resolve()
    if real == Path.home().resolve() or real in (
        Path.cwd().resolve(),
        *Path.cwd().resolve().parents,
    ):
        raise BayesGPDMError(
            f"--out {out}: is the home folder or holds the working directory; a report never "
            "replaces it (give a folder of its own, e.g. reports/my_run)"
        )
    if force:
        return
    entries = sorted(out.iterdir())
    if not entries:
        return
    foreign = [e for e in entries if e.is_dir() or not any(e.match(g) for g in REPORT_FILES)]
    try:
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
        ours = isinstance(summary, dict) and {"report", "clip"} <= set(summary)
    except (OSError, ValueError):
        ours = False
    if foreign or not ours:
        what = f"e.g. {foreign[0].name!r}" if foreign else "no summary.json of a report"
        raise BayesGPDMError(
            f"--out {out}: the folder holds files that are not a bayes_gpdm report ({what}); "
            "they would be replaced: give a new or empty folder, or an earlier report's (or "
            "--force to replace it)"
        )


def _swap_in(tmp: Path, out: Path, key: str) -> None:
    """Rename the finished folder ``tmp`` over ``out``; the previous report goes only after."""
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.old-{key}"
        if old.exists():
            shutil.rmtree(old)
        os.replace(out, old)
    os.replace(tmp, out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


__all__ = [
    "FLOAT32_GROUPS",
    "REPORT_FILES",
    "build_report",
    "check_replaceable",
    "clip_slug",
    "rollout_motion",
    "staged_output",
    "training_slug",
]
