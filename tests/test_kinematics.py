import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayes_gpdm.kinematics import forward_kinematics, motion_positions
from bayes_gpdm.motion.deepmimic import list_clips

from pybullet_oracle import HumanoidOracle, rotate_xyzw

HUMANOID_CLIPS = list_clips()


@pytest.fixture(scope="module")
def oracle():
    o = HumanoidOracle()
    yield o
    o.close()


@pytest.mark.parametrize("name", HUMANOID_CLIPS)
def test_fk_matches_pybullet_on_every_frame(name, all_clips, oracle):
    """JAX kinematics vs pybullet's own, on every frame: every joint and every end effector."""
    m = all_clips[name]
    sk = m.skeleton
    ours = motion_positions(m)
    worst = 0.0
    for t in range(m.num_frames):
        frames = oracle.link_frames(m, t)
        for joint, (pos, _) in frames.items():
            worst = max(worst, np.abs(ours[t, sk.index(joint)] - pos).max())
        for k, e in enumerate(sk.end_effectors):
            pos, orn = frames[sk.names[e.joint]]
            ref = pos + rotate_xyzw(orn, e.offset)
            worst = max(worst, np.abs(ours[t, sk.num_joints + k] - ref).max())
    assert worst < 1e-3  # the requirement; in practice ~1e-7 (pybullet's float32 state)


def test_jax_fk_equals_numpy_reference(all_clips):
    for m in all_clips.values():
        np.testing.assert_allclose(motion_positions(m), m.world_positions(), atol=1e-12)


def test_fk_vmaps_over_draws_and_does_not_recompile(walk):
    fk = forward_kinematics(walk.skeleton)
    rt = jnp.asarray(walk.root_translation)
    q = jnp.asarray(walk.rotations)
    draws = jnp.stack([q, q[::-1]])
    batched = fk(jnp.stack([rt, rt]), draws)
    np.testing.assert_allclose(batched[0], fk(rt, q), atol=1e-12)
    vm = jax.vmap(fk, in_axes=(None, 0))(rt, draws)
    np.testing.assert_allclose(vm, batched, atol=1e-12)
    assert vm.dtype == jnp.float64
    before = fk._cache_size()
    fk(rt + 1.0, q)  # new values, same shapes
    assert fk._cache_size() == before
    assert forward_kinematics(walk.skeleton) is fk  # cached per skeleton
