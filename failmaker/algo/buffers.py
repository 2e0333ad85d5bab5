"""Replay buffers: a plain ring buffer, and PS-RBP's partition into D+ and D- (paper §4.3)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Callable

import numpy as np

FIELDS = ("x", "a", "r", "x_next", "obs", "obs_next", "a0_next", "done")


class BaseBuffer(ABC):
    """What the trainer needs of a replay buffer; which one a run uses is chosen once, where it
    is built (`cfg.spec.psrbp`: PartitionedBuffer, else ReplayBuffer).

    A batch of transitions is a dict of the FIELDS, each with one leading row axis of the same
    length m (x (m, x_dim), a (m, N+1, act_dim), r (m, N), ..., done (m,)).
    """

    @abstractmethod
    def __len__(self) -> int:
        """Transitions held (all partitions together)."""

    @abstractmethod
    def add(self, batch: dict[str, np.ndarray], failed: np.ndarray | bool | None = None) -> None:
        """Store the m rows of `batch`. `failed` says, per row (shape (m,)) or for all rows (one
        bool), whether the row comes from an episode in which the player failed; a buffer that
        does not partition ignores it. At capacity the oldest rows are overwritten."""

    @abstractmethod
    def sample(
        self, rng: np.random.Generator, m: int, batches: int | None = None, *, episode: int = 0
    ) -> dict[str, np.ndarray]:
        """m transitions drawn with replacement from `rng`, every field shaped (m, ...); with
        `batches`, that many independent minibatches at once, every field (batches, m, ...).
        `episode` (training episodes so far) is for buffers whose sampling follows a schedule
        (PS-RBP's eta(e)); others ignore it. Raises ValueError while the buffer is empty."""


class ReplayBuffer(BaseBuffer):
    """Ring buffer of transitions (x, a_0:N, r_1:N, x', o_1:N, o'_1:N, mu_0(o'_0), done).

    The player's next action mu_0(o'_0) is deterministic, so it is computed once
    when the transition is stored rather than at every update. All fields of a row lie side
    by side in one float32 matrix, so a minibatch is one gather, not one per field.
    """

    def __init__(self, capacity: int, x_dim: int, n: int, obs_dim: int, act_dim: int = 2):
        self.capacity = int(capacity)
        self.shapes = {
            "x": (x_dim,),
            "a": (n + 1, act_dim),
            "r": (n,),
            "x_next": (x_dim,),
            "obs": (n, obs_dim),
            "obs_next": (n, obs_dim),
            "a0_next": (act_dim,),
            "done": (),
        }
        self.cols: dict[str, slice] = {}
        w = 0
        for k, shape in self.shapes.items():
            self.cols[k] = slice(w, w + int(np.prod(shape)))
            w += int(np.prod(shape))
        self.rows = np.zeros((self.capacity, w), dtype=np.float32)
        self.data = self._fields(self.rows)  # views of self.rows, one per field
        self.size = 0
        self.pos = 0

    def _fields(self, rows: np.ndarray) -> dict[str, np.ndarray]:
        lead = rows.shape[:-1]
        return {k: rows[..., self.cols[k]].reshape(lead + s) for k, s in self.shapes.items()}

    def __len__(self) -> int:
        return self.size

    def add(self, batch: dict[str, np.ndarray], failed: np.ndarray | bool | None = None) -> None:
        """Store `batch` (`failed` is ignored: one buffer for all episodes)."""
        m = len(batch["done"])
        if m == 0:
            return
        if m > self.capacity:  # keep the newest
            batch = {k: v[-self.capacity :] for k, v in batch.items()}
            m = self.capacity
        idx = (self.pos + np.arange(m)) % self.capacity
        for k in FIELDS:
            self.data[k][idx] = batch[k]
        self.pos = (self.pos + m) % self.capacity
        self.size = min(self.size + m, self.capacity)

    def draw(self, rng: np.random.Generator, m: int, batches: int | None = None) -> np.ndarray:
        """m whole rows drawn uniformly with replacement, (m, width) or (batches, m, width)."""
        shape = (m,) if batches is None else (batches, m)
        return self.rows[rng.integers(0, self.size, size=shape)]

    def sample(
        self, rng: np.random.Generator, m: int, batches: int | None = None, *, episode: int = 0
    ) -> dict[str, np.ndarray]:
        """m transitions, uniformly over what the buffer holds; with `batches`, that many
        independent minibatches at once, every field shaped (batches, m, ...). `episode` is ignored."""
        return self._fields(self.draw(rng, m, batches))

    def state_dict(self) -> dict[str, np.ndarray]:
        return {**{k: v[: self.size] for k, v in self.data.items()}, "pos": np.array(self.pos)}


def eta(episode: int, before: float = 0.5, after: float = 0.25, switch: int = 2500) -> float:
    """Share of a PS-RBP minibatch drawn from D+ (player succeeded): eta(e)."""
    return before if episode < switch else after


class PartitionedBuffer(BaseBuffer):
    """PS-RBP: D+ holds episodes the player survived, D- those it failed.

    A minibatch of S takes round(eta(e) S) from D+ and the rest from D-, e the `episode` given
    to `sample` and eta the `share_plus` schedule (default: the paper's, `eta`); while one side
    is empty the whole minibatch comes from the other. Each side is a ReplayBuffer of `capacity`.
    """

    def __init__(self, capacity: int, *dims, share_plus: Callable[[int], float] = eta, **kw):
        self.plus = ReplayBuffer(capacity, *dims, **kw)
        self.minus = ReplayBuffer(capacity, *dims, **kw)
        self.share_plus = share_plus

    def __len__(self) -> int:
        return len(self.plus) + len(self.minus)

    def add(self, batch: dict[str, np.ndarray], failed: np.ndarray | bool | None = None) -> None:
        """Rows with `failed` go to D-, the others to D+ (each keeps the rows' order)."""
        if failed is None:
            raise ValueError("PartitionedBuffer.add needs failed=: which rows come from episodes the player failed")
        fail = np.broadcast_to(np.asarray(failed, dtype=bool), (len(batch["done"]),))
        self.minus.add({k: v[fail] for k, v in batch.items()})
        self.plus.add({k: v[~fail] for k, v in batch.items()})

    def split(self, m: int, share_plus: float) -> tuple[int, int]:
        if len(self.minus) == 0:
            return m, 0
        if len(self.plus) == 0:
            return 0, m
        n_plus = int(round(share_plus * m))
        return n_plus, m - n_plus

    def sample(
        self, rng: np.random.Generator, m: int, batches: int | None = None, *, episode: int = 0
    ) -> dict[str, np.ndarray]:
        """The D+ rows first, then the D- rows (D+ drawn from `rng` before D-)."""
        share = self.share_plus(episode)
        n_plus, n_minus = self.split(m, share)
        parts = []
        if n_plus:
            parts.append(self.plus.draw(rng, n_plus, batches))
        if n_minus:
            parts.append(self.minus.draw(rng, n_minus, batches))
        return self.plus._fields(parts[0] if len(parts) == 1 else np.concatenate(parts, axis=-2))
