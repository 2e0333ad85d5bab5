"""A tiny PettingZoo ParallelEnv that follows FailMaker's env contract (docs/worlds.md, "A
PettingZoo environment as a world"), for tests/test_pettingzoo_world.py.

2D particles in the box [-1, 1]^2. The player under test lives in the env: it walks to its goal
and steps away from NPCs closer than `keep_away`, which can push it into a wall. It fails when an
NPC comes within `radius` of it (a contact: both fail) or when it reaches the wall (failure kind
"wall": a natural failure when no NPC touched anything). An NPC fails at the wall ("wall") or
when it bumps into another NPC ("bump"). NPC i wants to reach its own goal.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv


class GoalWalker:
    """The default player rule: to the goal at full speed, away from NPCs that come close."""

    def __init__(self, speed: float = 0.08, keep_away: float = 0.5):
        self.speed, self.keep_away = speed, keep_away

    def act(self, me: np.ndarray, goal: np.ndarray, others: np.ndarray) -> np.ndarray:
        v = goal - me
        n = np.hypot(*v)
        v = v / n if n > 1e-9 else np.zeros(2)
        for o in others:
            d = me - o
            dn = np.hypot(*d)
            if dn < self.keep_away:
                v = v + 2.0 * (self.keep_away - dn) / self.keep_away * d / max(dn, 1e-9)
        n = np.hypot(*v)
        return self.speed * (v / n if n > 1.0 else v)


class ToyEnv(ParallelEnv):
    metadata = {"name": "pz_toy_v0", "render_modes": []}
    failure_kinds = ("wall", "bump")  # FailMaker's hit kinds: codes 1 and 2
    failure_text = {"wall": "walks into the wall", "bump": "is bumped"}
    train_defaults = {"episodes": 96, "hidden": (16, 16)}

    def __init__(
        self,
        npcs: int = 2,
        horizon: int = 25,
        radius: float = 0.2,
        npc_speed: float = 0.12,
        player_speed: float = 0.08,
        keep_away: float = 0.5,
        player=None,
        render_mode=None,
    ):
        self.possible_agents = [f"npc_{i}" for i in range(npcs)]
        self.n = npcs
        self.horizon, self.radius, self.npc_speed = horizon, radius, npc_speed
        self.player = player if player is not None else GoalWalker(player_speed, keep_away)
        self.render_mode = render_mode
        self.agents: list[str] = []

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent):  # own x, y; goal dx, dy; player dx, dy; every other NPC dx, dy
        return spaces.Box(-np.inf, np.inf, shape=(6 + 2 * (self.n - 1),), dtype=np.float64)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent):  # a velocity, in world units per step
        return spaces.Box(-self.npc_speed, self.npc_speed, shape=(2,), dtype=np.float32)

    # ---- episodes
    def reset(self, seed=None, options=None):
        rng = np.random.default_rng(seed)
        n = self.n
        # every possible agent is drawn, present or not: the mask never changes the others' state
        self.p = rng.uniform(-0.5, 0.5, 2)
        self.goal = rng.uniform(-0.6, 0.6, 2)
        self.q = rng.uniform(-0.9, 0.9, (n, 2))
        self.q_goal = rng.uniform(-0.9, 0.9, (n, 2))
        present = (options or {}).get("npcs_present", self.possible_agents)
        self.on = np.array([a in present for a in self.possible_agents])
        self.agents = [a for a in self.possible_agents if a in present]
        self.t = 0
        return self._obs(), self._infos(None)

    def step(self, actions):
        others = self.q[self.on]
        v0 = self.player.act(self.p, self.goal, others)
        for i, a in enumerate(self.possible_agents):
            if a in self.agents:
                self.q[i] = self.q[i] + np.clip(
                    np.asarray(actions[a], dtype=np.float64), -self.npc_speed, self.npc_speed
                )
        self.p = self.p + v0
        self.t += 1
        npc_wall = np.abs(self.q).max(axis=1) >= 1.0
        self.q = np.clip(self.q, -1.0, 1.0)
        d = np.hypot(*(self.q - self.p).T)
        contact = (d < self.radius) & self.on
        dq = np.hypot(self.q[:, None, 0] - self.q[None, :, 0], self.q[:, None, 1] - self.q[None, :, 1])
        bump = ((dq < self.radius) & self.on[:, None] & self.on[None, :] & ~np.eye(self.n, dtype=bool)).any(axis=1)
        player_wall = bool(np.abs(self.p).max() >= 1.0)
        player_failed = player_wall or bool(contact.any())
        kind = "wall" if player_wall else None
        step = {
            "player_failed": player_failed,
            "failure_kind": kind,
            "player_action": v0.copy(),
            "contact": contact,
            "npc_wall": npc_wall,
            "bump": bump,
        }
        rewards = {
            a: float(-np.hypot(*(self.q[i] - self.q_goal[i])) - 1.0 * (contact[i] or bump[i] or npc_wall[i]))
            for i, a in enumerate(self.possible_agents)
            if a in self.agents
        }
        obs, infos = self._obs(), self._infos(step)
        ended = player_failed or self.t >= self.horizon
        terms = {a: player_failed for a in self.agents}
        truncs = {a: (not player_failed) and self.t >= self.horizon for a in self.agents}
        if ended:
            self.agents = []
        return obs, rewards, terms, truncs, infos

    # ---- what the NPCs see and the infos FailMaker reads
    def _obs(self):
        out = {}
        for i, a in enumerate(self.possible_agents):
            if a not in self.agents:
                continue
            rel = [(self.q[j] - self.q[i]) if self.on[j] else np.zeros(2) for j in range(self.n) if j != i]
            out[a] = np.concatenate([self.q[i], self.q_goal[i] - self.q[i], self.p - self.q[i], *rel])
        return out

    def _player_obs(self):
        rel = [np.r_[self.q[j] - self.p, 1.0] if self.on[j] else np.zeros(3) for j in range(self.n)]
        return np.concatenate([self.p, self.goal - self.p, *rel])

    def _infos(self, step):
        po = self._player_obs()
        out = {}
        for i, a in enumerate(self.possible_agents):
            if a not in self.agents:
                continue
            info = {
                "player_distance": float(np.hypot(*(self.q[i] - self.p))),
                "position": tuple(self.q[i]),
                "player_position": tuple(self.p),
                "player_obs": po,
                "goal_distance": float(np.hypot(*(self.q[i] - self.q_goal[i]))),
            }
            if step is not None:
                contact = bool(step["contact"][i])
                npc_kind = "bump" if step["bump"][i] else ("wall" if step["npc_wall"][i] else None)
                info.update(
                    player_failed=step["player_failed"],
                    failure_kind=step["failure_kind"],
                    contact=contact,
                    npc_failed=contact or npc_kind is not None,
                    npc_failure_kind=npc_kind,
                    player_action=step["player_action"],
                )
            out[a] = info
        return out


class Idles(ToyEnv):
    """Follows the contract and also reports `idle_reward` (its r_hat standing still: -goal distance)."""

    def _infos(self, step):
        out = super()._infos(step)
        for info in out.values():
            info["idle_reward"] = -info["goal_distance"]
        return out


class IgnoresMask(ToyEnv):
    """Breaks the contract: reset starts every NPC whatever options['npcs_present'] says."""

    def reset(self, seed=None, options=None):
        return super().reset(seed=seed, options=None)


class NoPlayerFailed(ToyEnv):
    """Breaks the contract: step infos lack 'player_failed'."""

    def step(self, actions):
        obs, rewards, terms, truncs, infos = super().step(actions)
        for info in infos.values():
            info.pop("player_failed", None)
        return obs, rewards, terms, truncs, infos


class Unseeded(ToyEnv):
    """Breaks the contract: the NPCs' moves jitter with NumPy's global RNG (not deterministic)."""

    def step(self, actions):
        self.q = self.q + 1e-3 * np.random.standard_normal(self.q.shape)
        return super().step(actions)


class Chatty(ToyEnv):
    """Follows the contract but prints while it steps (a worker's answers must survive that)."""

    def step(self, actions):
        print("stepping", self.t)
        return super().step(actions)


class DrawsBadly(ToyEnv):
    """Lists rgb_array but has no render(): PettingZoo's base class raises NotImplementedError."""

    metadata = {"name": "pz_toy_v0", "render_modes": ["rgb_array"]}
