"""System identification: fit s2r's simulated arm to logs of a real one (``s2r sysid``).

The logged joint position commands are replayed into the robot's simulated arm (the robot
sandbox scene, ``robots/sandbox.py``: the same URDF, joint drives, force limits and 100 Hz
physics the tasks use) and the simulated joint positions are compared with the logged states.
Fitted per joint:

* command latency, on an integer grid of physics steps (10 ms): the command logged at ``t``
  becomes the drive target at ``t + latency``; reported in seconds and in whole 20 Hz control
  steps (what the env's ``transfer.action_latency`` delays);
* the drive's stiffness and damping as scales of the robot's nominal gains (what the env's
  ``transfer.stiffness_scale`` / ``damping_scale`` multiply), by ``scipy.optimize.least_squares``
  on log-scales;
* the gripper the same way when its command and state are logged.

The log is replayed in windows (``window_s``) that each start from the logged state, which makes
the error of one window independent of the others: the uncertainty is a bootstrap over windows
(each replicate refits on windows drawn with replacement). :func:`record_known_log` writes logs of
s2r's own simulated arm with a chosen latency, gains and noise (the known-answer check).
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from s2r.domain_rand.joint_log import JOINT_STATE, JointLog, JointLogWriter, JointMap, Samples, read_joint_log
from s2r.errors import S2RError
from s2r.robots.hardware import CONTROL_DT

SIM_FREQ = 100                       # Hz, the tasks' physics rate (ManiSkill's default sim_freq)
SIM_DT = 1.0 / SIM_FREQ
STEPS_PER_CONTROL = round(CONTROL_DT * SIM_FREQ)
GAIN_BOUNDS = (0.1, 10.0)           # gains are searched within x0.1 .. x10 of the nominal ones


# ------------------------------------------------------------------------------ the simulated arm
def robot_joints(robot: str) -> tuple[list[str], list[str]]:
    """(arm joint names, gripper joint names [driven, mimic]) of an s2r robot."""
    import s2r.robots.all  # noqa: F401  (registers the agents)
    from mani_skill.agents.registration import REGISTERED_AGENTS

    from s2r.robots import get_robot

    cls = REGISTERED_AGENTS[get_robot(robot).agent_uid].agent_cls
    return list(cls.arm_joint_names), list(cls.gripper_joint_names)


class Replayer:
    """The robot alone in the sandbox scene, stepped one physics step at a time with drive targets
    set straight on its joints (what ``pd_joint_pos`` does each control step, without the env's
    observation and reward work: a 20 s window replays in about 0.15 s). Without the table: the
    fit models the drives in free space, and a replay that starts each window from a logged state
    cannot reproduce a contact's history (the known-answer logs are recorded in free space too)."""

    def __init__(self, robot: str) -> None:
        import gymnasium as gym

        import s2r.robots.sandbox as sandbox
        from s2r.robots import get_robot

        self.robot = robot
        self.env = gym.make(sandbox.ENV_ID, robot_uids=get_robot(robot).agent_uid, control_mode="pd_joint_pos",
                            with_cube=False, with_table=False, obs_mode="none", render_mode=None,
                            sim_backend="physx_cpu", sim_config=dict(sim_freq=SIM_FREQ))
        self.env.reset(seed=0)
        agent = self.env.unwrapped.agent
        self.art = agent.robot._objs[0]
        self.px = self.env.unwrapped.scene.px
        self.names = [j.name for j in agent.robot.active_joints]
        self.joints = [j._objs[0] for j in agent.robot.active_joints]
        self.drive0 = [(j.stiffness, j.damping, j.force_limit) for j in self.joints]
        self.rest = np.asarray(self.art.get_qpos(), dtype=np.float64)
        self.arm, self.gripper = robot_joints(robot)
        mimic = agent.controller.controllers["gripper"].config.mimic or {}
        # mimic joint -> (driven joint, multiplier, offset), as ManiSkill's mimic controller sets it
        self.mimic = {m: (d["joint"], float(d.get("multiplier", 1.0)), float(d.get("offset", 0.0)))
                      for m, d in mimic.items()}

    def index(self, name: str) -> int:
        return self.names.index(name)

    def set_gains(self, fitted: Sequence[str], ks: np.ndarray, kd: np.ndarray) -> None:
        """Drive gains of the ``fitted`` joints scaled (a mimic joint follows its driven one)."""
        scale = {n: (float(a), float(b)) for n, a, b in zip(fitted, ks, kd)}
        for m, (d, _, _) in self.mimic.items():
            if d in scale:
                scale[m] = scale[d]
        for name, j, (k0, d0, f0) in zip(self.names, self.joints, self.drive0):
            a, b = scale.get(name, (1.0, 1.0))
            j.set_drive_properties(k0 * a, d0 * b, f0, "force")

    def rollout(self, q0: np.ndarray, v0: np.ndarray, targets: np.ndarray) -> np.ndarray:
        """Joint positions [n+1, dof] from (q0, v0) with ``targets`` [n, dof] held one physics
        step each (row k is the drive target over step k)."""
        self.art.set_qpos(q0.astype(np.float32))
        self.art.set_qvel(v0.astype(np.float32))
        out = np.empty((len(targets) + 1, len(q0)))
        out[0] = q0
        last = None
        for k, row in enumerate(targets):
            if last is None or not np.array_equal(row, last):
                for j, x in zip(self.joints, row.tolist()):
                    j.set_drive_target(x)
                last = row
            self.px.step()
            out[k + 1] = self.art.get_qpos()
        return out

    def close(self) -> None:
        self.env.close()


# ------------------------------------------------------------------------------ windows of a log
@dataclass
class Window:
    """A stretch of one log replayed from its logged state: start time, physics steps ``n``,
    each fitted joint's commands (times relative to the start, values) and logged states."""

    source: str
    t0: float
    n: int
    q0: np.ndarray                      # [dof] logged state at t0 (every active joint)
    v0: np.ndarray
    cmd: list[tuple[np.ndarray, np.ndarray]]
    state: list[tuple[np.ndarray, np.ndarray]]


def split_segments(t: np.ndarray, gap_s: float) -> list[tuple[float, float]]:
    """[start, end] of the runs of ``t`` without a gap longer than ``gap_s`` (a dropped stream,
    a driver restart)."""
    if t.size < 2:
        return []
    breaks = np.nonzero(np.diff(t) > gap_s)[0]
    starts = np.r_[0, breaks + 1]
    ends = np.r_[breaks, t.size - 1]
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends) if t[b] > t[a]]


def _state_at(s: Samples, t: float) -> tuple[float, float]:
    q = float(np.interp(t, s.t, s.q))
    if s.v is not None:
        return q, float(np.interp(t, s.t, s.v))
    i = int(np.clip(np.searchsorted(s.t, t), 1, s.t.size - 1))
    return q, float((s.q[i] - s.q[i - 1]) / max(s.t[i] - s.t[i - 1], 1e-6))


def make_windows(logs: Sequence[JointLog], rep: Replayer, fitted: Sequence[str], window_s: float,
                 gap_s: float) -> list[Window]:
    """Every log cut into windows of about ``window_s`` inside its gap-free segments (the states
    of all fitted joints present; a command stream with a gap also splits)."""
    out = []
    for log in logs:
        spans = None
        for name in fitted:
            segs = split_segments(log.states[name].t, gap_s)
            spans = segs if spans is None else _intersect(spans, segs)
        for name in fitted:
            c = log.commands[name].t
            gaps = np.nonzero(np.diff(c) > gap_s)[0]
            for g in gaps:  # no command for a while: the arm's controller may have stopped
                spans = _intersect(spans, [(-math.inf, float(c[g])), (float(c[g + 1]), math.inf)])
        first_cmd = max(float(log.commands[n].t[0]) for n in fitted)
        spans = _intersect(spans, [(first_cmd, math.inf)])
        for a, b in spans:
            k = max(1, int(round((b - a) / window_s)))
            edges = np.linspace(a, b, k + 1)
            st = log.states[fitted[0]].t
            for w0, w1 in zip(edges[:-1], edges[1:]):
                w0 = float(st[min(np.searchsorted(st, w0), st.size - 1)])  # on a logged state
                n = int((w1 - w0) * SIM_FREQ)
                if n >= 10:
                    out.append(_window(log, rep, fitted, float(w0), n))
    if not out:
        raise S2RError(f"The logs hold no stretch of at least 0.1 s with joint states and commands of the fitted "
                       f"joints {list(fitted)} without a gap over {gap_s} s.")
    return out


def _intersect(a: list[tuple[float, float]], b: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out = []
    for x0, x1 in a:
        for y0, y1 in b:
            lo, hi = max(x0, y0), min(x1, y1)
            if hi > lo:
                out.append((lo, hi))
    return out


def _window(log: JointLog, rep: Replayer, fitted: Sequence[str], t0: float, n: int) -> Window:
    q0, v0 = rep.rest.copy(), np.zeros_like(rep.rest)
    for name, s in log.states.items():
        q0[rep.index(name)], v0[rep.index(name)] = _state_at(s, t0)
    for m, (d, mult, off) in rep.mimic.items():
        if m not in log.states and d in log.states:
            q0[rep.index(m)], v0[rep.index(m)] = q0[rep.index(d)] * mult + off, v0[rep.index(d)] * mult
    t1 = t0 + n * SIM_DT
    cmd, state = [], []
    for name in fitted:
        c, s = log.commands[name], log.states[name]
        cmd.append((c.t - t0, c.q))
        keep = (s.t > t0) & (s.t <= t1)
        state.append((s.t[keep] - t0, s.q[keep]))
    return Window(log.path, t0, n, q0, v0, cmd, state)


# ------------------------------------------------------------------------------ the model
@dataclass
class Params:
    """Per fitted joint: latency in physics steps (fractional), stiffness and damping scales."""

    latency: np.ndarray
    ks: np.ndarray
    kd: np.ndarray

    def copy(self) -> "Params":
        return Params(self.latency.copy(), self.ks.copy(), self.kd.copy())


def _held_integral(switch: np.ndarray, values: np.ndarray, before: float, t: np.ndarray) -> np.ndarray:
    """The integral up to each ``t`` of the signal that is ``before`` until ``switch[0]``, then
    ``values[i]`` from ``switch[i]`` on (a zero-order hold), from a common origin."""
    origin = min(float(switch[0]), float(t[0])) - 1.0
    at_switch = before * (switch[0] - origin) + np.r_[0.0, np.cumsum(values[:-1] * np.diff(switch))]
    i = np.searchsorted(switch, t, side="right") - 1
    ii = np.clip(i, 0, None)
    return np.where(i >= 0, at_switch[ii] + values[ii] * (t - switch[ii]), before * (t - origin))


class Model:
    """Replays windows with given parameters and returns the tracking residuals."""

    def __init__(self, rep: Replayer, fitted: Sequence[str], windows: Sequence[Window],
                 per_joint_gains: bool = False) -> None:
        self.rep, self.fitted, self.windows = rep, list(fitted), list(windows)
        self.idx = [rep.index(n) for n in fitted]
        # gain group of each fitted joint: the arm's joints share one scale pair (the env's
        # transfer model), the gripper has its own; per_joint_gains: one pair per joint
        if per_joint_gains:
            self.groups = np.arange(len(self.fitted))
        else:
            self.groups = np.array([1 if n in rep.gripper else 0 for n in self.fitted])
            self.groups -= self.groups.min()
        self.rollouts = 0

    def targets(self, w: Window, latency: np.ndarray) -> np.ndarray:
        """[n, dof] drive targets: over physics step k each fitted joint's commands delayed by its
        ``latency`` (physics steps, fractional), averaged over the step (a command that arrives
        part-way through a step counts for that part, which makes the error continuous in the
        latency); the logged start state before the first command; a mimic joint follows its
        driven joint, the rest hold their start."""
        tg = np.tile(w.q0, (w.n, 1))
        grid = np.arange(w.n + 1, dtype=np.float64)
        for j, (ci, (ct, cq)) in enumerate(zip(self.idx, w.cmd)):
            tg[:, ci] = np.diff(_held_integral(ct / SIM_DT + latency[j], cq, w.q0[ci], grid))
        for m, (d, mult, off) in self.rep.mimic.items():
            if d in self.fitted:
                tg[:, self.rep.index(m)] = tg[:, self.rep.index(d)] * mult + off
        return tg

    def simulate(self, w: Window, p: Params) -> np.ndarray:
        self.rep.set_gains(self.fitted, p.ks, p.kd)
        self.rollouts += 1
        return self.rep.rollout(w.q0, w.v0, self.targets(w, p.latency))

    def errors(self, w: Window, q: np.ndarray) -> list[np.ndarray]:
        """Per fitted joint: simulated minus logged position at the logged state times."""
        grid = np.arange(w.n + 1) * SIM_DT
        return [np.interp(st, grid, q[:, ci]) - sq for ci, (st, sq) in zip(self.idx, w.state)]

    def residuals(self, p: Params, windows: Sequence[int]) -> list[np.ndarray]:
        """Per fitted joint, the errors of the given windows (indices; repeats count twice)."""
        per_joint: list[list[np.ndarray]] = [[] for _ in self.fitted]
        for wi in windows:
            w = self.windows[wi]
            for j, e in enumerate(self.errors(w, self.simulate(w, p))):
                per_joint[j].append(e)
        return [np.concatenate(e) for e in per_joint]


def rms(res: Sequence[np.ndarray]) -> np.ndarray:
    return np.array([float(np.sqrt(np.mean(r ** 2))) if r.size else float("nan") for r in res])


def fit_latency(model: Model, p: Params, windows: Sequence[int], candidates: Sequence[int]) -> Params:
    """Each joint's latency: the candidate (physics steps, the same for every joint in one replay)
    with the least squared error of that joint, the gains held."""
    sse = []
    for c in candidates:
        trial = p.copy()
        trial.latency = np.full_like(p.latency, c)
        sse.append([float(np.sum(r ** 2)) for r in model.residuals(trial, windows)])
    best = np.asarray(candidates)[np.argmin(np.asarray(sse), axis=0)]
    out = p.copy()
    out.latency = best.astype(float)
    return out


def polish(model: Model, p: Params, windows: Sequence[int], max_latency: float,
           max_nfev: int = 40, hold_level: bool = False) -> tuple[Params, float]:
    """Latencies and gain scales together by ``least_squares`` from ``p`` (the grids' answer): one
    latency per joint, one (stiffness, damping) pair per gain group (``model.groups``: the arm's
    joints share one, as the env's ``transfer.stiffness_scale`` scales them all; the gripper has
    its own). Latency and gains are fitted together because a wrong latency is partly made up
    for by a wrong damping/stiffness ratio. ``diff_step`` is relative to each value: 5 % of a
    gain (smaller steps read the contacts' and force limits' small-scale roughness as the slope
    and stall: measured on the Panda), 2 % of a latency. The Jacobian's sparsity says a joint's error depends on
    its own latency and its group's gains (coupling through the arm's inertia is second order),
    so one Jacobian costs 3 replays whatever the joint count. ``hold_level``: each group's gain
    level (the geometric mean of its stiffness and damping scales) stays at ``p``'s, only the
    latencies and the damping/stiffness ratio move (``level_profile``)."""
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix

    g, nj = model.groups, len(model.fitted)
    ng = int(g.max()) + 1
    sizes = [r.size for r in model.residuals(p, windows)]

    first = [int(np.nonzero(g == k)[0][0]) for k in range(ng)]
    level2 = p.ks[first] * p.kd[first]  # each group's level, squared
    n_gain = ng if hold_level else 2 * ng

    def unpack(x: np.ndarray) -> Params:
        ks = x[nj:nj + ng]
        kd = level2 / ks if hold_level else x[nj + ng:]
        return Params(x[:nj], ks[g], kd[g])

    def fun(x: np.ndarray) -> np.ndarray:
        return np.concatenate(model.residuals(unpack(x), windows))

    sparsity = lil_matrix((sum(sizes), nj + n_gain), dtype=int)
    row = 0
    for j, s in enumerate(sizes):
        sparsity[row:row + s, [j, nj + g[j]] + ([] if hold_level else [nj + ng + g[j]])] = 1
        row += s
    if hold_level:  # the damping that follows from the stiffness stays within the bounds too
        k_lo = np.maximum(GAIN_BOUNDS[0], level2 / GAIN_BOUNDS[1])
        k_hi = np.minimum(GAIN_BOUNDS[1], level2 / GAIN_BOUNDS[0])
    else:
        k_lo, k_hi = np.full(2 * ng, GAIN_BOUNDS[0]), np.full(2 * ng, GAIN_BOUNDS[1])
    lo = np.r_[np.zeros(nj), k_lo]
    hi = np.r_[np.full(nj, max_latency), k_hi]
    # a latency of exactly 0 would get a zero relative step: start at least a quarter step late
    gains = p.ks[first] if hold_level else np.r_[p.ks[first], p.kd[first]]
    x0 = np.clip(np.r_[np.maximum(p.latency, 0.25), gains], lo + 1e-3, hi - 1e-3)
    step = np.r_[np.full(nj, 0.02), np.full(n_gain, 0.05)]
    sol = least_squares(fun, x0, jac="2-point", jac_sparsity=sparsity, bounds=(lo, hi), diff_step=step,
                        max_nfev=max_nfev, xtol=1e-6, ftol=1e-8)
    return unpack(sol.x), float(sol.cost)


GAIN_GRID = tuple(np.geomspace(0.5, 2.0, 5))  # the coarse search's stiffness and damping scales


def fit_gain_grid(model: Model, p: Params, windows: Sequence[int], grid: Sequence[float] = GAIN_GRID,
                  starts: int = 1) -> list[Params]:
    """Each gain group's (stiffness, damping) scales: the ``starts`` grid points (every group at
    one in each replay) with the least squared error of the group's joints, best first, latency
    held. Why a grid before ``least_squares``: contacts (the fingers meeting) and force limits
    make the error surface rough, and a local method started at the nominal gains stops in the
    first dip."""
    g = model.groups
    ng = int(g.max()) + 1
    pairs = [(a, b) for a in grid for b in grid]
    sse = []
    for a, b in pairs:
        r = model.residuals(Params(p.latency, np.full(g.size, a), np.full(g.size, b)), windows)
        per_joint = np.array([float(np.sum(x ** 2)) for x in r])
        sse.append([per_joint[g == k].sum() for k in range(ng)])
    order = np.argsort(np.asarray(sse), axis=0)
    out = []
    for rank in order[:starts]:
        out.append(Params(p.latency.copy(), np.array([pairs[i][0] for i in rank])[g],
                          np.array([pairs[i][1] for i in rank])[g]))
    return out


def _near(candidates: Sequence[int], latency: np.ndarray, k: int) -> list[int]:
    lo, hi = int(round(latency.min())) - k, int(round(latency.max())) + k
    return [c for c in candidates if lo <= c <= hi]


def fit(model: Model, windows: Sequence[int], candidates: Sequence[int], start: Params | None = None,
        starts: int = 3) -> Params:
    """Latency grid at the nominal gains in whole control steps, gain grid at those latencies;
    from each of its ``starts`` best points a latency grid in physics steps around each joint's
    best with those gains (at the nominal gains it would make up for their lag) and
    :func:`polish` of both together; the least-cost polish wins. ``start`` (a previous fit, for
    the bootstrap) skips the grids."""
    nj = len(model.fitted)
    if start is not None:
        return polish(model, start, windows, float(max(candidates)))[0]
    p = Params(np.zeros(nj), np.ones(nj), np.ones(nj))
    p = fit_latency(model, p, windows, list(candidates)[::STEPS_PER_CONTROL])
    fits = []
    for q in fit_gain_grid(model, p, windows, starts=starts):
        q = fit_latency(model, q, windows, _near(candidates, q.latency, STEPS_PER_CONTROL // 2))
        fits.append(polish(model, q, windows, float(max(candidates))))
    return min(fits, key=lambda f: f[1])[0]


# The gain levels (x the fit's) the error is profiled at: the level a log pins down least.
PROFILE_LEVELS = (0.5, 0.6, 0.7, 0.8, 0.9, 1.12, 1.25, 1.4, 1.6, 2.0)
# Levels whose least squared error is within this fraction of the fit's fit the log as well. Why
# not a chi-square bound: one window's residuals are strongly correlated (the state follows from
# the commands), so counting samples as independent would overstate what a log says.
LEVEL_TOLERANCE = 0.01


def level_profile(model: Model, p: Params, windows: Sequence[int], max_latency: float,
                  factors: Sequence[float] = PROFILE_LEVELS) -> list[tuple[float, Params, np.ndarray]]:
    """The error's profile along the gains' level: for each factor, every group's stiffness and
    damping times it and then the latencies and the damping/stiffness ratio fitted again at that
    level (``polish(hold_level=True)``); (factor, that fit, the squared error of each group's
    joints). Why: a log pins down the ratio (the drive's time constant), but the level shows only
    where the force limit saturates, so on a log with few such moves the error is nearly flat
    along it, the fit can stop anywhere on that floor or in a dip beside it (a wrong latency made up
    for by wrong gains), and the bootstrap, whose refits start at the fit, shows neither."""
    g = model.groups
    ng = int(g.max()) + 1
    out = []
    for f in factors:
        q, _ = polish(model, Params(p.latency.copy(), p.ks * f, p.kd * f), windows, max_latency,
                      max_nfev=20, hold_level=True)
        per_joint = np.array([float(np.sum(x ** 2)) for x in model.residuals(q, windows)])
        out.append((float(f), q, np.array([per_joint[g == k].sum() for k in range(ng)])))
    return out


def _crossing(f: np.ndarray, c: np.ndarray, limit: float) -> float:
    """Where the error ``c`` (over factors ``f``, from the fit outwards; ``c[0]`` within ``limit``)
    first passes ``limit``, interpolated in log factor; the last factor if it never does."""
    for i in range(1, len(f)):
        if c[i] > limit:
            t = (limit - c[i - 1]) / (c[i] - c[i - 1])
            return float(np.exp(np.log(f[i - 1]) + t * (np.log(f[i]) - np.log(f[i - 1]))))
    return float(f[-1])


def level_range(model: Model, p: Params, profile: list[tuple[float, Params, np.ndarray]],
                windows: Sequence[int], tol: float = LEVEL_TOLERANCE) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, the (low, high) factor on its group's gain level (x ``p``'s) over which the
    profile's error stays within ``tol`` of ``p``'s: the level the log allows (at the profiled
    factors' ends, the range may go on)."""
    g = model.groups
    per_joint = np.array([float(np.sum(x ** 2)) for x in model.residuals(p, windows)])
    fs = np.array([f for f, _, _ in profile])
    costs = np.array([c for _, _, c in profile])
    below, above = fs < 1, fs > 1
    lo, hi = np.ones(costs.shape[1]), np.ones(costs.shape[1])
    for k in range(costs.shape[1]):
        base = float(per_joint[g == k].sum())
        limit = (1 + tol) * base
        lo[k] = _crossing(np.r_[1.0, fs[below][::-1]], np.r_[base, costs[below, k][::-1]], limit)
        hi[k] = _crossing(np.r_[1.0, fs[above]], np.r_[base, costs[above, k]], limit)
    return lo[g], hi[g]


def refine_along_level(model: Model, p: Params, windows: Sequence[int],
                       max_latency: float) -> tuple[Params, list[tuple[float, Params, np.ndarray]]]:
    """The fit and its level profile; when a profiled level fits better than the fit, the free
    polish from there and the profile around that."""
    profile = level_profile(model, p, windows, max_latency)
    cost = float(sum(np.sum(x ** 2) for x in model.residuals(p, windows)))
    f, q, c = min(profile, key=lambda r: r[2].sum())
    if c.sum() < cost * (1 - 1e-3):
        q, _ = polish(model, q, windows, max_latency)
        if float(sum(np.sum(x ** 2) for x in model.residuals(q, windows))) < cost:
            return q, level_profile(model, q, windows, max_latency)
    return p, profile


# ------------------------------------------------------------------------------ the whole run
@dataclass
class SysIdResult:
    robot: str
    joints: list[str]
    latency_s: np.ndarray
    stiffness_scale: np.ndarray
    damping_scale: np.ndarray
    latency_s_std: np.ndarray
    stiffness_scale_std: np.ndarray
    damping_scale_std: np.ndarray
    rms_before: np.ndarray
    rms_after: np.ndarray
    windows: int
    log_seconds: float
    fit_seconds: float
    rollouts: int
    gripper: list[str] = field(default_factory=list)
    # per joint, the factor range on both gains (ratio held) that fits the log as well (level_range)
    level_low: np.ndarray | None = None
    level_high: np.ndarray | None = None

    @property
    def latency_steps(self) -> np.ndarray:
        """Latency in whole 20 Hz control steps (the env's ``transfer.action_latency`` unit)."""
        return np.round(self.latency_s / CONTROL_DT).astype(int)

    def arm_mask(self) -> np.ndarray:
        return np.array([n not in self.gripper for n in self.joints])

    def to_dict(self) -> dict[str, Any]:
        rows = {}
        for i, n in enumerate(self.joints):
            rows[n] = {"latency_s": float(self.latency_s[i]), "latency_s_std": float(self.latency_s_std[i]),
                       "latency_steps": int(self.latency_steps[i]),
                       "stiffness_scale": float(self.stiffness_scale[i]),
                       "stiffness_scale_std": float(self.stiffness_scale_std[i]),
                       "damping_scale": float(self.damping_scale[i]),
                       "damping_scale_std": float(self.damping_scale_std[i]),
                       "rms_before_rad": float(self.rms_before[i]), "rms_after_rad": float(self.rms_after[i]),
                       "gripper": n in self.gripper}
            if self.level_low is not None:
                rows[n]["gain_level_range"] = [float(self.level_low[i]), float(self.level_high[i])]
        return {"robot": self.robot, "joints": rows, "windows": self.windows, "log_seconds": self.log_seconds,
                "fit_seconds": self.fit_seconds, "rollouts": self.rollouts}

    def _level(self, i: int) -> str:
        if self.level_low is None:
            return "-"
        lo, hi = self.level_low[i], self.level_high[i]
        # at the searched factors' ends the range may go on
        return f"x{'≤' if lo <= PROFILE_LEVELS[0] else ''}{lo:.2f} .. x{'≥' if hi >= PROFILE_LEVELS[-1] else ''}{hi:.2f}"

    def table(self) -> str:
        head = ("| joint | latency s | steps (20 Hz) | stiffness x | damping x | gain level fitting as well | "
                "RMS before rad | RMS after rad |\n|---|---|---|---|---|---|---|---|")
        lines = [head]
        for i, n in enumerate(self.joints):
            lines.append(f"| {n}{' (gripper)' if n in self.gripper else ''} | {self.latency_s[i]:.3f} ± "
                         f"{self.latency_s_std[i]:.3f} | {self.latency_steps[i]} | {self.stiffness_scale[i]:.3f} ± "
                         f"{self.stiffness_scale_std[i]:.3f} | {self.damping_scale[i]:.3f} ± "
                         f"{self.damping_scale_std[i]:.3f} | {self._level(i)} | {self.rms_before[i]:.4f} | "
                         f"{self.rms_after[i]:.4f} |")
        return "\n".join(lines)


def fitted_joints(logs: Sequence[JointLog], rep: Replayer) -> list[str]:
    """The arm and driven gripper joints that every log both commands and states."""
    wanted = rep.arm + rep.gripper[:1]
    names = [n for n in wanted if all(n in lg.commands and n in lg.states for lg in logs)]
    if not names:
        have = sorted({n for lg in logs for n in lg.commands} & {n for lg in logs for n in lg.states})
        raise S2RError(f"No joint of {rep.robot} ({', '.join(wanted)}) has both commands and states in every log "
                       f"(joints with both: {', '.join(have) or 'none'}). Map the log's joint names to s2r's with "
                       "joint_names in --map.")
    return names


def identify(paths: Sequence[str | os.PathLike], robot: str, jmap: JointMap | None = None, *,
             window_s: float = 4.0, gap_s: float = 0.25, max_latency_s: float = 0.5, bootstrap: int = 10,
             per_joint_gains: bool = False, seed: int = 0, rep: Replayer | None = None) -> tuple[SysIdResult, Model, Params]:
    """Fit ``robot``'s simulated arm to the logs: (result, the model with its windows, the fit)."""
    t_start = time.perf_counter()
    arm, gripper = robot_joints(robot)
    logs = [read_joint_log(p, arm + gripper, jmap) for p in paths]  # bad logs are refused before the simulator starts
    own = rep is None
    rep = rep or Replayer(robot)
    try:
        fitted = fitted_joints(logs, rep)
        windows = make_windows(logs, rep, fitted, window_s, gap_s)
        model = Model(rep, fitted, windows, per_joint_gains)
        nj, all_w = len(fitted), list(range(len(windows)))
        candidates = list(range(int(round(max_latency_s * SIM_FREQ)) + 1))
        nominal = Params(np.zeros(nj), np.ones(nj), np.ones(nj))
        before = rms(model.residuals(nominal, all_w))
        best, profile = refine_along_level(model, fit(model, all_w, candidates), all_w, float(max(candidates)))
        after = rms(model.residuals(best, all_w))
        level_low, level_high = level_range(model, best, profile, all_w)
        rng = np.random.default_rng(seed)
        reps = [fit(model, list(rng.integers(0, len(windows), len(windows))), candidates, start=best)
                for _ in range(bootstrap)]

        def std(get) -> np.ndarray:
            return np.std([get(r) for r in reps], axis=0) if len(reps) > 1 else np.full(nj, float("nan"))

        res = SysIdResult(
            robot, fitted, best.latency * SIM_DT, best.ks, best.kd,
            std(lambda r: r.latency * SIM_DT), std(lambda r: r.ks), std(lambda r: r.kd), before, after,
            len(windows), float(sum(w.n for w in windows) * SIM_DT), time.perf_counter() - t_start,
            model.rollouts, [n for n in fitted if n in rep.gripper], level_low, level_high)
        return res, model, best
    finally:
        if own:
            rep.close()


def plot(model: Model, fit_p: Params, path: str | os.PathLike, seconds: float = 8.0) -> Path:
    """PNG of the logged vs simulated (nominal and fitted) joint positions over the first windows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nj = len(model.fitted)
    nominal = Params(np.zeros(nj), np.ones(nj), np.ones(nj))
    fig, axes = plt.subplots(nj, 1, figsize=(10, 1.8 * nj), sharex=True, squeeze=False)
    shown = 0.0
    for wi, w in enumerate(model.windows):
        if shown >= seconds:
            break
        grid = w.t0 + np.arange(w.n + 1) * SIM_DT
        q_nom, q_fit = model.simulate(w, nominal), model.simulate(w, fit_p)
        for j, ax in enumerate(axes[:, 0]):
            ci = model.idx[j]
            st, sq = w.state[j]
            ct, cq = w.cmd[j]
            keep = (ct >= 0) & (ct <= w.n * SIM_DT)
            first = wi == 0
            ax.step(w.t0 + ct[keep], cq[keep], where="post", color="0.7", lw=0.8, label="command" if first else None)
            ax.plot(w.t0 + st, sq, ".", ms=2, color="k", label="logged" if first else None)
            ax.plot(grid, q_nom[:, ci], color="tab:red", lw=0.8, label="sim nominal" if first else None)
            ax.plot(grid, q_fit[:, ci], color="tab:blue", lw=1.0, label="sim fitted" if first else None)
            ax.set_ylabel(model.fitted[j], fontsize=7)
        shown += w.n * SIM_DT
    axes[0, 0].legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1, 0].set_xlabel("log time (s)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------------ known-answer logs
@dataclass(frozen=True)
class Truth:
    """What a known-answer log is recorded with: latency in 20 Hz control steps (the env's
    ``transfer.action_latency``), drive stiffness/damping scales, position noise std (rad|m)."""

    latency_steps: int = 2
    stiffness_scale: float = 0.7
    damping_scale: float = 1.3
    noise: float = 0.001


def excitation(rest: np.ndarray, lower: np.ndarray, upper: np.ndarray, seconds: float, rate: float,
               rng: np.random.Generator, amplitude: float = 0.3) -> np.ndarray:
    """[n, J] joint targets at ``rate`` Hz: a sum of three sines per joint (0.1-0.8 Hz) plus a
    random step every second or so, inside the joint limits. Steps show the drive's response,
    the sines its tracking lag."""
    n = int(seconds * rate)
    t = np.arange(n) / rate
    J = rest.size
    freq = rng.uniform(0.1, 0.8, (3, J))
    phase = rng.uniform(0, 2 * np.pi, (3, J))
    x = sum(np.sin(2 * np.pi * freq[i] * t[:, None] + phase[i]) for i in range(3)) * (amplitude / 3)
    steps = step_levels(n, J, rate, rng, amplitude)
    ramp = np.clip(t / 1.0, 0.0, 1.0)[:, None]  # from the rest pose, as an arm starts from where it stands
    q = rest + ramp * (x + steps)
    margin = 0.05 * (upper - lower)
    return np.clip(q, lower + margin, upper - margin)


def step_levels(n: int, J: int, rate: float, rng: np.random.Generator, amplitude: float) -> np.ndarray:
    """[n, J] piecewise-constant offsets within ±``amplitude``: about one jump a second per joint,
    each of 0.08-0.2 rad, past F/k of every s2r drive, so the force limit saturates and the
    velocity it allows, (k e - F) / d, pins the gains' level and not only their ratio. A jump that
    would leave the band goes the other way, so every jump keeps its size (a clipped random walk
    sticks at the band's edge and its jumps there vanish, the more so the longer the log)."""
    size = rng.uniform(0.08, 0.2, (n, J)) * rng.choice([-1.0, 1.0], (n, J))
    jumps = rng.random((n, J)) < 1.0 / rate
    level = np.zeros(J)
    out = np.empty((n, J))
    for k in range(n):
        s = np.where(jumps[k], size[k], 0.0)
        s = np.where(np.abs(level + s) > amplitude, -s, s)
        level = level + s
        out[k] = level
    return out


def record_known_log(path: str | os.PathLike, robot: str, truth: Truth = Truth(), seconds: float = 12.0,
                     seed: int = 0, command_type: str = JOINT_STATE, command_hz: float = 10.0,
                     state_hz: float = 100.0, gripper: bool = True) -> Path:
    """Run ``robot``'s simulated arm in the sandbox env (``pd_joint_pos``, physics at 100 Hz)
    with its drives scaled by ``truth`` and commands delayed by ``truth.latency_steps`` control
    steps the way the env delays actions (``TransferState``), and write an MCAP log of its
    commands (``command_hz``, arm joints + the driven finger joint in metres) and noisy states
    (``state_hz``, every joint, with velocities)."""
    import gymnasium as gym

    import s2r.robots.sandbox as sandbox
    from s2r.domain_rand.transfer import TransferConfig, TransferState
    from s2r.robots import get_robot

    rng = np.random.default_rng(seed)
    # one env step per physics step, so states can be read at 100 Hz; the command is held (and
    # delayed) in whole 20 Hz control steps as in the tasks
    env = gym.make(sandbox.ENV_ID, robot_uids=get_robot(robot).agent_uid, control_mode="pd_joint_pos",
                   with_cube=False, with_table=False, obs_mode="none", render_mode=None, sim_backend="physx_cpu",
                   sim_config=dict(sim_freq=SIM_FREQ, control_freq=SIM_FREQ))
    try:
        env.reset(seed=seed)
        u = env.unwrapped
        agent = u.agent
        for j in agent.robot.active_joints:
            o = j._objs[0]
            j.set_drive_properties(o.stiffness * truth.stiffness_scale, o.damping * truth.damping_scale,
                                   o.force_limit)
        arm, grip = robot_joints(robot)
        names = [j.name for j in agent.robot.active_joints]
        space = u.single_action_space
        lim = np.asarray(agent.robot.get_qlimits()[0].cpu().numpy(), dtype=np.float64)
        rest = np.asarray(get_robot(robot).rest_qpos, dtype=np.float64)
        arm_idx = [names.index(n) for n in arm]
        cmds = excitation(rest[arm_idx], lim[arm_idx, 0], lim[arm_idx, 1], seconds, command_hz, rng)
        grip_cmd = np.where((np.arange(len(cmds)) // int(1.5 * command_hz)) % 2 == 0, 1.0, -1.0)
        g_lo, g_hi = float(agent.gripper_closed), float(agent.gripper_open)
        state = TransferState(TransferConfig(actuation=True))
        state.begin_episode({}, seed)
        state.values.update({"transfer.action_latency": int(truth.latency_steps), "transfer.action_noise": 0.0})
        w = JointLogWriter(path, command_type=command_type)
        cmd_names = arm + (grip[:1] if gripper else [])
        steps = int(seconds * SIM_FREQ)
        per_cmd, per_state = round(SIM_FREQ / command_hz), round(SIM_FREQ / state_hz)
        t_base = 1_000_000_000  # logs start at 1 s: stamps of zero read as unset in some tools
        action = None
        for k in range(steps):
            t_ns = t_base + k * 10_000_000
            m = min(k // per_cmd, len(cmds) - 1)
            a = np.r_[cmds[m], grip_cmd[m] if gripper else 1.0].astype(np.float32)
            if k % per_cmd == 0:
                g_m = g_lo + (a[-1] + 1) / 2 * (g_hi - g_lo)
                w.command(t_ns, cmd_names, list(cmds[m]) + ([g_m] if gripper else []))
            if k % STEPS_PER_CONTROL == 0:
                action = state.action(a, space)
            env.step(action)
            if (k + 1) % per_state == 0:
                q = agent.robot.get_qpos()[0].cpu().numpy().astype(np.float64)
                v = agent.robot.get_qvel()[0].cpu().numpy().astype(np.float64)
                w.state(t_ns + 10_000_000, names, q + rng.normal(0, truth.noise, q.shape),
                        v + rng.normal(0, truth.noise * 10, v.shape))
        w.close()
    finally:
        env.close()
    return Path(path)
