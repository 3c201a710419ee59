"""pybullet's own forward kinematics, as an independent oracle for the bundled humanoid."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from bayes_gpdm.motion.deepmimic import HUMANOID_SCALE, data_path


class HumanoidOracle:
    """The DeepMimic humanoid URDF loaded in a DIRECT pybullet client."""

    def __init__(self):
        self.client = pb.connect(pb.DIRECT)
        urdf = str(data_path() / "humanoid" / "humanoid.urdf")
        self.body = pb.loadURDF(
            urdf, globalScaling=HUMANOID_SCALE, useFixedBase=True, physicsClientId=self.client
        )
        n = pb.getNumJoints(self.body, physicsClientId=self.client)
        self.joints = {}
        for i in range(n):
            info = pb.getJointInfo(self.body, i, physicsClientId=self.client)
            self.joints[info[1].decode()] = (i, info[2])  # index, type

    def close(self):
        pb.disconnect(self.client)

    def link_frames(self, motion, frame):
        """World positions and (x, y, z, w) orientations of every URDF link frame, by joint name."""
        c, b = self.client, self.body
        sk = motion.skeleton
        q = motion.rotations[frame]
        pb.resetBasePositionAndOrientation(
            b, motion.root_translation[frame].tolist(), _xyzw(q[0]), physicsClientId=c
        )
        for name, (i, jtype) in self.joints.items():
            if jtype == pb.JOINT_FIXED:
                continue
            j = sk.index(name)
            if jtype == pb.JOINT_SPHERICAL:
                pb.resetJointStateMultiDof(b, i, targetValue=_xyzw(q[j]), physicsClientId=c)
            elif jtype == pb.JOINT_REVOLUTE:
                angle = 2.0 * np.arctan2(q[j, 1:] @ sk.axes[j], q[j, 0])
                pb.resetJointState(b, i, angle, physicsClientId=c)
        idx = [i for i, _ in self.joints.values()]
        states = pb.getLinkStates(b, idx, computeForwardKinematics=True, physicsClientId=c)
        out = {}
        for (name, _), st in zip(self.joints.items(), states, strict=True):
            out[name] = (np.array(st[4]), np.array(st[5]))
        base = pb.getBasePositionAndOrientation(b, physicsClientId=c)
        out["root"] = (np.array(base[0]), np.array(base[1]))
        return out


def _xyzw(q_wxyz):
    w, x, y, z = q_wxyz
    return [x, y, z, w]


def rotate_xyzw(q, v):
    """Rotate vector ``v`` by pybullet quaternion ``q`` (x, y, z, w) with pybullet's own maths."""
    m = np.array(pb.getMatrixFromQuaternion(q)).reshape(3, 3)
    return m @ v
