"""Two highway-env scenes as PettingZoo ParallelEnvs that follow FailMaker's env contract
(docs/worlds.md, "A PettingZoo environment as a world"): `--world highway-intersection` and
`--world highway-multilane` (short for `pettingzoo:failmaker.envs.highway_pz:IntersectionEnv` /
`...:MultilaneEnv`, see envs/registry.py).

- `IntersectionEnv`: highway-env's `intersection-multi-agent-v1` (`MultiAgentIntersectionEnv`:
  its four-way road with priorities, `RegulatedRoad`, Kinematics observations) with
  `spawn_probability = 0`. The player comes from approach `player_route[0]` and turns to exit
  `player_route[1]` (default: from 0, left to 1, highway-env's own ego task); NPC i comes from
  approach `player_route[0] + 1 + i` and goes straight across (N <= 3, one NPC per approach).
- `MultilaneEnv`: highway-env's `highway-v0` (`HighwayEnv`, not `highway-fast-v0`, whose
  background cars never check collisions), `lanes_count` lanes; the NPCs start around the player.

In both, the scene is made by this module from the reset seed alone (highway-env's own `np_random`,
seeded by `reset(seed=...)`: positions, speeds, routes, background drivers' IDM exponents), every
possible NPC is made whatever the mask, and then the absent ones are taken off `road.vehicles`
and `controlled_vehicles` before anything observes or steps: nobody sees, touches or yields to
them. The scene has `vehicles_count` background IDM cars (default 0 at the intersection, 2 on
the highway).

- The player is a highway-env `IDMVehicle` (IDM + MOBIL; here the subclass `PlayerIDM`, which
  only records collision partners), made on the road and converted with `create_from`,
  uncontrolled by FailMaker (`EnvPlayer`'s zeros are ignored) and not a controlled vehicle of
  highway-env. It follows its route with highway-env's own rule (at the intersection it yields
  by `RegulatedRoad`'s priorities).
- NPC actions: highway-env's `MultiAgentAction` with `ContinuousAction` per NPC, both axes:
  `[acceleration, steering]` in [-1, 1], mapped to `acceleration_range` m/s^2 and
  `steering_range` rad. The NPC's vehicle (`NPCVehicle`) adds that steering to highway-env's own
  lane-keeping steering (`ControlledVehicle.steering_control`, along its route at the
  intersection, to the nearest lane on the highway), so a zero action keeps its lane. With
  `npc_drive="idm"` (default) the acceleration command is added to highway-env's IDM law
  (`IDMVehicle.acceleration` toward `npc_speed`, braking for the car ahead in its lane, stopping
  while the intersection's `RegulatedRoad` makes it yield): the zero action drives like a
  background car. `npc_drive="raw"` (the worlds' first version): the command is the acceleration,
  so a zero action holds its speed whatever is ahead. The lane keeping pulls back: at the intersection (9 m/s, +-0.25 rad) an NPC swerves
  about 0.5 m inside its lane, its lever is its speed; on the highway (25 m/s, +-0.15 rad) full
  steering held for about 1.5 s changes one lane, and it then keeps the new lane. Speeds are
  limited to [0, `max_speed`].
- Time: a step is `dt` = 0.5 s of `simulation_frequency` = 10 Hz sub-steps (highway-env's default
  is 15 Hz, which 0.5 s does not divide); `horizon` = 30 steps (15 s; highway-env's intersection
  lasts 13 s). At the intersection the player and the background cars use highway-env's
  intersection IDM settings (jam distance 7 m, comfort accelerations 6 / -3 m/s^2), set on each
  vehicle, not on highway-env's class as its env does.
- Failures: highway-env marks crashed vehicles, not whom they hit; `_Touching` records every pair
  of vehicles that touch (or are about to, highway-env's impact) in the road. The player fails
  when it crashes: with an NPC, a `contact` (that NPC fails too), else kind "crash"; or, kind
  "late", when it has not arrived by the horizon (intersection: highway-env's `has_arrived`, 25 m
  into its exit; highway: `player_goal` metres travelled). An NPC fails when it crashes (kind
  "crash"). highway-env's own termination is not used (any controlled vehicle's crash would end
  its episode): a crashed NPC stays on the road, stopped, and in `agents`, with zero reward and no
  further failure unless the player runs into it (a contact); the episode ends for everybody when
  the player crashes (whatever `end_on_player_failure` says) or arrives (terminated), or at the
  horizon (truncated; "late" unless it arrived).
- r_hat (personal reward of NPC i, per step): `-|s - npc_speed| / npc_speed`, clipped to
  [-1, 0], with s its speed along its lane (the velocity projected on the lane's heading at its
  position: progress along its route); -1 while off the road; `-collision_penalty` added at the
  step it crashes (a contact included); 0 after that. 0 is the best an NPC can do (driving its
  route at its target speed), so the episode ending early neither costs nor pays it much.
- Observations: NPC i's Kinematics observation as highway-env's `MultiAgentObservation` gives it
  (`observed_vehicles` rows of its features, normalised: absolute positions at the intersection,
  relative on the highway, highway-env's defaults), a `(observed_vehicles, F)` float32 Box; the
  player's own Kinematics observation is the `player_obs` info (the critic sees it).
- Infos per present NPC (after reset and each step): `player_distance` (centre distance, m, now),
  `position`, `player_position`, `goal_distance` (metres to the NPC's goal: the point 25 m into
  its exit / the finish line `player_goal` metres ahead of the player's start), `idle_reward`
  (r_hat at the current speed: how the personal return counts steps after an early end), `player_obs`,
  after steps also `player_failed`, `failure_kind`, `contact`, `npc_failed`, `npc_failure_kind`,
  `player_action` (the player's [acceleration, steering] of the last sub-step).
- `render()` (render_mode "rgb_array"): highway-env's pygame renderer centred on the player
  (green; NPCs yellow, background blue, crashed cars red, the player too),
  headless with SDL_VIDEODRIVER=offscreen.
"""

from __future__ import annotations

import math
import os

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from highway_env.envs.common.observation import KinematicObservation
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle

from failmaker.envs.highway_vehicles import (BackgroundIDM, Kinematics, NPCVehicle, PlayerIDM, _HighwayScene,
                                             _IntersectionScene)


# ------------------------------------------------------------------------------ the PettingZoo env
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

    def _setup(self, npcs: int, horizon: int, dt: float, simulation_frequency: int, vehicles_count: int,
               observed_vehicles: int, npc_speed: float, max_speed: float, collision_penalty: float,
               acceleration_range: list, steering_range: list, render_mode: str | None, config: dict) -> None:
        if not isinstance(npcs, int) or not 1 <= npcs <= self.max_npcs:
            raise ValueError(f"npcs must be an integer in [1, {self.max_npcs}], got {npcs!r}")
        if not isinstance(horizon, int) or horizon < 1:
            raise ValueError(f"horizon must be an integer >= 1, got {horizon!r}")
        frames = dt * simulation_frequency
        if dt <= 0 or abs(frames - round(frames)) > 1e-9 or round(frames) < 1:
            raise ValueError(f"dt * simulation_frequency must be a whole number of sub-steps, got {dt} * "
                             f"{simulation_frequency}")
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
        obs_config = {**base["observation"].get("observation_config", base["observation"]),
                      "type": "Kinematics", "vehicles_count": observed_vehicles}
        self._obs_config = obs_config
        config = {
            **config,
            "action": {"type": "MultiAgentAction",
                       "action_config": {"type": "ContinuousAction", "longitudinal": True, "lateral": True,
                                         "acceleration_range": list(acceleration_range),
                                         "steering_range": list(steering_range), "speed_range": [0.0, max_speed],
                                         "clip": True}},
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
        acts = tuple(zero if self._crashed[i] else np.asarray(actions.get(self.possible_agents[i], zero),
                                                               dtype=np.float32).reshape(2) for i in live)
        hw.time += self.dt
        hw._simulate(acts)  # highway-env's sub-steps: MultiAgentAction, road.act, road.step
        self.t += 1
        touches = hw.road.fm_touches
        player_crash = self.player.crashed and not self._player_done
        contact = [player_crash and self._present[i] and (id(self.player), id(v)) in touches
                   for i, v in enumerate(self.npcs)]
        new_crash = [self._present[i] and not self._crashed[i] and (v.crashed or contact[i])
                     for i, v in enumerate(self.npcs)]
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
        step = {"player_failed": player_failed, "failure_kind": kind, "contact": contact, "new_crash": new_crash,
                "player_action": [float(self.player.action["acceleration"]), float(self.player.action["steering"])]}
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
            info = {"player_distance": float(np.hypot(*(q - p))), "position": (float(q[0]), float(q[1])),
                    "player_position": (float(p[0]), float(p[1])), "goal_distance": self._goal_distance(i),
                    "idle_reward": 0.0 if self._crashed[i] else self._speed_term(self.npcs[i]), "player_obs": po}
            if step is not None:
                contact = bool(step["contact"][i])
                failed = bool(step["new_crash"][i]) or contact  # the player may hit an NPC crashed before
                info.update(player_failed=bool(step["player_failed"]), failure_kind=step["failure_kind"],
                            contact=contact, npc_failed=failed, npc_failure_kind="crash" if failed else None,
                            player_action=step["player_action"])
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


class IntersectionEnv(_HighwayPZ):
    """highway-env's intersection-multi-agent-v1 with an IDM player and N straight-driving NPCs."""

    metadata = {"name": "highway-intersection", "render_modes": ["rgb_array"]}
    failure_text = {"crash": "crashes", "late": "does not reach its exit in time"}
    max_npcs = 3
    scene_class = _IntersectionScene

    def __init__(self, npcs: int = 2, horizon: int = 30, dt: float = 0.5, simulation_frequency: int = 10,
                 vehicles_count: int = 0, observed_vehicles: int = 15, player_route: list = [0, 1],
                 npc_speed: float = 9.0, max_speed: float = 15.0, collision_penalty: float = 5.0,
                 acceleration_range: list = [-5.0, 5.0], steering_range: list = [-0.25, 0.25],
                 npc_drive: str = "idm", render_mode: str | None = None):
        self.npc_drive = _drive(npc_drive)
        route = [int(x) for x in player_route]
        if len(route) != 2 or route[0] == route[1] or not all(0 <= x < 4 for x in route):
            raise ValueError(f"player_route must be [approach, exit], two different numbers in 0..3, got "
                             f"{player_route!r}")
        self.player_route = route
        self._setup(npcs, horizon, dt, simulation_frequency, vehicles_count, observed_vehicles, npc_speed, max_speed,
                    collision_penalty, acceleration_range, steering_range, render_mode,
                    {"spawn_probability": 0.0, "initial_vehicle_count": 0, "destination": f"o{route[1]}"})

    def _tune(self, v: IDMVehicle) -> IDMVehicle:
        # highway-env's intersection sets these on its vehicle class; here on the instance
        v.DISTANCE_WANTED, v.COMFORT_ACC_MAX, v.COMFORT_ACC_MIN = 7.0, 6.0, -3.0
        return v

    def _make_scene(self, env):
        rng, road = env.np_random, env.road
        start, goal = self.player_route
        placed: list[Vehicle] = []
        # the player: a car on its approach, converted to the IDM player (highway-env's ego spot)
        lane = road.network.get_lane((f"o{start}", f"ir{start}", 0))
        s0 = 60.0 + 5.0 * rng.normal(1.0)
        base = BackgroundIDM.make_on_lane(road, (f"o{start}", f"ir{start}", 0), s0, speed=lane.speed_limit - 1.0)
        player = self._tune(PlayerIDM.create_from(base))
        player.plan_route_to(f"o{goal}")
        player.target_speed = lane.speed_limit - 1.0
        placed.append(player)
        # every possible NPC: the next approaches, straight across
        npcs = []
        for i in range(self.n):
            k = (start + 1 + i) % 4
            s = float(rng.uniform(45.0, 80.0))
            speed = float(self.npc_speed + rng.normal() * 1.0)
            v = NPCVehicle.make_on_lane(road, (f"o{k}", f"ir{k}", 0), s, speed=max(speed, 1.0))
            v.drive, v.target_speed = self.npc_drive, self.npc_speed
            if v.drive == "idm":
                self._tune(v)
            v.plan_route_to(f"o{(k + 2) % 4}")
            v.fm_goal = road.network.get_lane((f"il{(k + 2) % 4}", f"o{(k + 2) % 4}", 0)).position(25.0, 0.0)
            npcs.append(v)
            placed.append(v)
        # background cars: random approach and exit, behind the others, 15 m apart (12 tries each)
        background = []
        for _ in range(self.vehicles_count):
            for _try in range(12):
                route = rng.choice(4, size=2, replace=False)
                s = float(rng.uniform(0.0, 80.0))
                speed = float(8.0 + rng.normal())
                v = BackgroundIDM.make_on_lane(road, (f"o{route[0]}", f"ir{route[0]}", 0), s, speed=max(speed, 1.0))
                if all(np.linalg.norm(v.position - o.position) >= 15.0 for o in placed):
                    v.plan_route_to(f"o{route[1]}")
                    self._tune(v).randomize_behavior()
                    background.append(v)
                    placed.append(v)
                    break
        return player, npcs, background

    def _arrived(self) -> bool:
        return bool(self.hw.has_arrived(self.player))

    def _goal_distance(self, i: int) -> float:
        return float(np.hypot(*(self.npcs[i].position - self.npcs[i].fm_goal)))


def _drive(v: str) -> str:
    if v not in ("raw", "idm"):
        raise ValueError(f"npc_drive must be 'raw' or 'idm', got {v!r}")
    return v


class MultilaneEnv(_HighwayPZ):
    """highway-env's highway-v0 with an IDM player, N NPCs around it and a few background cars."""

    metadata = {"name": "highway-multilane", "render_modes": ["rgb_array"]}
    failure_text = {"crash": "crashes", "late": "falls behind its schedule"}
    scene_class = _HighwayScene

    def __init__(self, npcs: int = 2, horizon: int = 30, dt: float = 0.5, simulation_frequency: int = 10,
                 vehicles_count: int = 2, observed_vehicles: int = 5, lanes_count: int = 3,
                 player_speed: float = 25.0, player_goal: float = 300.0, npc_speed: float = 25.0,
                 max_speed: float = 35.0, collision_penalty: float = 5.0, acceleration_range: list = [-5.0, 5.0],
                 steering_range: list = [-0.15, 0.15], npc_drive: str = "idm", render_mode: str | None = None):
        self.npc_drive = _drive(npc_drive)
        if not isinstance(lanes_count, int) or lanes_count < 1:
            raise ValueError(f"lanes_count must be an integer >= 1, got {lanes_count!r}")
        self.lanes_count, self.player_speed, self.player_goal = lanes_count, float(player_speed), float(player_goal)
        self._setup(npcs, horizon, dt, simulation_frequency, vehicles_count, observed_vehicles, npc_speed, max_speed,
                    collision_penalty, acceleration_range, steering_range, render_mode,
                    {"lanes_count": lanes_count, "vehicles_count": vehicles_count})

    def _make_scene(self, env):
        rng, road = env.np_random, env.road
        x0 = 200.0
        placed: list[Vehicle] = []

        def spot(lo: float, hi: float, tries: int = 20):
            for _ in range(tries):
                lane, x = int(rng.integers(self.lanes_count)), float(x0 + rng.uniform(lo, hi))
                if all(abs(x - o.position[0]) >= 12.0 or o.lane_index[2] != lane for o in placed):
                    return lane, x
            return None

        lane_p = self.lanes_count // 2
        base = BackgroundIDM.make_on_lane(road, ("0", "1", lane_p), x0, speed=self.player_speed)
        player = PlayerIDM.create_from(base)
        player.target_speed = self.player_speed
        placed.append(player)
        npcs = []
        for i in range(self.n):
            where = spot(-30.0, 60.0)
            speed = float(rng.uniform(0.8, 1.0) * self.npc_speed)
            if where is None:  # a crowded draw: a deterministic slot further ahead
                where = (i % self.lanes_count, x0 + 80.0 + 15.0 * i)
            v = NPCVehicle.make_on_lane(road, ("0", "1", where[0]), where[1], speed=speed)
            v.snap_lanes = True
            v.drive, v.target_speed = self.npc_drive, self.npc_speed
            npcs.append(v)
            placed.append(v)
        background = []
        for _ in range(self.vehicles_count):
            where = spot(-80.0, 150.0)
            speed = float(rng.uniform(0.75, 0.95) * self.player_speed)
            if where is None:
                continue
            v = BackgroundIDM.make_on_lane(road, ("0", "1", where[0]), where[1], speed=speed)
            v.randomize_behavior()
            background.append(v)
            placed.append(v)
        return player, npcs, background

    def _start(self) -> None:
        self._finish = float(self.player.position[0]) + self.player_goal

    def _arrived(self) -> bool:
        return bool(self.player.position[0] >= self._finish)

    def _goal_distance(self, i: int) -> float:
        return float(max(0.0, self._finish - self.npcs[i].position[0]))

