"""Pure-numpy forward kinematics and limit-respecting IK of the three arms, from the published
parameters in :mod:`s2r.robots.params` (no simulator, no hardware SDK). Used by the hardware
mapping (an EE-delta policy driving a joint-position interface) and cross-checked against the
URDFs in the tests.
"""
from __future__ import annotations

import math
from typing import Callable, Sequence

import numpy as np

from s2r.robots import params as P


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _tr(x=0.0, y=0.0, z=0.0):
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def _mdh(a, alpha, d, theta):
    return _rx(alpha) @ _tr(x=a) @ _rz(theta) @ _tr(z=d)


# ------------------------------------------------------------------------------------- FK
def panda_flange(q) -> np.ndarray:
    T = np.eye(4)
    for (a, d, alpha), qi in zip(P.PANDA_MDH, q):
        T = T @ _mdh(a, alpha, d, qi)
    return T @ _tr(z=P.PANDA_FLANGE_D)


def panda_tcp(q) -> np.ndarray:
    return panda_flange(q) @ _rz(-math.pi / 4) @ _tr(z=P.PANDA_TCP_D)


PIPER_FLANGE_TO_TCP = _rz(P.PIPER_GRIPPER_BASE_YAW) @ _tr(z=P.PIPER_TCP_Z)


def piper_flange(q) -> np.ndarray:
    T = np.eye(4)
    for (a, alpha, d, off), qi in zip(P.PIPER_MDH, q):
        T = T @ _mdh(a, alpha, d, qi + off)
    return T


def piper_tcp(q) -> np.ndarray:
    return piper_flange(q) @ PIPER_FLANGE_TO_TCP


_AX = {(1, 0, 0): _rx, (0, 1, 0): _ry, (0, 0, 1): _rz}
WIDOWX_TCP_FROM_EE_GRIPPER = _ry(math.pi / 2)


def widowx_ee_gripper(q) -> np.ndarray:
    T = np.eye(4)
    for (_, xyz, axis, *_rest), qi in zip(P.WX250S_JOINTS, q):
        T = T @ _tr(*xyz) @ _AX[tuple(axis)](qi)
    return T @ _tr(x=P.WX250S_EE_ARM + P.WX250S_FINGERS + P.WX250S_EE_GRIPPER)


def widowx_tcp(q) -> np.ndarray:
    return widowx_ee_gripper(q) @ WIDOWX_TCP_FROM_EE_GRIPPER


TCP_FK: dict[str, Callable] = {"panda": panda_tcp, "piper": piper_tcp, "widowx": widowx_tcp}
ARM_LIMITS = {
    "panda": (np.array(P.PANDA_LOWER), np.array(P.PANDA_UPPER)),
    "piper": (np.array(P.PIPER_LOWER), np.array(P.PIPER_UPPER)),
    "widowx": (np.array([r[3] for r in P.WX250S_JOINTS]), np.array([r[4] for r in P.WX250S_JOINTS])),
}


# ------------------------------------------------------------------------------------- IK
def rotvec(R) -> np.ndarray:
    """Axis-angle vector of a rotation matrix."""
    R = np.asarray(R, dtype=np.float64)
    c = max(-1.0, min(1.0, (np.trace(R) - 1) / 2))
    ang = math.acos(c)
    if ang < 1e-9:
        return np.zeros(3)
    if math.pi - ang < 1e-6:  # 180 deg: axis from the symmetric part
        w, V = np.linalg.eigh((R + R.T) / 2)
        return V[:, np.argmax(w)] * ang
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return v * (ang / (2 * math.sin(ang)))


def rotvec_to_matrix(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    ang = float(np.linalg.norm(v))
    if ang < 1e-12:
        return np.eye(3)
    k = v / ang
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K


def pose_error(T_cur, T_des) -> np.ndarray:
    """(position error, rotation error as axis-angle), base frame."""
    return np.concatenate([T_des[:3, 3] - T_cur[:3, 3], rotvec(T_des[:3, :3] @ T_cur[:3, :3].T)])


def ik(robot: str, T_des: np.ndarray, q0: Sequence[float], iters: int = 100, tol: float = 1e-6,
       damp: float = 1e-4, max_step: float = 0.3, rot_weight: float = 1.0):
    """Damped least squares with the joint limits enforced every step (numerical Jacobian).

    Returns ``(q, residual)``: the best limit-respecting joint vector and its pose error norm.
    """
    fk = TCP_FK[robot]
    lo, hi = ARM_LIMITS[robot]
    q = np.clip(np.asarray(q0, dtype=np.float64), lo, hi)
    W = np.diag([1, 1, 1, rot_weight, rot_weight, rot_weight])
    best = (q.copy(), np.inf)
    h = 1e-6
    for _ in range(iters):
        T = fk(q)
        e = W @ pose_error(T, T_des)
        n = float(np.linalg.norm(e))
        if n < best[1]:
            best = (q.copy(), n)
        if n < tol:
            break
        J = np.zeros((6, len(q)))
        for i in range(len(q)):
            dq = np.zeros(len(q))
            dq[i] = h
            J[:, i] = W @ pose_error(T, fk(q + dq)) / h
        step = J.T @ np.linalg.solve(J @ J.T + damp * np.eye(6), e)
        m = float(np.max(np.abs(step)))
        if m > max_step:
            step *= max_step / m
        q = np.clip(q + step, lo, hi)
    return best
