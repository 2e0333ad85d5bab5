"""The highway-env pieces of envs/highway_pz.py's PettingZoo scenes: vehicles that record whom
they touch (the player, background cars, NPCs driven by FailMaker's commands), a pandas-free
Kinematics observation, and the highway-env envs whose vehicles those scenes place."""

from __future__ import annotations

import numpy as np
from highway_env.envs.common.observation import KinematicObservation
from highway_env.envs.highway_env import HighwayEnv
from highway_env.envs.intersection_env import MultiAgentIntersectionEnv
from highway_env.road.lane import AbstractLane
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.controller import ControlledVehicle
from highway_env.vehicle.kinematics import Vehicle


# ------------------------------------------------------------------------------------ vehicles
class _Touching:
    """Records who touches whom: highway-env's collision check (`_is_colliding`, called by
    `handle_collisions` for each pair the road checks) reports intersecting or about-to-intersect
    rectangles; both vehicles of such a pair crash. The pair goes into `road.fm_touches`."""

    def _is_colliding(self, other, dt):
        out = super()._is_colliding(other, dt)
        if (out[0] or out[1]) and getattr(other, "solid", False) and getattr(self, "solid", False):
            log = getattr(self.road, "fm_touches", None)
            if log is not None:
                log.add((id(self), id(other)))
                log.add((id(other), id(self)))
        return out


class PlayerIDM(_Touching, IDMVehicle):
    """The player: highway-env's IDMVehicle (IDM + MOBIL), recording its collision partners."""

    color = (50, 200, 0)  # drawn green (highway-env's ego colour); NPCs yellow, background blue, crashed red


class BackgroundIDM(_Touching, IDMVehicle):
    """A background car: highway-env's IDMVehicle, recording its collision partners."""


class NPCVehicle(_Touching, ControlledVehicle):
    """An NPC: the ContinuousAction command (acceleration, steering) is applied on top of
    highway-env's lane-keeping steering, recomputed at every simulation sub-step; with
    `drive = "idm"` the acceleration command is added to highway-env's IDM acceleration (its
    `IDMVehicle.acceleration` law toward `target_speed`, braking for the car ahead in its lane,
    and stopping while highway-env's intersection rules make it yield), so the zero action
    drives like a background car."""

    snap_lanes = False  # True: keep the nearest lane (the highway), False: the route's lanes
    drive = "raw"  # "raw": the command is the acceleration; "idm": a residual on IDM's; "yield": on IDM's
    # that also waits at the intersection's entry (yield_gap)
    # IDMVehicle's constants and gap law, for IDMVehicle.acceleration called on this vehicle
    ACC_MAX, COMFORT_ACC_MAX, COMFORT_ACC_MIN = (
        IDMVehicle.ACC_MAX,
        IDMVehicle.COMFORT_ACC_MAX,
        IDMVehicle.COMFORT_ACC_MIN,
    )
    DISTANCE_WANTED, TIME_WANTED, DELTA = IDMVehicle.DISTANCE_WANTED, IDMVehicle.TIME_WANTED, IDMVehicle.DELTA
    desired_gap = IDMVehicle.desired_gap

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.command = {"acceleration": 0.0, "steering": 0.0}

    def idm_acceleration(self) -> float:
        front, rear = self.road.neighbour_vehicles(self, self.lane_index)
        a = IDMVehicle.acceleration(self, ego_vehicle=self, front_vehicle=front, rear_vehicle=rear)
        if self.drive == "yield":
            gap = yield_gap(self)
            if gap is not None:  # IDM's brake for a stopped car at the box's entry
                s_star = (
                    self.DISTANCE_WANTED / 2
                    + self.speed * self.TIME_WANTED
                    + self.speed**2 / (2 * np.sqrt(self.ACC_MAX * -self.COMFORT_ACC_MIN))
                )
                a = min(a, self.ACC_MAX * (1 - (s_star / max(gap, 0.1)) ** 2))
        return float(np.clip(a, -self.ACC_MAX, self.ACC_MAX))

    def act(self, action: dict | str | None = None) -> None:
        if isinstance(action, dict):  # ContinuousAction, once per policy step: keep the command
            self.command = {"acceleration": float(action["acceleration"]), "steering": float(action["steering"])}
            return
        self.follow_road()
        if self.snap_lanes:
            self.target_lane_index = self.lane_index
        steering = self.steering_control(self.target_lane_index) + self.command["steering"]
        accel = self.command["acceleration"] + (self.idm_acceleration() if self.drive != "raw" else 0.0)
        Vehicle.act(
            self,
            {
                "steering": float(np.clip(steering, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE)),
                "acceleration": accel,
            },
        )


# ---------------------------------------------------------------- yielding at the intersection
V_GO = 4.0  # m/s: the speed a waiting car is taken to start at (so a stopped car is not taken to stay)
T_MARGIN = 1.0  # s: kept between leaving a conflict zone and another car reaching it
BRAKE = 6.0  # m/s^2: beyond this braking an NPC at the entry drives on (committed)


def _in_box(v) -> bool:
    """Is v on one of the intersection's inner lanes (highway-env's ("ir<k>", "il<j>", 0))?"""
    return v.lane_index[0].startswith("ir")


def _to_entry(v) -> float:
    """The distance from v's front to the end of its lane (on an approach: the box's entry)."""
    return v.lane.length - v.lane.local_coordinates(v.position)[0] - v.LENGTH / 2


def _box_lane(v) -> tuple | None:
    """The lane v crosses the intersection on, or None."""
    if _in_box(v):
        return v.lane_index
    if v.lane_index[1].startswith("ir") and v.route:
        later = [li for li in v.route if li[0] == v.lane_index[1]]
        return later[0] if later else None
    return None


def _conflicts(road, a: tuple, b: tuple) -> bool:
    """Do box lanes a and b come closer than a car's width plus 0.5 m (cached per road)?"""
    cache = road.__dict__.setdefault("fm_conflicts", {})
    if (a, b) not in cache:
        la, lb = road.network.get_lane(a), road.network.get_lane(b)
        pa = np.array([la.position(s, 0) for s in np.linspace(0, la.length, 40)])
        pb = np.array([lb.position(s, 0) for s in np.linspace(0, lb.length, 40)])
        near = np.min(np.linalg.norm(pa[:, None] - pb[None], axis=-1)) < Vehicle.WIDTH + 0.5
        cache[(a, b)] = cache[(b, a)] = bool(near)
    return cache[(a, b)]


def yield_gap(v) -> float | None:
    """The distance from v's front to the intersection's entry where v must wait there, else None.
    v waits for a car in the box on a lane that crosses or joins its own, and for one that reaches
    the box before v would have left it (v taken to go at >= V_GO, the other too), unless that
    other car is a yielding NPC that gives way to v (the lane's priority, then the one nearer the
    box goes first); the player and background cars are always given way to. Once v cannot stop
    before the entry at BRAKE, or is in the box, it drives on."""
    mine = _box_lane(v)
    if mine is None or _in_box(v):
        return None
    d = _to_entry(v)
    if d < v.speed**2 / (2 * BRAKE):
        return None
    box = v.road.network.get_lane(mine)
    t_clear = (d + box.length + v.LENGTH) / max(v.speed, V_GO) + T_MARGIN
    for u in v.road.vehicles:
        theirs = None if u is v else _box_lane(u)
        if theirs is None or not _conflicts(v.road, mine, theirs):
            continue
        if _in_box(u):
            return d  # in the box on a crossing lane
        d_u = _to_entry(u)
        if d_u / max(u.speed, V_GO) > t_clear:
            continue  # v is through before u arrives
        if getattr(u, "drive", None) == "yield":
            pv, pu = box.priority, u.road.network.get_lane(theirs).priority
            if (pv, -d) > (pu, -d_u):
                continue  # u gives way to v
        return d
    return None


# ------------------------------------------------------------------------------ observations
class Kinematics:
    """highway-env's `KinematicObservation.observe()` of `observer`, computed without pandas (the
    same rows, order, normalisation, clipping and zero padding, from the same config, several times
    faster; tests/test_highway_pz.py checks that both give identical arrays). Only the "sorted" order."""

    def __init__(self, env, config: dict, observer: Vehicle):
        self.env, self.observer = env, observer
        self.features = list(config.get("features") or KinematicObservation.FEATURES)
        self.count = int(config.get("vehicles_count", 5))
        self.features_range = config.get("features_range")
        self.absolute = bool(config.get("absolute", False))
        self.normalize = bool(config.get("normalize", True))
        self.clip = bool(config.get("clip", True))
        self.see_behind = bool(config.get("see_behind", False))
        self.observe_intentions = bool(config.get("observe_intentions", False))
        self.include_obstacles = bool(config.get("include_obstacles", True))
        if config.get("order", "sorted") != "sorted":
            raise ValueError("Kinematics observations: only order 'sorted' (shuffled draws from the scene's RNG)")

    def observe(self) -> np.ndarray:
        ego, road = self.observer, self.env.road
        rows = [ego.to_dict()]
        close = road.close_objects_to(
            ego,
            self.env.PERCEPTION_DISTANCE,
            count=self.count - 1,
            see_behind=self.see_behind,
            sort=True,
            vehicles_only=not self.include_obstacles,
        )
        if close:
            origin = ego if not self.absolute else None
            rows += [v.to_dict(origin, observe_intentions=self.observe_intentions) for v in close[-self.count + 1 :]]
        obs = np.array([[r[f] for f in self.features] for r in rows], dtype=np.float64)
        if self.normalize:
            if not self.features_range:  # highway-env's default ranges, fixed at the first observation
                side_lanes = road.network.all_side_lanes(ego.lane_index)
                self.features_range = {
                    "x": [-5.0 * Vehicle.MAX_SPEED, 5.0 * Vehicle.MAX_SPEED],
                    "y": [-AbstractLane.DEFAULT_WIDTH * len(side_lanes), AbstractLane.DEFAULT_WIDTH * len(side_lanes)],
                    "vx": [-2 * Vehicle.MAX_SPEED, 2 * Vehicle.MAX_SPEED],
                    "vy": [-2 * Vehicle.MAX_SPEED, 2 * Vehicle.MAX_SPEED],
                }
            for feature, (lo, hi) in self.features_range.items():
                if feature in self.features:
                    k = self.features.index(feature)
                    obs[:, k] = -1 + (obs[:, k] - lo) * (1 - -1) / (hi - lo)  # highway_env.utils.lmap
                    if self.clip:
                        obs[:, k] = np.clip(obs[:, k], -1, 1)
        if obs.shape[0] < self.count:
            obs = np.concatenate([obs, np.zeros((self.count - obs.shape[0], len(self.features)))])
        return obs.astype(np.float32)


# ------------------------------------------------------------------------------ highway-env scenes
class _SceneMixin:
    """highway-env env whose vehicles this module places (`fm_build(env)`), and whose rewards,
    terminations and infos are not used (the PettingZoo env decides them)."""

    fm_build = None

    def _place(self) -> None:
        self.controlled_vehicles = []
        self.road.fm_touches = set()
        if self.fm_build is not None:
            self.fm_build(self)

    def _reward(self, action) -> float:
        return 0.0

    def _rewards(self, action) -> dict:
        return {}

    def _is_terminated(self) -> bool:
        return False

    def _is_truncated(self) -> bool:
        return False

    def _info(self, obs, action=None) -> dict:
        return {}


class _IntersectionScene(_SceneMixin, MultiAgentIntersectionEnv):
    def _make_vehicles(self, n_vehicles: int = 0) -> None:
        self._place()


class _HighwayScene(_SceneMixin, HighwayEnv):
    def _create_vehicles(self) -> None:
        self._place()
