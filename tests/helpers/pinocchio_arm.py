"""The MRobot arm built in Pinocchio from the same parameters: an independent rigid-body check.

Joint 1 turns about Z at the origin, joint 2 about its Y at (0, 0, L1), joint 3 about its X at
(0, 0, L2) in joint 2's frame; COMs at (0, 0, rc1), (0, 0, rc2), (0, rc3, 0) in the link frames,
principal inertias diag(Iixx, Iiyy, Iizz) about the COM; rotor inertias as Pinocchio's armature.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin


def build_model(p: dict[str, float]) -> pin.Model:
    model = pin.Model()
    joints = [
        (pin.JointModelRZ(), np.zeros(3)),
        (pin.JointModelRY(), np.array([0, 0, p["L1"]])),
        (pin.JointModelRX(), np.array([0, 0, p["L2"]])),
    ]
    coms = [np.array([0, 0, p["rc1"]]), np.array([0, 0, p["rc2"]]), np.array([0, p["rc3"], 0])]
    parent = 0
    for k, ((joint, offset), com) in enumerate(zip(joints, coms), start=1):
        parent = model.addJoint(parent, joint, pin.SE3(np.eye(3), offset), f"joint{k}")
        inertia = np.diag([p[f"I{k}xx"], p[f"I{k}yy"], p[f"I{k}zz"]])
        model.appendBodyToJoint(parent, pin.Inertia(p[f"m{k}"], com, inertia), pin.SE3.Identity())
    model.armature = np.array([p["Jr[1]"], p["Jr[2]"], p["Jr[3]"]])
    model.gravity = pin.Motion(np.array([0, 0, -p["g"], 0, 0, 0]))
    return model


class PinocchioArm:
    """M(q), C(q, dq) dq, G(q) and forward dynamics of the arm (viscous friction b added by hand)."""

    def __init__(self, p: dict[str, float]):
        self.model = build_model(p)
        self.data = self.model.createData()
        self.b = np.array([p["b[1]"], p["b[2]"], p["b[3]"]])

    def mass_matrix(self, q):
        M = pin.crba(self.model, self.data, np.asarray(q, float)).copy()
        return np.triu(M) + np.triu(M, 1).T

    def gravity(self, q):
        return pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, float)).copy()

    def coriolis(self, q, dq):
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        return pin.nonLinearEffects(self.model, self.data, q, dq) - self.gravity(q)

    def forward_dynamics(self, q, dq, tau):
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        return pin.aba(self.model, self.data, q, dq, np.asarray(tau, float) - self.b * dq).copy()

    def inverse_dynamics(self, q, dq, ddq):
        q, dq = np.asarray(q, float), np.asarray(dq, float)
        return pin.rnea(self.model, self.data, q, dq, np.asarray(ddq, float)) + self.b * dq

    def end_point(self, q, L3: float):
        """World position of the end point: L3 along joint 3's local Y."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, float))
        return self.data.oMi[3].act(np.array([0.0, L3, 0.0]))
