"""A scripted (privileged) itch scratcher for `hrirobust/ItchScratching-v0`: a function of the
robot's full observation (30 dims, `robot_observes_target=True`; `hrirobust.rl.scripted`'s
controller "itch-scratch"), with no state between steps.

Geometry from the observation alone. The limb is the one of the two observed axis segments
(shoulder -> elbow, elbow -> wrist) whose capsule surface (radii `itch.UPPER_R`, `itch.FORE_R`)
lies nearer the target; the skin normal is the direction from the segment's closest point to the
target. The tool tip's goal each step, in that limb's cylinder coordinates about the itch (axial,
arc length round the limb, height over the skin):

* round the skin: a point on a circle of radius `CIRCLE` about the itch, `STEP_ANGLE` rad further
  round than the tip's own angle about it (the phase is read off the observation, so no clock is
  kept): about 1 cm between the contacts of consecutive steps, within the 2.5 cm scratch radius;
* height: the tip sphere (radius 0.015 m) pressed `DEPTH0 + FORCE_GAIN (FORCE_GOAL - force)` m
  into the skin (clipped to +-`DEPTH`), a proportional force regulator on the observed tool force
  (the scratch limit is 10 N), once the tip is within `APPROACH` of the itch along the skin, and
  higher the further it is (1.5 m per m, at most 8 cm): an approach from outside along the
  normal. The goal is then kept outside both capsules (near the elbow the upper arm's skin lies
  over the forearm's).

The goal, clipped to `MAX_STEP` m from the tip, becomes joint deltas by one damped least-squares
step (damping `DAMPING`) on the tool site's Jacobian, with a weak (`ROT_WEIGHT`) pull of the tool
axis towards -normal (at most `MAX_TURN` rad a step; `itch.place_tool` weights it 0.3: the
scratching works better with the orientation almost free). Kinematics come from a private
`MjModel` / `MjData` of the itch scene (compiled once per process and thread) set to the observed
joint angles; the action is clip(dq / 0.05, -1, 1) (the env's `ACTION_SCALE`, targets from the
measured angles). Cost: one `mj_kinematics` + `mj_comPos` + `mj_jacSite` and a 6x6 solve per row
and step, a Python loop over rows (about 0.1 ms per row and step).

Measured success and what limits it: docs/assistive.md (`docs/scripts/itch_scripted.py`) and
tests/test_itch_scripted.py's docstring.
"""

from __future__ import annotations

import mujoco
import numpy as np

from hrirobust.envs.assistive.core import ACTION_SCALE, private_scene
from hrirobust.envs.assistive.itch import FORE_R, UPPER_R

TIP_R = 0.015
CIRCLE = 0.01
STEP_ANGLE = 1.0
APPROACH = 0.02
DEPTH0 = 0.002
DEPTH = 0.004
FORCE_GOAL = 6.0
FORCE_GAIN = 0.0002
MAX_STEP = 0.05
MAX_TURN = 0.2
ROT_WEIGHT = 0.01
DAMPING = 1e-4
OBS_DIM = 30
ROBOT_JOINTS = tuple(f"robot_j{i}" for i in range(1, 8))


def _build(m, d):
    qadr = np.array([m.joint(n).qposadr[0] for n in ROBOT_JOINTS])
    dadr = np.array([m.joint(n).dofadr[0] for n in ROBOT_JOINTS])
    return m, d, qadr, dadr, m.site("tool_tip").id, m.body("tool").id


def _kin():
    """(model, data, qpos addresses, dof addresses, tool site id, tool body id) of this thread's itch scene."""
    return private_scene("scene_itch.xml", _build)


def _closest_on_segment(p, a, b):
    """(N, 3) closest points to p on the segments a -> b, and (N, 3) unit directions a -> b."""
    ab = b - a
    length = np.linalg.norm(ab, axis=1, keepdims=True)
    u = ab / np.maximum(length, 1e-9)
    t = np.clip(np.einsum("ni,ni->n", p - a, u)[:, None], 0.0, length)
    return a + t * u, u


def skin_frame(target, shoulder, elbow, wrist):
    """(closest axis point, normal, along-limb axis, third tangent) (N, 3) each at the itch, from
    the observed points."""
    c_up, u_up = _closest_on_segment(target, shoulder, elbow)
    c_fo, u_fo = _closest_on_segment(target, elbow, wrist)
    d_up = np.linalg.norm(target - c_up, axis=1)
    d_fo = np.linalg.norm(target - c_fo, axis=1)
    fore = (np.abs(d_fo - FORE_R) < np.abs(d_up - UPPER_R))[:, None]
    c, u = np.where(fore, c_fo, c_up), np.where(fore, u_fo, u_up)
    n = target - c
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
    return c, n, u, np.cross(n, u)


def _dot(a, b):
    return np.einsum("ni,ni->n", a, b)


def tip_goals(robot_obs):
    """(N, 3) tool tip goals and (N, 3) skin normals of the observations (see the module docstring)."""
    tool, target = robot_obs[:, 0:3], robot_obs[:, 10:13]
    sh, el, wr, force = robot_obs[:, 20:23], robot_obs[:, 23:26], robot_obs[:, 26:29], robot_obs[:, 29]
    c, n, u, v = skin_frame(target, sh, el, wr)
    radius = np.linalg.norm(target - c, axis=1)
    p = tool - c  # the tip in the limb's cylinder coordinates about the itch: axial x, arc y, height
    x = _dot(p, u)
    y = radius * np.arctan2(_dot(p, v), _dot(p, n))
    phi = np.arctan2(y, x) + STEP_ANGLE
    gx, gy = CIRCLE * np.cos(phi), CIRCLE * np.sin(phi)
    off = np.hypot(x, y)
    depth = np.clip(DEPTH0 + FORCE_GAIN * (FORCE_GOAL - force), -DEPTH, DEPTH)
    h = TIP_R - depth + np.clip(1.5 * (off - APPROACH), 0.0, 0.08)
    a = gy / radius
    radial = np.cos(a)[:, None] * n + np.sin(a)[:, None] * v
    goal = c + gx[:, None] * u + (radius + h)[:, None] * radial
    # both capsules: near the elbow one limb's skin lies over the other's, keep the goal as far out
    for a0, a1, r in ((sh, el, UPPER_R), (el, wr, FORE_R)):
        q, _ = _closest_on_segment(goal, a0, a1)
        d = np.linalg.norm(goal - q, axis=1)
        least = r + h
        out = d < least
        if out.any():
            goal[out] = q[out] + (goal[out] - q[out]) * (least[out] / np.maximum(d[out], 1e-9))[:, None]
    return goal, n


def scripted_robot_action(robot_obs: np.ndarray) -> np.ndarray:
    """Robot actions (N, 7) in [-1, 1] of the scripted scratcher for observations (N, 30)."""
    obs = np.asarray(robot_obs, dtype=np.float64).reshape(-1, OBS_DIM)
    goals, normals = tip_goals(obs)
    m, d, qadr, dadr, site, body = _kin()
    out = np.zeros((len(obs), 7))
    jp, jr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    w = np.diag([1.0, 1.0, 1.0, ROT_WEIGHT, ROT_WEIGHT, ROT_WEIGHT])
    for i in range(len(obs)):
        d.qpos[qadr] = obs[i, 13:20]
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_jacSite(m, d, jp, jr, site)
        tip = d.site_xpos[site]
        axis = d.xmat[body].reshape(3, 3)[:, 2]
        dx = goals[i] - tip
        dx *= min(1.0, MAX_STEP / max(np.linalg.norm(dx), 1e-9))
        c = np.cross(axis, -normals[i])
        angle = np.arctan2(np.linalg.norm(c), axis @ -normals[i])
        rot = c * (min(angle, MAX_TURN) / max(np.linalg.norm(c), 1e-9))
        err = w @ np.concatenate([dx, rot])
        J = w @ np.concatenate([jp[:, dadr], jr[:, dadr]])
        out[i] = J.T @ np.linalg.solve(J @ J.T + DAMPING * np.eye(6), err)
    return np.clip(out / ACTION_SCALE, -1.0, 1.0)
