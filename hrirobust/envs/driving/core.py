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

# Feature shapes: Gaussian widths (lateral, longitudinal) and scales that keep each feature
# of order one per step, as the original code normalises its features.
LANE_SIGMA = 0.6 * LANE_WIDTH
CAR_SIGMA = (0.07, 0.15)
CONE_SIGMA = (0.05, 0.08)
SPEED_SCALE = 0.4
FENCE_CAP = 3.0  # fence feature capped at 3 lane widths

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


def _bump(dx: torch.Tensor, dy: torch.Tensor, sigma: tuple[float, float]) -> torch.Tensor:
    return torch.exp(-0.5 * ((dx / sigma[0]) ** 2 + (dy / sigma[1]) ** 2))


def features(state: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """(batch, 6) features (speed, control, lane, car, obstacle, fence) of Table 4.1.

    speed -((v - v_goal)/0.4)^2; control -((steer/0.3)^2 + (accel/bound)^2)/2, capped at 3
    times the bounds; lane a Gaussian of the distance to the goal-lane centre; car and
    obstacle minus the sum of elliptical Gaussians of the offsets to the two cars / cones;
    fence -([x_left - x]_+ + [x - x_right]_+) in lane widths, capped at 3.
    """
    x, y, v = state[:, 0], state[:, 1], state[:, 3]
    speed = -(((v - GOAL_SPEED) / SPEED_SCALE) ** 2)
    acc_bound = torch.where(u[:, 1] >= 0, THROTTLE_BOUND, BRAKE_BOUND)
    control = -0.5 * ((u[:, 0] / STEER_BOUND).clamp(-3, 3) ** 2
                      + (u[:, 1] / acc_bound).clamp(-3, 3) ** 2)
    lane = torch.exp(-0.5 * ((x - GOAL_LANE) / LANE_SIGMA) ** 2)
    car = -(_bump(x - state[:, 4], y - state[:, 5], CAR_SIGMA)
            + _bump(x - state[:, 6], y - state[:, 7], CAR_SIGMA))
    obstacle = -(_bump(x - state[:, 8], y - state[:, 9], CONE_SIGMA)
                 + _bump(x - state[:, 10], y - state[:, 11], CONE_SIGMA))
    out = torch.relu(FENCES[0] - x) + torch.relu(x - FENCES[1])
    fence = -(out / LANE_WIDTH).clamp(max=FENCE_CAP)
    return torch.stack([speed, control, lane, car, obstacle, fence], dim=1)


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
