"""The main job on the bundled walk, as far as the pipeline goes today (the report issue will
replace this with ``bayes-gpdm report``).

Loads the clip, labels foot contacts, encodes pose features and checks their exact inverse
through kinematics, fits unswitched and switched GP dynamics and compares their 1,000-step
rollouts, and writes into ``--out`` (atomically: a temporary folder, then a rename):
``summary.json`` (clip facts, stance fractions, states, round-trip errors), ``compare.json``
(every metric of both models, as ``bayes-gpdm compare --json``), ``figure1.json`` (energy and
foot error against latent dimension), ``latent.png`` (latent trajectory coloured by state, with
both rollouts), ``labels.csv`` (the contact states, editable by hand), ``features.npz`` (q_t with
column names and origin) and ``walk.bvh`` (the clip for any mocap viewer).
"""

import argparse
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

import bayes_gpdm  # noqa: F401
from bayes_gpdm.cli import DEFAULT_HELDOUT, inspect_summary
from bayes_gpdm.compare import CompareSettings, compare
from bayes_gpdm.contacts import label_contacts, write_labels_csv
from bayes_gpdm.features import decode, encode
from bayes_gpdm.kinematics import motion_positions
from bayes_gpdm.latent import foot_error_by_dimension
from bayes_gpdm.motion.bvh import write_bvh
from bayes_gpdm.motion.io import load_motion


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--clip", default="walk")
    ap.add_argument("--out", default="reports/walk")
    args = ap.parse_args()
    out = Path(args.out)
    m = load_motion(args.clip)
    labels = label_contacts(m)
    m = m.with_contacts(labels)
    f = encode(m)
    back = decode(f)
    fk_err = float(np.abs(motion_positions(back) - motion_positions(m)).max())
    f_err = float(np.abs(encode(back, origin=f.origin).values - f.values).max())
    summary = inspect_summary(m, labels)
    summary["pose_dim"] = f.layout.pose_dim
    summary["round_trip"] = {
        "motion_features_motion_max_m": fk_err,
        "features_motion_features_max": f_err,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        (tmp / "summary.json").write_text(json.dumps(summary, indent=2))
        write_labels_csv(labels, tmp / "labels.csv")
        np.savez(
            tmp / "features.npz",
            values=f.values,
            origin=f.origin,
            columns=np.array(f.layout.columns),
            frame_time=m.frame_time,
        )
        write_bvh(m, tmp / f"{Path(m.name).name}.bvh", scale=100.0)
        (tmp / "figure1.json").write_text(json.dumps(foot_error_by_dimension([f]), indent=2))
        heldout = DEFAULT_HELDOUT.get(args.clip)
        h = load_motion(heldout) if heldout else None
        result = compare(
            m,
            labels,
            CompareSettings(),
            heldout=h,
            heldout_labels=label_contacts(h) if h is not None else None,
            plot=str(tmp / "latent.png"),
        )
        result["plot"] = "latent.png"
        (tmp / "compare.json").write_text(json.dumps(result, indent=2))
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    sf = summary["side_stance_fraction"]
    print(
        f"{m.name}: {m.num_frames} frames, stance left {sf['left']:.0%} right {sf['right']:.0%}, "
        f"pose_dim {f.layout.pose_dim}, round trip {fk_err:.1e} m -> wrote {out}/"
    )


if __name__ == "__main__":
    main()
