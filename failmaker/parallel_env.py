"""One copy of a FailMaker world as a PettingZoo ParallelEnv (`failmaker.make_env`).

The agents are the NPCs ("npc_1".."npc_N"); the rule-based player is part of the
environment and acts by itself. Rewards are the personal rewards r_hat; `infos`
carry the failure flags the adversarial reward is computed from.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from failmaker.envs import make_world
from failmaker.players import load_player


class FailMakerParallelEnv(ParallelEnv):
    metadata = {"name": "failmaker_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(self, world, player: str | None = None):
        self.world = world
        self.player = load_player(player, world)
        self.possible_agents = [f"npc_{i + 1}" for i in range(world.n)]
        self.agents: list[str] = []
        self.render_mode = None
        self._rng = np.random.default_rng()
        self.t = 0

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-np.inf, np.inf, shape=(self.world.npc_obs_dim,), dtype=np.float64)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Box:
        return spaces.Box(-1.0, 1.0, shape=(self.world.action_dim,), dtype=np.float32)

    def reset(self, seed: int | None = None, options: dict | None = None):
        """options={"npcs_present": [agent ids]}: only those NPCs take part (the others are drawn
        from the seed too, then removed, so the present ones start the same whatever the mask)."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            for i, a in enumerate(self.possible_agents):
                self.action_space(a).seed(seed + i)
        names = list((options or {}).get("npcs_present", self.possible_agents))
        unknown = sorted(set(names) - set(self.possible_agents))
        if unknown:
            raise ValueError(f"npcs_present names unknown agents {unknown}; possible: {self.possible_agents}")
        present = np.array([[True] + [a in names for a in self.possible_agents]])
        self.world.reset(self.world.sample_initial_states(self._rng, 1), present)
        self.player.bind(self.world)
        self.world.player_substep = self.player.act_batch if self.player.acts_every_substep else None
        self.agents = [a for a in self.possible_agents if a in names]
        self.t = 0
        self.player_failed = False
        return self._obs(), self._infos()

    def _obs(self) -> dict[str, np.ndarray]:
        o = self.world.npc_obs()[0]
        return {a: o[i].copy() for i, a in enumerate(self.possible_agents) if a in self.agents}

    def _infos(self, failed=None, touch=None, hit=None) -> dict[str, dict]:
        """Per present NPC: the flags of the last step (the PettingZoo contract of docs/worlds.md) and
        the state the next action is chosen from (player_distance, positions, goal distance)."""
        x, y = self.world.positions()
        dist = self.world.player_npc_distance()[0]
        goal = self.world.goal_distance_at(x, y)[0]
        idle = self.world.idle_reward_at(x, y)[0]
        out = {}
        for i, a in enumerate(self.possible_agents):
            if a not in self.agents:
                continue
            info = {
                "player_distance": float(dist[i]),
                "position": (float(x[0, i + 1]), float(y[0, i + 1])),
                "player_position": (float(x[0, 0]), float(y[0, 0])),
                "goal_distance": float(goal[i]),
                "idle_reward": float(idle[i]),
                "player_failed": False,
                "npc_failed": False,
            }
            if failed is not None:
                info["player_failed"] = bool(failed[0])
                info["npc_failed"] = bool(failed[i + 1])
                info["contact"] = bool(touch[0, 0, i + 1])
                if hit[0, 0]:
                    info["failure_kind"] = self.world.hit_kinds[int(hit[0, 0]) - 1]
                if hit[0, i + 1]:
                    info["npc_failure_kind"] = self.world.hit_kinds[int(hit[0, i + 1]) - 1]
            out[a] = info
        return out

    def step(self, actions: dict[str, np.ndarray]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        a = np.zeros((1, self.world.n, self.world.action_dim))
        for i, name in enumerate(self.possible_agents):
            if name in actions and name in self.agents:
                a[0, i] = np.clip(np.asarray(actions[name], dtype=np.float64), -1.0, 1.0)
        a0 = self.player.act_batch(self.world.player_obs())
        r_hat, touch, hit = self.world.step(a0, a)
        self.t += 1
        failed = touch[0].any(axis=1) | (hit[0] > 0)
        self.player_failed = bool(failed[0])
        end = self.player_failed and self.world.end_on_player_failure
        trunc = self.t >= self.world.cfg.horizon or bool(self.world.finished()[0])  # e.g. the player arrived
        names = list(self.agents)
        obs = self._obs()
        rewards = {n: float(r_hat[0, i]) for i, n in enumerate(self.possible_agents) if n in names}
        terms = {n: bool(end) for n in names}
        truncs = {n: bool(trunc and not end) for n in names}
        infos = self._infos(failed, touch, hit)
        if end or trunc:
            self.agents = []
        return obs, rewards, terms, truncs, infos


def make_env(world: str = "particle", npcs: int = 1, player: str | None = None, **overrides):
    """A single-copy PettingZoo ParallelEnv whose agents are the NPCs (the player is part of the world)."""
    return FailMakerParallelEnv(make_world(world, npcs, overrides), player=player)
