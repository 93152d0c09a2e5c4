"""A replay buffer on preallocated torch tensors, filled a vector step (N transitions) at a time.

Rows are written circularly: once `capacity` transitions are stored, the oldest are replaced.
`sample` draws uniformly with replacement from the stored rows with a `torch.Generator` (one
`randint` and one gather per field). `state_dict` / `load_state_dict` carry the filled rows and
the write position, so a resumed run samples what the uninterrupted one would.
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated")


class ReplayBuffer:
    """Transitions (obs, actions, rewards, next_obs, terminated) of one agent.

    Args:
        capacity: rows kept (the oldest are overwritten beyond it).
        obs_dim: observation size (raw observations are stored).
        act_dim: action size (squashed actions in [-1, 1] are stored).
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        self.capacity = int(capacity)
        self.data = {"obs": torch.zeros(self.capacity, obs_dim), "actions": torch.zeros(self.capacity, act_dim),
                     "rewards": torch.zeros(self.capacity), "next_obs": torch.zeros(self.capacity, obs_dim),
                     "terminated": torch.zeros(self.capacity)}
        self.pos = 0
        self.size = 0

    def __len__(self) -> int:
        return self.size

    def add(self, **batch: torch.Tensor) -> None:
        """Append one vector step: each field (N, ...) as `FIELDS` names them."""
        n = int(batch["rewards"].shape[0])
        idx = (self.pos + torch.arange(n)) % self.capacity
        for k in FIELDS:
            self.data[k][idx] = batch[k].to(self.data[k].dtype).reshape(self.data[k][idx].shape)
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, batch_size: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
        """`batch_size` stored transitions drawn uniformly with replacement."""
        idx = torch.randint(0, self.size, (batch_size,), generator=gen)
        return {k: v[idx] for k, v in self.data.items()}

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The filled rows (in storage order) and the write position, as tensors."""
        out = {k: v[:self.size].clone() for k, v in self.data.items()}
        out["pos"] = torch.tensor([self.pos, self.size], dtype=torch.int64)
        return out

    def load_state_dict(self, state: Mapping[str, torch.Tensor]) -> None:
        pos, size = (int(x) for x in state["pos"])
        if not 0 <= size <= self.capacity or not 0 <= pos < max(self.capacity, 1):
            raise ValueError(f"replay state has size {size} / position {pos} for a capacity of {self.capacity}")
        for k in FIELDS:
            if tuple(state[k].shape) != (size, *self.data[k].shape[1:]):
                raise ValueError(f"replay field {k!r} has shape {tuple(state[k].shape)}, expected "
                                 f"{(size, *self.data[k].shape[1:])}")
            self.data[k][:size] = state[k]
        self.pos, self.size = pos, size
