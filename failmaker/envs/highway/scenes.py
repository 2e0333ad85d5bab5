"""Two highway-env scenes as PettingZoo ParallelEnvs that follow FailMaker's env contract
(docs/worlds.md, "A PettingZoo environment as a world"): `--world highway-intersection` and
`--world highway-multilane` (short for `pettingzoo:failmaker.envs.highway.scenes:IntersectionEnv` /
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
  background car. At the intersection `npc_drive="yield"` also waits at the box's entry for crossing
  cars (vehicles.yield_gap: highway-env's IDM and `RegulatedRoad` let zero-action NPCs run into
  crossing cars). `npc_drive="raw"` (the worlds' first version): the command is the acceleration,
  so a zero action holds its speed whatever is ahead. The lane keeping pulls back: at the intersection
  (9 m/s, +-0.25 rad) an NPC swerves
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

import numpy as np
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle

from failmaker.envs.highway.base import _HighwayPZ
from failmaker.envs.highway.vehicles import BackgroundIDM, NPCVehicle, PlayerIDM, _HighwayScene, _IntersectionScene


class IntersectionEnv(_HighwayPZ):
    """highway-env's intersection-multi-agent-v1 with an IDM player and N straight-driving NPCs."""

    metadata = {"name": "highway-intersection", "render_modes": ["rgb_array"]}
    failure_text = {"crash": "crashes", "late": "does not reach its exit in time"}
    max_npcs = 3
    scene_class = _IntersectionScene

    def __init__(
        self,
        npcs: int = 2,
        horizon: int = 30,
        dt: float = 0.5,
        simulation_frequency: int = 10,
        vehicles_count: int = 0,
        observed_vehicles: int = 15,
        player_route: list = [0, 1],
        npc_speed: float = 9.0,
        max_speed: float = 15.0,
        collision_penalty: float = 5.0,
        acceleration_range: list = [-5.0, 5.0],
        steering_range: list = [-0.25, 0.25],
        npc_drive: str = "idm",
        render_mode: str | None = None,
    ):
        self.npc_drive = _drive(npc_drive, ("raw", "idm", "yield"))
        route = [int(x) for x in player_route]
        if len(route) != 2 or route[0] == route[1] or not all(0 <= x < 4 for x in route):
            raise ValueError(
                f"player_route must be [approach, exit], two different numbers in 0..3, got {player_route!r}"
            )
        self.player_route = route
        self._setup(
            npcs,
            horizon,
            dt,
            simulation_frequency,
            vehicles_count,
            observed_vehicles,
            npc_speed,
            max_speed,
            collision_penalty,
            acceleration_range,
            steering_range,
            render_mode,
            {"spawn_probability": 0.0, "initial_vehicle_count": 0, "destination": f"o{route[1]}"},
        )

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
            if v.drive != "raw":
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


def _drive(v: str, allowed=("raw", "idm")) -> str:
    if v not in allowed:
        raise ValueError(f"npc_drive must be one of {', '.join(map(repr, allowed))}, got {v!r}")
    return v


class MultilaneEnv(_HighwayPZ):
    """highway-env's highway-v0 with an IDM player, N NPCs around it and a few background cars."""

    metadata = {"name": "highway-multilane", "render_modes": ["rgb_array"]}
    failure_text = {"crash": "crashes", "late": "falls behind its schedule"}
    scene_class = _HighwayScene

    def __init__(
        self,
        npcs: int = 2,
        horizon: int = 30,
        dt: float = 0.5,
        simulation_frequency: int = 10,
        vehicles_count: int = 2,
        observed_vehicles: int = 5,
        lanes_count: int = 3,
        player_speed: float = 25.0,
        player_goal: float = 300.0,
        npc_speed: float = 25.0,
        max_speed: float = 35.0,
        collision_penalty: float = 5.0,
        acceleration_range: list = [-5.0, 5.0],
        steering_range: list = [-0.15, 0.15],
        npc_drive: str = "idm",
        render_mode: str | None = None,
    ):
        self.npc_drive = _drive(npc_drive)
        if not isinstance(lanes_count, int) or lanes_count < 1:
            raise ValueError(f"lanes_count must be an integer >= 1, got {lanes_count!r}")
        self.lanes_count, self.player_speed, self.player_goal = lanes_count, float(player_speed), float(player_goal)
        self._setup(
            npcs,
            horizon,
            dt,
            simulation_frequency,
            vehicles_count,
            observed_vehicles,
            npc_speed,
            max_speed,
            collision_penalty,
            acceleration_range,
            steering_range,
            render_mode,
            {"lanes_count": lanes_count, "vehicles_count": vehicles_count},
        )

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
