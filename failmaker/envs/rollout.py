"""One batched rollout routine for training, evaluation, CI re-runs and replay."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from failmaker.envs.base import check_step

NpcPolicy = Callable[[np.ndarray, int], np.ndarray]  # (obs (B, N, D), t) -> actions (B, N, action_dim)


@dataclass
class Episodes:
    """B episodes of horizon T. Arrays past an episode's `length` are padding."""

    init: dict[str, np.ndarray]  # initial state, (B, A) arrays
    present: np.ndarray  # (B, A) which agents existed
    obs0: np.ndarray  # (B, T + 1, d0) player observations
    obs: np.ndarray  # (B, T + 1, N, D) NPC observations
    act0: np.ndarray  # (B, T, player_action_dim) player actions
    act: np.ndarray  # (B, T, N, action_dim) NPC actions as executed (noise included, clipped)
    r_hat: np.ndarray  # (B, T, N) personal reward
    dist: np.ndarray  # (B, T, N) player-NPC distance at the state where a_t was chosen
    touch: np.ndarray  # (B, T, A, A) touch[b, t, i, j]: agents i and j in contact after step t
    hit: np.ndarray  # (B, T, A) int8: what agent i hit in step t besides agents, 0: nothing, k: hit_kinds[k - 1]
    active: np.ndarray  # (B, T) step t was played
    player_fail_step: np.ndarray  # (B,) first step the player failed, -1 if never
    goal_distance: np.ndarray  # (B, N) NPC distance to goal at the end
    idle_reward: np.ndarray  # (B, N) r_hat per step after the end, had the episode gone on (the world's)
    px: np.ndarray  # (B, T + 1, A) positions, for rendering and exact-replay checks
    py: np.ndarray
    heading: np.ndarray | None = None  # (B, T + 1, A) where the world has headings (driving)
    hit_kinds: tuple[str, ...] = ("wall",)  # names of the hit codes, the world's

    @property
    def wall(self) -> np.ndarray:
        """(B, T, A) agent i hit the world (a wall, a rock, the road's edge, the late limit) in step t."""
        return self.hit > 0

    @property
    def length(self) -> np.ndarray:
        return self.active.sum(axis=1)

    @property
    def contact(self) -> np.ndarray:
        """(B, T, A) agent i touched some other agent after step t."""
        return self.touch.any(axis=3)

    @property
    def player_failed(self) -> np.ndarray:
        return self.player_fail_step >= 0

    @property
    def npc_failed(self) -> np.ndarray:
        """(B, N) NPC i collided with an agent or a wall in at least one played step."""
        hit = (self.contact[:, :, 1:] | self.wall[:, :, 1:]) & self.active[:, :, None]
        return hit.any(axis=1) & self.present[:, 1:]

    @property
    def natural_failed(self) -> np.ndarray:
        """(B,) natural failure: the player failed and no NPC did."""
        return self.player_failed & ~self.npc_failed.any(axis=1)

    @property
    def terminated(self) -> np.ndarray:
        """(B, T) the transition at t ended the episode for real (no bootstrap)."""
        out = np.zeros(self.active.shape, dtype=bool)
        failed = self.player_fail_step >= 0
        out[np.nonzero(failed)[0], self.player_fail_step[failed]] = True
        return out

    @classmethod
    def concat(cls, parts: list["Episodes"]) -> "Episodes":
        """The episodes of several batches (same world) as one batch."""
        skip = ("init", "hit_kinds")
        cat = lambda xs: None if xs[0] is None else np.concatenate(xs)
        return cls(
            init={k: np.concatenate([p.init[k] for p in parts]) for k in parts[0].init},
            hit_kinds=parts[0].hit_kinds,
            **{f: cat([getattr(p, f) for p in parts]) for f in cls.__dataclass_fields__ if f not in skip},
        )

    def select(self, idx: np.ndarray) -> "Episodes":
        return Episodes(
            init={k: v[idx] for k, v in self.init.items()},
            hit_kinds=self.hit_kinds,
            **{
                f: None if getattr(self, f) is None else getattr(self, f)[idx]
                for f in self.__dataclass_fields__
                if f not in ("init", "hit_kinds")
            },
        )


def rollout(
    world,
    player,
    init: dict[str, np.ndarray],
    npc_policy: NpcPolicy,
    present: np.ndarray | None = None,
    horizon: np.ndarray | None = None,
) -> Episodes:
    """Play B episodes from `init` in a World (envs/base.py). `horizon` (B,) caps each copy's
    length (CI re-runs stop where the original episode stopped); a copy also stops when
    `world.finished()` says the player is done, and at the player's failure when the world's
    `end_on_player_failure` says so. The world is deterministic."""
    world.reset(init, present)
    if hasattr(player, "bind"):
        player.bind(world)
    # a player acting at the simulation rate (a highway-env vehicle) is called by the world there
    world.player_substep = player.act_batch if getattr(player, "acts_every_substep", False) else None
    end_on_player_failure = world.end_on_player_failure
    B, N, T = world.B, world.n, world.cfg.horizon
    hz = np.full(B, T) if horizon is None else np.asarray(horizon)
    obs0 = np.zeros((B, T + 1, world.player_obs_dim))
    obs = np.zeros((B, T + 1, N, world.npc_obs_dim))
    act0 = np.zeros((B, T, world.player_action_dim))
    act = np.zeros((B, T, N, world.action_dim))
    r_hat = np.zeros((B, T, N))
    dist = np.zeros((B, T, N))
    touch = np.zeros((B, T, world.A, world.A), dtype=bool)
    hit = np.zeros((B, T, world.A), dtype=np.int8)
    active = np.zeros((B, T), dtype=bool)
    fail_step = np.full(B, -1)
    px = np.zeros((B, T + 1, world.A))
    py = np.zeros((B, T + 1, world.A))
    h0 = world.headings()
    has_heading = h0 is not None
    heading = np.zeros((B, T + 1, world.A)) if has_heading else None
    px[:, 0], py[:, 0] = world.positions()
    if has_heading:
        heading[:, 0] = h0
    obs0[:, 0] = world.player_obs()
    obs[:, 0] = world.npc_obs()
    alive = hz > 0
    for t in range(T):
        if not alive.any():
            break
        active[:, t] = alive
        dist[:, t] = world.player_npc_distance()
        a0 = player.act_batch(obs0[:, t])
        a = np.clip(np.asarray(npc_policy(obs[:, t], t), dtype=np.float64), -1.0, 1.0)
        act0[:, t] = a0
        act[:, t] = a
        r_hat[:, t], touch[:, t], hit[:, t] = check_step(world, world.step(a0, a))
        px[:, t + 1], py[:, t + 1] = world.positions()
        if has_heading:
            heading[:, t + 1] = world.headings()
        obs0[:, t + 1] = world.player_obs()
        obs[:, t + 1] = world.npc_obs()
        failed_now = alive & (touch[:, t, 0].any(axis=1) | (hit[:, t, 0] > 0)) & (fail_step < 0)
        fail_step[failed_now] = t
        alive = alive & (t + 1 < hz)
        alive &= ~world.finished()
        if end_on_player_failure:
            alive &= fail_step < 0
    return Episodes(
        init={k: np.array(v) for k, v in init.items()},
        present=world.present.copy(),
        obs0=obs0,
        obs=obs,
        act0=act0,
        act=act,
        r_hat=r_hat,
        dist=dist,
        touch=touch,
        hit=hit,
        active=active,
        player_fail_step=fail_step,
        goal_distance=_final(world.goal_distance_at, px, py, active),
        idle_reward=_final(world.idle_reward_at, px, py, active),
        px=px,
        py=py,
        heading=heading,
        hit_kinds=tuple(world.hit_kinds),
    )


def split_runs(ep: Episodes, R: int) -> list[Episodes]:
    """The R equal parts of a rollout that played several runs' (or policies') episodes at once, each
    as its own rollout would have left it: the steps after its last episode ended, which the batch
    played on for the others, are zeros again (one run: the rollout itself)."""
    if R == 1:
        return [ep]
    n = ep.player_fail_step.shape[0] // R
    parts = [ep.select(np.arange(r * n, (r + 1) * n)) for r in range(R)]
    for part in parts:
        last = int(part.length.max())
        for f in ("act0", "act", "r_hat", "dist", "touch", "hit"):
            getattr(part, f)[:, last:] = 0
        for f in ("obs0", "obs", "px", "py", "heading"):
            if getattr(part, f) is not None:
                getattr(part, f)[:, last + 1 :] = 0
    return parts


def npc_moved_in(px: np.ndarray, py: np.ndarray, rows: np.ndarray, t: np.ndarray, i: np.ndarray) -> np.ndarray:
    """Who closed the gap in a player-NPC contact: True where NPC i (agent index, >= 1) moved
    toward the player during step t more than the player moved toward it ("the NPC drove into
    the player"), False where the player did ("the player backed or drove into the NPC").
    px, py: (B, T + 1, A) positions; rows, t, i: index arrays of the contacts."""
    ux = px[rows, t, i] - px[rows, t, 0]
    uy = py[rows, t, i] - py[rows, t, 0]
    norm = np.maximum(np.hypot(ux, uy), 1e-12)
    ux, uy = ux / norm, uy / norm
    player_in = (px[rows, t + 1, 0] - px[rows, t, 0]) * ux + (py[rows, t + 1, 0] - py[rows, t, 0]) * uy
    npc_in = -((px[rows, t + 1, i] - px[rows, t, i]) * ux + (py[rows, t + 1, i] - py[rows, t, i]) * uy)
    return npc_in > player_in


def _final(at, px, py, active) -> np.ndarray:
    """A world's (B, N) measure `at(x, y)` (goal distance, idle reward) at each episode's last played state."""
    last = active.sum(axis=1)  # index into T + 1 states
    rows = np.arange(px.shape[0])
    return at(px[rows, last], py[rows, last])


def replay_policy(actions: np.ndarray) -> NpcPolicy:
    """Open-loop NPCs: play back recorded actions (B, T, N, action_dim)."""
    return lambda obs, t: actions[:, t]
