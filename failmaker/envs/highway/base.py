"""The PettingZoo env both highway-env scenes of envs/highway_pz.py share (its docstring documents
the contract): reset with an NPC mask, step, failures, rewards, infos, render."""

from __future__ import annotations

import math
import os

import numpy as np
from gymnasium import spaces
from highway_env.envs.common.observation import KinematicObservation
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle
from pettingzoo import ParallelEnv

from failmaker.envs.highway.vehicles import Kinematics, _HighwayScene


class _HighwayPZ(ParallelEnv):
    """What both scenes share: reset with a mask, step, failures, rewards, infos, render."""

    # options added since the first runs, at the value runs and records made before them had
    saved_before = {"npc_drive": "raw"}

    failure_kinds = ("crash", "late")
    contact_reach = ControlledVehicle.LENGTH  # centre distance of two cars touching nose to tail [m]
    length_unit = 20.0  # catalog distances in units of 20 m, four car lengths
    frame_rate = 4  # GIFs at twice real time with dt = 0.5 s
    grid_npcs = (2, 3)
    max_npcs = 8
    scene_class: type = _HighwayScene

    def _setup(
        self,
        npcs: int,
        horizon: int,
        dt: float,
        simulation_frequency: int,
        vehicles_count: int,
        observed_vehicles: int,
        npc_speed: float,
        max_speed: float,
        collision_penalty: float,
        acceleration_range: list,
        steering_range: list,
        render_mode: str | None,
        config: dict,
    ) -> None:
        if not isinstance(npcs, int) or not 1 <= npcs <= self.max_npcs:
            raise ValueError(f"npcs must be an integer in [1, {self.max_npcs}], got {npcs!r}")
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        frames = dt * simulation_frequency
        if dt <= 0 or abs(frames - round(frames)) > 1e-9 or round(frames) < 1:
            raise ValueError(
                f"dt * simulation_frequency must be a whole number of sub-steps, got {dt} * {simulation_frequency}"
            )
        if not isinstance(vehicles_count, int) or vehicles_count < 0:
            raise ValueError(f"vehicles_count must be an integer >= 0, got {vehicles_count!r}")
        if not isinstance(observed_vehicles, int) or observed_vehicles < 2:
            raise ValueError(f"observed_vehicles must be an integer >= 2, got {observed_vehicles!r}")
        if npc_speed <= 0 or max_speed < npc_speed:
            raise ValueError(f"need 0 < npc_speed <= max_speed, got {npc_speed}, {max_speed}")
        self.n = npcs
        self.possible_agents = [f"npc_{i}" for i in range(npcs)]
        self.agents: list[str] = []
        self.horizon, self.dt = horizon, float(dt)
        self.vehicles_count, self.npc_speed = vehicles_count, float(npc_speed)
        self.collision_penalty = float(collision_penalty)
        self.render_mode = render_mode
        if render_mode is not None:
            os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")  # headless ('dummy' draws black frames)
        base = self.scene_class.default_config()
        obs_config = {
            **base["observation"].get("observation_config", base["observation"]),
            "type": "Kinematics",
            "vehicles_count": observed_vehicles,
        }
        self._obs_config = obs_config
        config = {
            **config,
            "action": {
                "type": "MultiAgentAction",
                "action_config": {
                    "type": "ContinuousAction",
                    "longitudinal": True,
                    "lateral": True,
                    "acceleration_range": list(acceleration_range),
                    "steering_range": list(steering_range),
                    "speed_range": [0.0, max_speed],
                    "clip": True,
                },
            },
            "observation": {"type": "MultiAgentObservation", "observation_config": obs_config},
            "controlled_vehicles": npcs,
            "simulation_frequency": int(simulation_frequency),
            "policy_frequency": 1.0 / self.dt,
            "duration": horizon * self.dt,
        }
        self.hw = self.scene_class(config=config, render_mode=render_mode)
        self.hw.fm_build = self._build
        n_features = len(obs_config.get("features") or KinematicObservation.FEATURES)
        box = spaces.Box(-np.inf, np.inf, shape=(observed_vehicles, n_features), dtype=np.float32)
        self._obs_spaces = {a: box for a in self.possible_agents}
        self._act_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._present = [True] * npcs

    def observation_space(self, agent):
        return self._obs_spaces[agent]

    def action_space(self, agent):
        return self._act_space

    # ---- the scene: subclasses place every vehicle from self.hw.np_random
    def _make_scene(self, env) -> tuple[Vehicle, list[Vehicle], list[Vehicle]]:
        """(player, every possible NPC, background cars), all drawn from env.np_random."""
        raise NotImplementedError

    def _build(self, env) -> None:
        player, npcs, background = self._make_scene(env)
        present = [v for v, on in zip(npcs, self._present) if on]
        self.player, self.npcs = player, npcs
        env.road.vehicles = [player, *present, *background]  # the absent NPCs are gone
        env.controlled_vehicles = present

    # ---- episodes
    def reset(self, seed=None, options=None):
        present = (options or {}).get("npcs_present", self.possible_agents)
        self._present = [a in present for a in self.possible_agents]
        self.agents = [a for a, on in zip(self.possible_agents, self._present) if on]
        self.hw.reset(seed=seed)
        self._views = [Kinematics(self.hw, self._obs_config, v) for v, on in zip(self.npcs, self._present) if on]
        self._player_view = Kinematics(self.hw, self._obs_config, self.player)
        self.t = 0
        self._player_done = False
        self._crashed = [False] * self.n
        self._start()
        return self._observe(), self._infos(None)

    def _start(self) -> None:
        """Per-episode quantities of a scene (goals), after the vehicles are placed."""

    def step(self, actions):
        hw = self.hw
        live = [i for i, on in enumerate(self._present) if on]
        zero = np.zeros(2, dtype=np.float32)
        acts = tuple(
            zero
            if self._crashed[i]
            else np.asarray(actions.get(self.possible_agents[i], zero), dtype=np.float32).reshape(2)
            for i in live
        )
        hw.time += self.dt
        hw._simulate(acts)  # highway-env's sub-steps: MultiAgentAction, road.act, road.step
        self.t += 1
        touches = hw.road.fm_touches
        player_crash = self.player.crashed and not self._player_done
        contact = [
            player_crash and self._present[i] and (id(self.player), id(v)) in touches for i, v in enumerate(self.npcs)
        ]
        new_crash = [
            self._present[i] and not self._crashed[i] and (v.crashed or contact[i]) for i, v in enumerate(self.npcs)
        ]
        arrived = self._arrived()
        late = not player_crash and not arrived and self.t >= self.horizon
        player_failed = player_crash or late
        kind = None if not player_failed or any(contact) else ("crash" if player_crash else "late")
        rewards = {}
        for i in live:
            a = self.possible_agents[i]
            if self._crashed[i]:
                rewards[a] = 0.0
                continue
            r = self._speed_term(self.npcs[i])
            if new_crash[i]:
                r -= self.collision_penalty
            rewards[a] = float(r)
        for i in live:
            self._crashed[i] = self._crashed[i] or new_crash[i]
        step = {
            "player_failed": player_failed,
            "failure_kind": kind,
            "contact": contact,
            "new_crash": new_crash,
            "player_action": [float(self.player.action["acceleration"]), float(self.player.action["steering"])],
        }
        obs = self._observe()
        infos = self._infos(step)
        ended = player_crash or arrived or self.t >= self.horizon
        terms = {a: bool(player_crash or arrived) for a in self.agents}
        truncs = {a: bool(ended and not (player_crash or arrived)) for a in self.agents}
        if ended:
            self._player_done = True
            self.agents = []
        return obs, rewards, terms, truncs, infos

    def _arrived(self) -> bool:
        raise NotImplementedError

    def _goal_distance(self, i: int) -> float:
        raise NotImplementedError

    def _speed_term(self, v: Vehicle) -> float:
        """-|s - npc_speed| / npc_speed in [-1, 0], s the speed along the NPC's lane; -1 off the road."""
        if not v.on_road:
            return -1.0
        lane = v.road.network.get_lane(v.target_lane_index)
        h = lane.heading_at(lane.local_coordinates(v.position)[0])
        s = float(v.velocity @ np.array([math.cos(h), math.sin(h)]))
        return -min(1.0, abs(s - self.npc_speed) / self.npc_speed)

    def _observe(self) -> dict:
        """Each present NPC's Kinematics observation (what hw.observation_type.observe() gives)."""
        live = [a for a, on in zip(self.possible_agents, self._present) if on]
        return {a: view.observe() for a, view in zip(live, self._views)}

    def _infos(self, step: dict | None) -> dict:
        p = self.player.position
        po = np.asarray(self._player_view.observe(), dtype=np.float64).reshape(-1)
        out = {}
        for i, a in enumerate(self.possible_agents):
            if not self._present[i]:
                continue
            q = self.npcs[i].position
            info = {
                "player_distance": float(np.hypot(*(q - p))),
                "position": (float(q[0]), float(q[1])),
                "player_position": (float(p[0]), float(p[1])),
                "goal_distance": self._goal_distance(i),
                "idle_reward": 0.0 if self._crashed[i] else self._speed_term(self.npcs[i]),
                "player_obs": po,
            }
            if step is not None:
                contact = bool(step["contact"][i])
                failed = bool(step["new_crash"][i]) or contact  # the player may hit an NPC crashed before
                info.update(
                    player_failed=bool(step["player_failed"]),
                    failure_kind=step["failure_kind"],
                    contact=contact,
                    npc_failed=failed,
                    npc_failure_kind="crash" if failed else None,
                    player_action=step["player_action"],
                )
            out[a] = info
        return out

    def render(self):
        if self.render_mode is None:
            return None
        hw = self.hw
        if hw.viewer is None:
            from highway_env.envs.common.graphics import EnvViewer

            hw.viewer = EnvViewer(hw)
        hw.viewer.observer_vehicle = self.player
        return hw.render()

    def close(self):
        self.hw.close()
