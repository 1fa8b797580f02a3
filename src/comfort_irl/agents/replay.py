"""Replay buffer as one preallocated torch tensor; batched insert and sample, no Python loop
over transitions."""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["ReplayBuffer", "row_columns"]


def row_columns(obs_dim: int, act_dim: int) -> dict[str, int]:
    """First column of each field of a row in memory, [s | a | r | s' | slot | 1 - done], and
    the row's ``width``; the one definition of the layout (the learner's fused update reads it)."""
    D, A = int(obs_dim), int(act_dim)
    return {"r": D + A, "s2": D + A + 1, "slot": 2 * D + A + 1, "nd": 2 * D + 2 * A + 1, "width": 2 * D + 2 * A + 2}


class ReplayBuffer:
    """Circular buffer of transitions (s, a, r, s', done) stored as rows of one float32 tensor.

    Row layout in memory: [obs (D) | action (A) | reward (1) | next_obs (D) | slot (A) | 1 - done (1)];
    ``done`` is 1 only for terminated transitions (a truncated episode still bootstraps); memory
    holds 1 - done, the factor of the TD target's bootstrap term. The
    ``slot`` columns are scratch space for the learner: a sampled batch with μ'(s') written there
    holds (s, a) and (s', μ'(s')) as two equal windows, at column 0 and at s', so the
    critic and its target run as one batched matmul on views of the batch, without a
    ``torch.cat`` (see ``learner.Learner``). Checkpoints keep the plain layout:
    ``state_arrays`` and ``load_state`` use [obs | action | reward | next_obs | done]
    (``width`` columns, no slot). One ``index_select`` per sampled batch.
    """

    def __init__(self, capacity: int, obs_dim: int, act_dim: int):
        if capacity < 1:
            raise ValueError(f"ReplayBuffer: capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.obs_dim = D = int(obs_dim)
        self.act_dim = A = int(act_dim)
        cols = row_columns(D, A)
        self.width = 2 * D + A + 2  # columns of a saved row (no slot)
        self.row_width = cols["width"]  # columns of a row in memory
        self.reward_col = cols["r"]
        self.next_obs_col = cols["s2"]
        self.slot_col = cols["slot"]
        self.not_done_col = cols["nd"]
        self.data = torch.zeros((self.capacity, self.row_width), dtype=torch.float32)
        self._rows_np = self.data.numpy()  # the same memory
        self.ptr = 0
        self.size = 0

    def add(self, obs: np.ndarray, act: np.ndarray, rew: np.ndarray, next_obs: np.ndarray, done: np.ndarray) -> None:
        """Append a batch of N transitions (arrays with leading dimension N)."""
        n = obs.shape[0]
        if n <= self.capacity - self.ptr:  # the usual case: one block of rows, written in place
            dst = self._rows_np[self.ptr:self.ptr + n]
            D, A = self.obs_dim, self.act_dim
            dst[:, :D] = obs.reshape(n, D)
            dst[:, D:D + A] = act.reshape(n, A)
            dst[:, self.reward_col] = rew.reshape(n)
            dst[:, self.next_obs_col:self.next_obs_col + D] = next_obs.reshape(n, D)
            dst[:, self.slot_col:self.slot_col + A] = 0.0
            dst[:, self.not_done_col] = 1.0 - done.reshape(n)
            self.ptr = int((self.ptr + n) % self.capacity)
            self.size = int(min(self.size + n, self.capacity))
            return
        rows = np.concatenate(
            [obs.reshape(n, self.obs_dim), act.reshape(n, self.act_dim), rew.reshape(n, 1),
             next_obs.reshape(n, self.obs_dim), np.zeros((n, self.act_dim)), 1.0 - done.reshape(n, 1)], axis=1,
            dtype=np.float32)
        if n > self.capacity:
            rows = rows[-self.capacity:]
            n = self.capacity
        idx = (self.ptr + np.arange(n)) % self.capacity
        self.data[torch.from_numpy(idx)] = torch.from_numpy(rows)
        self.ptr = int((self.ptr + n) % self.capacity)
        self.size = int(min(self.size + n, self.capacity))

    def sample_rows(self, batch_size: int, generator: torch.Generator, out: torch.Tensor | None = None) -> torch.Tensor:
        """``batch_size`` whole rows (memory layout, slot included) drawn uniformly, into ``out``
        if given (a contiguous (batch_size, row_width) float32 tensor). Draws the same indices
        from ``generator`` as ``sample``."""
        idx = torch.randint(0, self.size, (batch_size,), generator=generator)
        if out is None:
            return self.data.index_select(0, idx)
        return torch.index_select(self.data, 0, idx, out=out)

    def split(self, b: torch.Tensor):
        """(obs, act, rew, next_obs, done) of rows ``b`` in memory layout (views, done computed)."""
        D, A = self.obs_dim, self.act_dim
        return (b[:, :D], b[:, D:D + A], b[:, self.reward_col:self.reward_col + 1],
                b[:, self.next_obs_col:self.next_obs_col + D], 1.0 - b[:, self.not_done_col:self.not_done_col + 1])

    def latest_rows(self, count: int) -> torch.Tensor:
        """The ``count`` most recently added rows (fewer while the buffer holds fewer), a copy."""
        k = min(int(count), self.size)
        idx = (self.ptr - 1 - torch.arange(k)) % self.capacity
        return self.data.index_select(0, idx)

    def sample(self, batch_size: int, generator: torch.Generator):
        """(obs, act, rew, next_obs, done) tensors of ``batch_size`` rows drawn uniformly."""
        return self.split(self.sample_rows(batch_size, generator))

    def _saved_columns(self) -> torch.Tensor:
        return torch.cat([torch.arange(self.slot_col), torch.tensor([self.not_done_col])])

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The filled rows (in storage order, plain layout: no slot, done) for a checkpoint."""
        rows = self.data[: self.size].index_select(1, self._saved_columns())
        rows[:, -1] = 1.0 - rows[:, -1]
        return {"data": rows.numpy()}

    def load_state(self, data: np.ndarray, ptr: int, size: int) -> None:
        if data.shape != (size, self.width):
            raise ValueError(f"replay buffer rows {data.shape}, expected ({size}, {self.width})")
        if not (0 <= size <= self.capacity and 0 <= ptr < max(self.capacity, 1)):
            raise ValueError(f"replay buffer pointer {ptr} / size {size} outside capacity {self.capacity}")
        self.data.zero_()
        rows = torch.from_numpy(np.array(data, dtype=np.float32))
        rows[:, -1] = 1.0 - rows[:, -1]
        self.data[:size, self._saved_columns()] = rows
        self.ptr, self.size = int(ptr), int(size)
