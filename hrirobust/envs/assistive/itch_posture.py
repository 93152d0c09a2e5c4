"""The presenting posture of `hrirobust/ItchScratching-v0` (`human_start="present"`): where a
person with an itch on the far side of the arm would hold that arm so that a scratcher can reach
it.

Why. At the home posture the inner side of the arm (theta between about 0.3 pi and -0.7 pi the
long way round, against the body or the armrest) faces away from the robot. Co-optimised pairs
never learn to scratch there (docs/palm.md, itch D2: success 0.00-0.11 on that side, and 0.00
after five times the co-optimisation steps), because the human would first have to turn the arm
over, which no early reward rewards. A co-optimised human of the thesis' D2 ("itch anywhere on
the arms", §5.4) is one that has found such a posture; `human_start="present"` starts the
episode in it instead, so co-optimisation starts where the itch can be reached.

What. `presenting_posture(s, theta)` gives the human's 10 joint angles (`itch.HUMAN_JOINTS`):
the home posture where the itch already faces the tool's home position (the cosine between the
skin normal at the itch and the direction to the tool is at least `KEEP_FACING`), else the
posture of the shoulder (x, y, z), elbow and forearm roll, within their ranges (pecs and wrist at
home), that maximises

    min(facing, FACING_CAP) - MOVE_WEIGHT * |q - q_home| - REACH_WEIGHT * (distance outside REACH)

over postures where no arm geom penetrates anything else (body, chair, robot) by more than
`PENETRATION`: a seeded random search (`CANDIDATES` draws round home, then `REFINE` round the
best), deterministic per cell. Itches are binned to a grid (`S_STEP` of s, `THETA_STEP` of theta)
and the posture computed once per cell and process (`functools.lru_cache`); the itch itself
keeps its exact place. About 15-60 ms per cell on one core.
"""

from __future__ import annotations

import functools
import math

import mujoco
import numpy as np

from hrirobust.envs.assistive.core import private_scene
from hrirobust.envs.assistive.itch_geometry import HUMAN_JOINTS, itch_local

KEEP_FACING = 0.3
FACING_CAP = 0.8
MOVE_WEIGHT = 0.05
REACH = (0.12, 0.45)
REACH_WEIGHT = 2.0
PENETRATION = 0.002
CANDIDATES = 600
REFINE = 300
S_STEP = 0.05
THETA_STEP = math.pi / 12
MOVED = ("right_shoulder_x", "right_shoulder_y", "right_shoulder_z", "right_elbow", "right_forearm_roll")


def _build(m, d):
    ids = [m.joint(n).id for n in HUMAN_JOINTS]
    lo, hi = m.jnt_range[ids].T.copy()
    arm_bodies = [m.body(b).id for b in ("right_upper_arm", "right_forearm", "right_hand")]
    return dict(m=m, d=d, home=d.qpos.copy(), qadr=np.array([m.joint(n).qposadr[0] for n in HUMAN_JOINTS]),
                lo=lo, hi=hi, moved=np.isin(np.array(HUMAN_JOINTS), MOVED),
                limbs=np.array([m.body("right_upper_arm").id, m.body("right_forearm").id]),
                arm=np.isin(m.geom_bodyid, arm_bodies), tool=d.site_xpos[m.site("tool_tip").id].copy())


def _scene():
    """This thread's itch scene and what the search reads of it (see `_build`)."""
    return private_scene("scene_itch.xml", _build)


def _facing(k, q: np.ndarray, limb: int, pt: np.ndarray, theta: float) -> tuple[float, float]:
    """(cosine between the skin normal at the itch and the direction to the tool, distance) at q."""
    m, d = k["m"], k["d"]
    d.qpos[:] = k["home"]
    d.qpos[k["qadr"]] = q
    mujoco.mj_kinematics(m, d)
    b = k["limbs"][limb]
    rot = d.xmat[b].reshape(3, 3)
    p = d.xpos[b] + rot @ pt
    n = rot @ np.array([math.cos(theta), math.sin(theta), 0.0])
    v = k["tool"] - p
    dist = float(np.linalg.norm(v))
    return float(n @ v) / max(dist, 1e-9), dist


def _penetrates(k, q: np.ndarray) -> bool:
    """Whether an arm geom penetrates a geom that is not the arm by more than PENETRATION at q."""
    m, d = k["m"], k["d"]
    d.qpos[:] = k["home"]
    d.qpos[k["qadr"]] = q
    mujoco.mj_forward(m, d)
    arm = k["arm"]
    for c in d.contact[: d.ncon]:
        if arm[c.geom1] != arm[c.geom2] and c.dist < -PENETRATION:
            return True
    return False


def _value(k, q, limb, pt, theta) -> float:
    facing, dist = _facing(k, q, limb, pt, theta)
    reach = max(0.0, REACH[0] - dist) + max(0.0, dist - REACH[1])
    move = float(np.linalg.norm(q - k["home"][k["qadr"]]))
    return min(facing, FACING_CAP) - MOVE_WEIGHT * move - REACH_WEIGHT * reach


def cell(s: float, theta: float) -> tuple[int, int]:
    """The grid cell of an itch: (round(s / S_STEP), round(theta / THETA_STEP) wrapped)."""
    n_theta = int(round(2 * math.pi / THETA_STEP))
    return int(round(float(s) / S_STEP)), int(round(float(theta) / THETA_STEP)) % n_theta


@functools.lru_cache(maxsize=1024)
def _posture_of_cell(si: int, ti: int) -> tuple[float, ...]:
    k = _scene()
    s = min(max(si * S_STEP, 0.0), 1.0)
    theta = math.remainder(ti * THETA_STEP, 2 * math.pi)
    limb, pt = itch_local(np.array([s]), np.array([theta]))
    limb, pt = int(limb[0]), pt[0]
    home = k["home"][k["qadr"]].copy()
    if _facing(k, home, limb, pt, theta)[0] >= KEEP_FACING:
        return tuple(home)
    rng = np.random.default_rng([si, ti])
    lo, hi, moved = k["lo"], k["hi"], k["moved"]
    span = (hi - lo) * moved
    draws = np.clip(home + rng.uniform(-0.5, 0.5, (CANDIDATES, len(home))) * span, lo, hi)
    values = np.array([_value(k, q, limb, pt, theta) for q in draws])
    best, best_v = home, -np.inf
    for i in np.argsort(-values)[:20]:  # the best draws that do not penetrate
        if not _penetrates(k, draws[i]):
            best, best_v = draws[i], values[i]
            break
    for j in range(REFINE):
        q = np.clip(best + rng.normal(0.0, 0.15 if j < REFINE // 2 else 0.05, len(home)) * moved, lo, hi)
        v = _value(k, q, limb, pt, theta)
        if v > best_v and not _penetrates(k, q):
            best, best_v = q, v
    return tuple(float(x) for x in best)


def presenting_posture(s: float, theta: float) -> np.ndarray:
    """(10,) the human's joint angles that present the itch at (s, theta) (module docstring)."""
    return np.array(_posture_of_cell(*cell(s, theta)))


def facing(s: float, theta: float, q: np.ndarray | None = None) -> float:
    """The cosine between the itch's skin normal and the direction to the tool's home position, at
    the human posture q (default home): > 0 where the itch faces the robot."""
    k = _scene()
    limb, pt = itch_local(np.array([s]), np.array([theta]))
    q = k["home"][k["qadr"]] if q is None else np.asarray(q, float)
    return _facing(k, q, int(limb[0]), pt[0], float(theta))[0]
