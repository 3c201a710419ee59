"""Print per-foot stance fraction and contact-state fractions for every bundled clip.

Usage: python scripts/stance_table.py [--fps RATE]
"""

import argparse

import bayes_gpdm  # noqa: F401
from bayes_gpdm.contacts import label_contacts, stance_fraction, state_summary
from bayes_gpdm.motion.deepmimic import list_clips, load_clip
from bayes_gpdm.motion.resample import resample


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--fps", type=float, help="resample every clip to this rate first")
    args = ap.parse_args()
    print(
        f"{'clip':<22} {'Hz':>5} {'left':>6} {'right':>6} | "
        f"{'L only':>6} {'R only':>6} {'both':>6} {'none':>6} | mean double support (s)"
    )
    for name in list_clips():
        m = load_clip(name)
        if args.fps:
            m = resample(m, args.fps)
        lab = label_contacts(m)
        sf = stance_fraction(lab)
        ss = state_summary(lab, m.frame_time, cyclic=m.loop)
        print(
            f"{name:<22} {m.frame_rate:5.1f} {sf['left']:6.1%} {sf['right']:6.1%} | "
            f"{ss['left']['fraction']:6.1%} {ss['right']['fraction']:6.1%} "
            f"{ss['both']['fraction']:6.1%} {ss['none']['fraction']:6.1%} | "
            f"{ss['both']['mean_duration_s']:.3f}"
        )


if __name__ == "__main__":
    main()
