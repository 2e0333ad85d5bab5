"""One copy of a FailMaker world as a PettingZoo ParallelEnv.

The agents are the NPCs ("npc_1".."npc_N"); the rule-based player is part of the
environment and acts by itself. Rewards are the personal rewards r_hat; `infos`
carry the failure flags the adversarial reward is computed from.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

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
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            for i, a in enumerate(self.possible_agents):
                self.action_space(a).seed(seed + i)
        self.world.reset(self.world.sample_initial_states(self._rng, 1))
        self.agents = list(self.possible_agents)
        self.t = 0
        self.player_failed = False
        return self._obs(), {a: {} for a in self.agents}

    def _obs(self) -> dict[str, np.ndarray]:
        o = self.world.npc_obs()[0]
        return {a: o[i].copy() for i, a in enumerate(self.possible_agents)}

    def step(self, actions: dict[str, np.ndarray]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset()")
        a = np.zeros((1, self.world.n, self.world.action_dim))
        for i, name in enumerate(self.possible_agents):
            if name in actions:
                a[0, i] = np.clip(np.asarray(actions[name], dtype=np.float64), -1.0, 1.0)
        a0 = self.player.act_batch(self.world.player_obs())
        r_hat, touch, wall = self.world.step(a0, a)
        self.t += 1
        failed = touch[0].any(axis=1) | (wall[0] > 0)
        self.player_failed = bool(failed[0])
        end = self.player_failed and self.world.cfg.end_on_player_failure
        done = bool(self.world.finished()[0]) if hasattr(self.world, "finished") else False
        trunc = self.t >= self.world.cfg.horizon or done  # the driving player arrived
        obs = self._obs()
        names = self.agents
        rewards = {n: float(r_hat[0, i]) for i, n in enumerate(self.possible_agents)}
        terms = {n: bool(end) for n in names}
        truncs = {n: bool(trunc and not end) for n in names}
        infos = {n: {"player_failed": self.player_failed, "npc_failed": bool(failed[i + 1])}
                 for i, n in enumerate(self.possible_agents)}
        if end or trunc:
            self.agents = []
        return obs, rewards, terms, truncs, infos
