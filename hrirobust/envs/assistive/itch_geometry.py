"""The itch task's arm geometry, shared by the env (`itch`) and the posture search
(`itch_posture`): the limbs' lengths and radii, the human's joints, and where an itch (s, theta)
lies in its limb's frame (see `itch`'s module docstring)."""

from __future__ import annotations

import numpy as np

UPPER_LEN, UPPER_R = 0.279, 0.043
FORE_LEN, FORE_R = 0.257, 0.033
S_SPLIT = UPPER_LEN / (UPPER_LEN + FORE_LEN)
HUMAN_JOINTS = ("right_pecs_x", "right_pecs_y", "right_pecs_z", "right_shoulder_x", "right_shoulder_y",
                "right_shoulder_z", "right_elbow", "right_forearm_roll", "right_wrist_x", "right_wrist_y")


def itch_local(s: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Limb index (0 upper arm, 1 forearm) and the point in that limb's body frame, for (k,) s, theta."""
    s, theta = np.asarray(s, float), np.asarray(theta, float)
    fore = s >= S_SPLIT
    length = np.where(fore, FORE_LEN, UPPER_LEN)
    radius = np.where(fore, FORE_R, UPPER_R)
    u = np.where(fore, (s - S_SPLIT) / (1 - S_SPLIT), s / S_SPLIT)
    # keep off the hemispherical caps, where "along the limb" stops meaning anything
    z = -np.clip(u, 0.05, 0.95) * length
    return fore.astype(np.int64), np.stack([radius * np.cos(theta), radius * np.sin(theta), z], -1)
