"""Where a run's time goes (`failmaker train --profile`): wall seconds per part of Algorithm 1 and of
the delivery, so the next speed-up is chosen from a measurement. Off, a part costs one attribute
check; on, two perf_counter calls (nothing the run computes changes)."""

from __future__ import annotations

import time
from contextlib import contextmanager

PARTS = (
    "rollout",  # the episodes played with exploration noise (player, world steps, NPC actors)
    "CI re-runs",  # contributor identification's re-runs of failed episodes (the paper's K subsets)
    "rewards and buffer",  # r = r_hat + alpha r_bar, AdvRA, rows into D / D+ D-
    "minibatch",  # sampling and assembling the minibatches
    "update",  # the MADDPG update (critics, actors, targets)
    "validation",  # the deterministic policy on the validation episodes
    "checkpoints",  # latest.pt / final.pt and curve.csv
    "delivery",  # restarts' and warm sources' policies played on the validation / confirmation episodes
)


class Profile:
    """Seconds per part; `with profile("update"): ...`. Disabled: a no-op."""

    def __init__(self, enabled: bool = False):
        self.enabled = enabled
        self.seconds = {p: 0.0 for p in PARTS}
        self.calls = {p: 0 for p in PARTS}

    @contextmanager
    def __call__(self, part: str):
        if not self.enabled:
            yield
            return
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[part] += time.perf_counter() - start
            self.calls[part] += 1

    def report(self, wall: float) -> str:
        """A table of each part's seconds and share of `wall` (the run's training wall time)."""
        lines = [
            f"where the time went ({wall:.1f} s of training, this run's own process, with any restarts batched in it):"
        ]
        for p in PARTS:
            s = self.seconds[p]
            lines.append(f"  {p:<20} {s:9.2f} s  {100 * s / wall if wall > 0 else 0.0:5.1f} %  ({self.calls[p]} calls)")
        rest = wall - sum(self.seconds[p] for p in PARTS if p != "delivery")
        lines.append(
            f"  {'(the rest)':<20} {max(rest, 0.0):9.2f} s  {100 * max(rest, 0.0) / wall if wall else 0:5.1f} %"
        )
        return "\n".join(lines)
