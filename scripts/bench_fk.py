"""Benchmark: forward kinematics from feature arrays, JAX (jit, batched) vs a per-frame numpy loop.

Workload: ``num_draws`` posterior draws x ``num_frames`` frames of the walk's pose features
(perturbed copies of the clip, tiled), decoded and passed through kinematics to every joint and
end effector. Prints frames per second for both, measured in the same run; the numpy loop runs
over a subset of frames (it is a rate). Usage: python scripts/bench_fk.py [--draws N --frames T]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import bayes_gpdm  # noqa: F401
from bayes_gpdm.features import decoder, encode, feature_kinematics
from bayes_gpdm.motion import rotations as rot
from bayes_gpdm.motion.deepmimic import load_clip


def numpy_frame_loop(skeleton, root_t, quats):
    """Reference: one frame at a time, one joint at a time, numpy 3x3 matrices."""
    out = np.empty((root_t.shape[0], skeleton.num_joints + len(skeleton.end_effectors), 3))
    for t in range(root_t.shape[0]):
        R = [None] * skeleton.num_joints
        x = [None] * skeleton.num_joints
        mats = rot.to_matrix(quats[t])
        R[0], x[0] = mats[0], root_t[t]
        for j in range(1, skeleton.num_joints):
            p = skeleton.parents[j]
            x[j] = x[p] + R[p] @ skeleton.offsets[j]
            R[j] = R[p] @ mats[j]
        eff = [x[e.joint] + R[e.joint] @ e.offset for e in skeleton.end_effectors]
        out[t] = np.stack(x + eff)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--draws", type=int, default=1000)
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--numpy-frames", type=int, default=5000)
    args = ap.parse_args()
    walk = load_clip("walk")
    f = encode(walk)
    rng = np.random.default_rng(1)
    reps = -(-args.frames // f.num_frames)
    base = np.tile(f.values, (reps, 1))[: args.frames]
    values = base[None] + 0.01 * rng.normal(size=(args.draws, *base.shape))
    origins = np.tile(f.origin, (args.draws, 1))
    pos = feature_kinematics(f.layout)
    v, o = jnp.asarray(values), jnp.asarray(origins)
    t0 = time.perf_counter()
    jax.block_until_ready(pos(v, o))
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(3):
        t0 = time.perf_counter()
        jax.block_until_ready(pos(v, o))
        times.append(time.perf_counter() - t0)
    jax_s = min(times)
    total = args.draws * args.frames
    # numpy: decode with the same maths, then the per-frame loop
    dec = decoder(f.layout)
    n_np = min(args.numpy_frames, total)
    flat_v = values.reshape(-1, values.shape[-1])[:n_np]
    root_t, quats, _ = (np.asarray(a) for a in dec(jnp.asarray(flat_v), o[0]))
    t0 = time.perf_counter()
    ref = numpy_frame_loop(walk.skeleton, root_t, quats)
    np_s = time.perf_counter() - t0
    check = np.asarray(pos(jnp.asarray(flat_v), o[0]))
    err = np.abs(check - ref).max()
    print(
        f"workload: {args.draws} draws x {args.frames} frames = {total:,} frames, "
        f"{walk.skeleton.num_joints} joints + {len(walk.skeleton.end_effectors)} effectors"
    )
    print(
        f"jax  (jit, batched, float64): {total / jax_s:14,.0f} frames/s "
        f"({jax_s:.3f} s; compile {compile_s:.2f} s)"
    )
    print(
        f"numpy per-frame loop        : {n_np / np_s:14,.0f} frames/s "
        f"({n_np:,} frames in {np_s:.3f} s)"
    )
    print(f"speed-up: {(total / jax_s) / (n_np / np_s):.0f}x; max |jax - numpy| = {err:.2e} m")


if __name__ == "__main__":
    main()
