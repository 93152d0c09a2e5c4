"""The driving world as pure torch functions over a leading batch dimension.

The ego car starts in the middle of a three-lane road and should merge into the leftmost lane;
two human cars drive straight at constant speed and two traffic cones stand still. The road
runs along +y; x is lateral (negative is left). An *environment* is the initial placement of
the two cars and two cones, a tensor `env` of shape (batch, 8):

    env[:, 0:2] car 0 (x, y)   env[:, 2:4] car 1 (x, y)   env[:, 4:6] cone 0   env[:, 6:8] cone 1

A *state* is a tensor (batch, 12): the ego car (x, y, heading, v) then the four positions
above at the current time. A control is (batch, 2): (steer, accel).

    state = initial(env); state = step(state, u); phi = features(state, u)

`features(next_state, u)` are the six features of thesis Table 4.1 for the step that reached
`next_state` with control `u`; `violations` are the seven checks of Table 4.2.
"""

from __future__ import annotations

import math

import torch

# --- world (thesis §4.3; the constants of the authors' rdb code) ----------
DT = 0.25
FRICTION = 0.1
LANE_WIDTH = 0.13
LANES = (-LANE_WIDTH, 0.0, LANE_WIDTH)
GOAL_LANE = -LANE_WIDTH  # leftmost
WRONG_LANE = LANE_WIDTH  # merging the other way, into the rightmost lane
FENCES = (-1.5 * LANE_WIDTH, 1.5 * LANE_WIDTH)
EGO_SPEED = 0.7
GOAL_SPEED = 0.8
CAR_SPEED = 0.5
MAX_SPEED = 0.9
MIN_SPEED = 0.1  # "underspeed": stopping or backing up
STEER_BOUND = 0.3
THROTTLE_BOUND = 0.5
BRAKE_BOUND = 0.4
U_LOW = (-STEER_BOUND, -BRAKE_BOUND)
U_HIGH = (STEER_BOUND, THROTTLE_BOUND)
COMFORT = 0.8  # "uncomfortable": a control above this fraction of its bound
D_MIN_CAR = 0.1  # collision distance
D_MIN_CONE = 0.07
HEADING = math.pi / 2

# Feature shapes and caps of the authors' code (rdb-cl rdb/envs/drive2d/worlds/week6.py and
# core/feature.py): the features are *unnormalised Gaussian densities* (peak 1/((2 pi)^(d/2)
# prod sigma)), a fence and a speed term in road units, at which scale the designer's
# rationality beta = 0.1 is informative and the true weights w* were tuned.
CAR_LENGTH = 0.16
CAR_WIDTH = 0.075
CAR_SIGMA = (CAR_WIDTH / 2, CAR_LENGTH)  # (0.0375, 0.16)
CONE_SIGMA = (CAR_WIDTH / 2, 2 * CAR_LENGTH)  # (0.0375, 0.32)
LANE_SIGMA = CAR_LENGTH  # a 1-D density of the lateral distance to the goal-lane centre
# rdb-cl puts the fences one lane outside the outer lanes (x = +-2 w) and measures how far the
# car is past a "crash line" half a lane plus half a car plus w/8 inside them
FENCE_LINE = 2 * LANE_WIDTH - ((LANE_WIDTH + CAR_WIDTH) / 2 + LANE_WIDTH / 8)  # 0.14125
FENCE_CAP = 3 * LANE_WIDTH  # fence_const 3 lane widths
SPEED_CAP = 5.0 * (MAX_SPEED - GOAL_SPEED)  # speed_const 5: (v - v_goal) capped above at 0.5
CONTROL_CAPS = (3 * STEER_BOUND, 3 * THROTTLE_BOUND)  # ctrl_const 3, applied to |u|

FEATURES = ("speed", "control", "lane", "car", "obstacle", "fence")
VIOLATIONS = ("overspeed", "underspeed", "uncomfortable", "collision", "crash_object",
              "offtrack", "wrong_lane")
TRUE_WEIGHTS = {"speed": 2.5, "control": 2.0, "lane": 1.25, "car": 1.0, "obstacle": 1.125,
                "fence": 2.675}
ENV_DIM = 8
STATE_DIM = 12
CONTROL_DIM = 2


def true_weights(names=FEATURES) -> torch.Tensor:
    """w* of the original experiments as a (len(names),) tensor."""
    return torch.tensor([TRUE_WEIGHTS[n] for n in names])


def initial(env: torch.Tensor) -> torch.Tensor:
    """(batch, 12) start state of each environment (batch, 8): the ego car at the origin."""
    b = env.shape[0]
    ego = env.new_tensor([0.0, 0.0, HEADING, EGO_SPEED]).expand(b, 4)
    return torch.cat([ego, env], dim=1)


def step(state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """One Euler step of DT: the ego car follows d/dt (x, y, heading, v) = (v cos h, v sin h,
    v * steer, accel - friction * v); human cars move along +y at CAR_SPEED; cones stay."""
    x, y, h, v = state[:, 0], state[:, 1], state[:, 2], state[:, 3]
    steer, acc = u[:, 0], u[:, 1]
    ego = torch.stack([x + DT * v * torch.cos(h), y + DT * v * torch.sin(h),
                       h + DT * v * steer, v + DT * (acc - FRICTION * v)], dim=1)
    dy = DT * CAR_SPEED
    cars = state[:, 4:8] + state.new_tensor([0.0, dy, 0.0, dy])
    return torch.cat([ego, cars, state[:, 8:12]], dim=1)


_NORM2 = 1.0 / (2 * math.pi)
_NORM1 = 1.0 / math.sqrt(2 * math.pi)


def feature_terms(x, y, v, steer, acc, cars, cones):
    """Every feature with its derivatives, written once for `features` and the planner's adjoint.

    Args:
        x, y, v: (batch,) ego position and speed after the step; steer, acc: (batch,) the control.
        cars, cones: [(cx, cy), ...] (batch,) positions of the human cars and the cones.

    Returns:
        Per feature, in FEATURES order: (value, d/dx, d/dy, d/dv, d/dsteer, d/daccel), a
        derivative that is identically zero given as None. Values are rewards (minus rdb-cl's
        costs): speed -min(v - v_goal, 0.5)^2; control -(min(|u|, 0.9)^2 + min(|u|, 1.5)^2)
        (= -2|u|^2 within the control bounds); lane +N(x - x_goal; 0.16); car and obstacle
        -sum_i N((x, y) - p_i; sigma) with sigma (0.0375, 0.16) and (0.0375, 0.32); fence
        -sum over the two fences of min([distance past the crash line]_+, 3 w).
    """
    d = v - GOAL_SPEED
    dc = d.clamp(max=SPEED_CAP)
    speed = (-dc * dc, None, None, -2.0 * dc * (d < SPEED_CAP).to(v.dtype), None, None)

    n2 = steer * steer + acc * acc
    a, b = CONTROL_CAPS
    ctrl_val = -(torch.minimum(n2, n2.new_tensor(a * a)) + torch.minimum(n2, n2.new_tensor(b * b)))
    active = (n2 < a * a).to(n2.dtype) + (n2 < b * b).to(n2.dtype)
    control = (ctrl_val, None, None, None, -2.0 * steer * active, -2.0 * acc * active)

    dl = x - GOAL_LANE
    g = (_NORM1 / LANE_SIGMA) * torch.exp(-0.5 * (dl / LANE_SIGMA) ** 2)
    lane = (g, -g * dl / LANE_SIGMA ** 2, None, None, None, None)

    def bumps(points, sigma):
        sx, sy = sigma
        val = gx = gy = 0.0
        for cx, cy in points:
            dx, dy = x - cx, y - cy
            bb = (_NORM2 / (sx * sy)) * torch.exp(-0.5 * ((dx / sx) ** 2 + (dy / sy) ** 2))
            val, gx, gy = val - bb, gx + bb * dx / sx ** 2, gy + bb * dy / sy ** 2
        return (val, gx, gy, None, None, None)

    left, right = -FENCE_LINE - x, x - FENCE_LINE
    fence_val = -(left.clamp(0, FENCE_CAP) + right.clamp(0, FENCE_CAP))
    fence_gx = ((left > 0) & (left < FENCE_CAP)).to(x.dtype) - ((right > 0) & (right < FENCE_CAP)).to(x.dtype)
    fence = (fence_val, fence_gx, None, None, None, None)
    return [speed, control, lane, bumps(cars, CAR_SIGMA), bumps(cones, CONE_SIGMA), fence]


def features(state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """(batch, 6) features (speed, control, lane, car, obstacle, fence) of Table 4.1 for the
    step that reached `state` with control `u`, in the forms of the authors' code
    (`feature_terms`)."""
    terms = feature_terms(state[:, 0], state[:, 1], state[:, 3], u[:, 0], u[:, 1],
                          [(state[:, 4], state[:, 5]), (state[:, 6], state[:, 7])],
                          [(state[:, 8], state[:, 9]), (state[:, 10], state[:, 11])])
    return torch.stack([t[0] for t in terms], dim=1)


def violations(state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """(batch, 7) bool checks of Table 4.2 for the step that reached `state` with `u`:
    overspeed, underspeed, uncomfortable, collision, crash_object, offtrack, wrong_lane."""
    x, y, v = state[:, 0], state[:, 1], state[:, 3]
    acc_bound = torch.where(u[:, 1] >= 0, THROTTLE_BOUND, BRAKE_BOUND)
    effort = torch.maximum(u[:, 0].abs() / STEER_BOUND, u[:, 1].abs() / acc_bound)
    d_car = torch.minimum(torch.hypot(x - state[:, 4], y - state[:, 5]),
                          torch.hypot(x - state[:, 6], y - state[:, 7]))
    d_cone = torch.minimum(torch.hypot(x - state[:, 8], y - state[:, 9]),
                           torch.hypot(x - state[:, 10], y - state[:, 11]))
    return torch.stack([
        v > MAX_SPEED,
        v < MIN_SPEED,
        effort > COMFORT,
        d_car <= D_MIN_CAR,
        d_cone <= D_MIN_CONE,
        (x < FENCES[0]) | (x > FENCES[1]),
        (x - WRONG_LANE).abs() <= LANE_WIDTH / 2,
    ], dim=1)


def difficulty(env: torch.Tensor) -> torch.Tensor:
    """(batch,) sum over cars and cones of 1 / distance to the ego car's start (§4.3)."""
    pts = env.reshape(-1, 4, 2)
    return (1.0 / pts.norm(dim=-1).clamp(min=1e-3)).sum(dim=1)


def rollout(env: torch.Tensor, controls: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """States (batch, T+1, 12) and features (batch, T, 6) of open-loop controls (batch, T, 2)."""
    s = initial(env)
    states, feats = [s], []
    for t in range(controls.shape[1]):
        s = step(s, controls[:, t])
        states.append(s)
        feats.append(features(s, controls[:, t]))
    return torch.stack(states, 1), torch.stack(feats, 1)


def clamp_controls(u: torch.Tensor) -> torch.Tensor:
    """Controls (..., 2) clipped to their bounds."""
    lo = u.new_tensor(U_LOW)
    hi = u.new_tensor(U_HIGH)
    return torch.maximum(torch.minimum(u, hi), lo)
