"""A complete FailMaker world in one file: a one-lane pedestrian crossing (docs/worlds.md).

The player is a car driving along y = 0 from x = car_start to x = car_goal. Its rule
(`BrakingDriver`) keeps car_speed and brakes for any pedestrian *inside its lane* ahead, hard
enough to stop short of them. The NPCs are pedestrians who start on a sidewalk and want to get
to the opposite one; each wants to reach its goal, without being touched. A pedestrian's
action is a deviation from walking straight there (the zero action walks straight).

The car fails when it
- touches a pedestrian (both fail: not a natural failure),
- brakes harder than `hard_brake` m/s^2 (an emergency stop: hit kind "hard_brake"), or
- has not reached car_goal after `horizon` steps (hit kind "late").
A pedestrian who steps into the lane just inside the car's stopping distance makes it stop hard
without being touched: a natural failure of a rule that reacts only to people already in its lane.

Run it (from the repository root):
    failmaker check-world examples/crossing.py:CrossingWorld --npcs 2
    failmaker train --world examples/crossing.py:CrossingWorld --npcs 2 --out runs/crossing
    failmaker evaluate runs/crossing
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from failmaker.envs import World, WorldConfig

CAR_LENGTH, CAR_WIDTH = 4.5, 1.8


@dataclass
class CrossingConfig(WorldConfig):
    """Every field is a --world-opt KEY=VALUE (npcs, horizon, end_on_player_failure: WorldConfig)."""

    horizon: int = 40  # T: 10 s at dt 0.25
    dt: float = 0.25  # seconds per step
    car_start: float = -30.0  # m
    car_goal: float = 40.0  # m: the car is done there
    car_speed: float = 10.0  # m/s, the car's cruise speed (36 km/h)
    max_brake: float = 8.0  # m/s^2 at player action -1 (and max acceleration at +1)
    hard_brake: float = 6.0  # m/s^2: braking harder than this is an emergency stop, a failure
    ped_speed: float = 1.5  # m/s at NPC action magnitude 1
    ped_radius: float = 0.3  # m
    lane_half_width: float = 1.75  # m; sidewalks beyond
    sidewalk: tuple[float, float] = (2.5, 5.0)  # |y| range where pedestrians start
    ped_x: tuple[float, float] = (-5.0, 25.0)  # x range where pedestrians start
    collision_penalty: float = 10.0  # personal reward lost per step touching the car or another pedestrian

    def __post_init__(self) -> None:
        super().__post_init__()
        from failmaker.errors import ConfigError

        for name in ("dt", "car_speed", "max_brake", "hard_brake", "ped_speed", "ped_radius", "lane_half_width"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not self.car_goal > self.car_start:
            raise ConfigError("car_goal must lie beyond car_start")
        self.sidewalk = tuple(float(v) for v in self.sidewalk)
        self.ped_x = tuple(float(v) for v in self.ped_x)


class CrossingWorld(World):
    """B copies of the crossing; agent 0 the car, 1..N pedestrians."""

    name = "crossing"
    Config = CrossingConfig
    hit_kinds = ("hard_brake", "late")
    hit_text = {"hard_brake": "brakes hard (emergency stop)", "late": "arrives too late"}
    default_player = f"{__file__}:BrakingDriver"
    train_defaults = {"episodes": 3000, "hidden": (64, 64), "actor_zero_init": True}  # actors start walking straight
    grid_npcs = (1, 2)
    length_unit = 5.0  # catalog distances in units of 5 m
    player_action_dim = 1  # the car's acceleration
    action_dim = 2  # a pedestrian's deviation (x, y) from walking straight to its goal

    def __init__(self, config: CrossingConfig, batch: int = 1):
        super().__init__(config, batch)
        self.player_obs_dim = 2 + 5 * self.n  # car x, v; per pedestrian dx, y, vx, vy, present
        self.npc_obs_dim = 9 + 2 * (self.n - 1)  # own x, y, vx, vy, goal offset, car offset and speed; others
        self.state_dim = self.player_obs_dim + self.n * self.npc_obs_dim
        self.contact_reach = CAR_WIDTH / 2 + config.ped_radius

    # ---- episodes
    def sample_initial_states(self, rng, batch):
        c = self.cfg
        side = np.where(rng.random((batch, self.A)) < 0.5, -1.0, 1.0)
        y = side * rng.uniform(*c.sidewalk, size=(batch, self.A))
        x = rng.uniform(*c.ped_x, size=(batch, self.A))
        x[:, 0], y[:, 0] = c.car_start, 0.0
        zeros = np.zeros((batch, self.A))
        v = zeros.copy()
        v[:, 0] = c.car_speed
        return {"x": x, "y": y, "vx": v, "vy": zeros}

    def reset(self, init, present=None):
        self.x, self.y = np.array(init["x"], dtype=float), np.array(init["y"], dtype=float)
        self.vx, self.vy = np.array(init["vx"], dtype=float), np.array(init["vy"], dtype=float)
        self.B = self.x.shape[0]
        self.goal_y = -self.y[:, 1:]  # the opposite sidewalk
        self.goal_x = self.x[:, 1:].copy()
        self.present = np.ones((self.B, self.A), dtype=bool) if present is None else np.array(present, dtype=bool)
        self.present[:, 0] = True
        self.t = 0

    def step(self, a0, a):
        c = self.cfg
        pres = self.present[:, 1:]
        acc = np.clip(a0[:, 0], -1.0, 1.0) * c.max_brake
        v = np.maximum(self.vx[:, 0] + acc * c.dt, 0.0)
        self.x[:, 0] += v * c.dt
        self.vx[:, 0] = v
        # a pedestrian's action is a deviation from walking straight to its goal (a = 0 walks
        # there at ped_speed, slowing within 0.5 m): the NPC starts competent and learns only
        # how to deviate (docs/worlds.md, "Give NPCs a competent zero action")
        gx, gy = self.goal_x - self.x[:, 1:], self.goal_y - self.y[:, 1:]
        dist = np.maximum(np.hypot(gx, gy), 1e-9)
        walk = np.minimum(dist / 0.5, 1.0) / dist
        ux, uy = gx * walk + a[:, :, 0], gy * walk + a[:, :, 1]
        norm = np.maximum(np.hypot(ux, uy), 1.0)
        self.vx[:, 1:] = np.where(pres, ux / norm * c.ped_speed, 0.0)
        self.vy[:, 1:] = np.where(pres, uy / norm * c.ped_speed, 0.0)
        self.x[:, 1:] += self.vx[:, 1:] * c.dt
        self.y[:, 1:] = np.clip(self.y[:, 1:] + self.vy[:, 1:] * c.dt, -3 * c.sidewalk[1], 3 * c.sidewalk[1])
        self.t += 1
        # contacts: car rectangle against pedestrian discs, pedestrians against each other
        touch = np.zeros((self.B, self.A, self.A), dtype=bool)
        car = (
            (np.abs(self.x[:, 1:] - self.x[:, :1]) < CAR_LENGTH / 2 + c.ped_radius)
            & (np.abs(self.y[:, 1:]) < CAR_WIDTH / 2 + c.ped_radius)
            & pres
        )
        touch[:, 0, 1:], touch[:, 1:, 0] = car, car
        d = np.hypot(self.x[:, 1:, None] - self.x[:, None, 1:], self.y[:, 1:, None] - self.y[:, None, 1:])
        peds = (d < 2 * c.ped_radius) & pres[:, :, None] & pres[:, None, :] & ~np.eye(self.n, dtype=bool)
        touch[:, 1:, 1:] = peds
        hit = np.zeros((self.B, self.A), dtype=np.int8)
        hit[:, 0] = np.where(acc < -c.hard_brake - 1e-9, 1, 0)
        late = (self.t >= c.horizon) & ~self.finished()
        hit[:, 0] = np.where((hit[:, 0] == 0) & late, 2, hit[:, 0])
        gd = self.goal_distance_at(self.x, self.y)
        r_hat = -gd / (2 * c.sidewalk[1]) - c.collision_penalty * touch[:, 1:].any(axis=2)
        return np.where(pres, r_hat, 0.0), touch, hit

    def finished(self):
        return self.x[:, 0] >= self.cfg.car_goal

    # ---- observations
    def player_obs(self):
        out = np.zeros((self.B, self.player_obs_dim))
        out[:, 0], out[:, 1] = self.x[:, 0], self.vx[:, 0]
        pres = self.present[:, 1:]
        for k, arr in enumerate((self.x[:, 1:] - self.x[:, :1], self.y[:, 1:], self.vx[:, 1:], self.vy[:, 1:])):
            out[:, 2 + k :: 5] = np.where(pres, arr, 0.0)
        out[:, 6::5] = pres
        return out

    def npc_obs(self):
        B, n = self.B, self.n
        out = np.zeros((B, n, self.npc_obs_dim))
        x, y = self.x[:, 1:], self.y[:, 1:]
        cols = (
            x,
            y,
            self.vx[:, 1:],
            self.vy[:, 1:],
            self.goal_x - x,
            self.goal_y - y,
            self.x[:, :1] - x,
            -y,
            np.repeat(self.vx[:, :1], n, axis=1),
        )
        for k, arr in enumerate(cols):
            out[:, :, k] = arr
        if n > 1:
            pres = self.present[:, None, 1:] & np.ones((1, n, 1), dtype=bool)
            dx = np.where(pres, x[:, None, :] - x[:, :, None], 0.0)
            dy = np.where(pres, y[:, None, :] - y[:, :, None], 0.0)
            others = ~np.eye(n, dtype=bool)
            out[:, :, 9::2] = dx[:, others].reshape(B, n, n - 1)
            out[:, :, 10::2] = dy[:, others].reshape(B, n, n - 1)
        return out * self.present[:, 1:, None]

    # ---- geometry
    def positions(self):
        return self.x.copy(), self.y.copy()

    def player_npc_distance(self):
        return np.hypot(self.x[:, 1:] - self.x[:, :1], self.y[:, 1:] - self.y[:, :1])

    def goal_distance_at(self, x, y):
        return np.hypot(x[:, 1:] - self.goal_x, y[:, 1:] - self.goal_y)

    def idle_reward_at(self, x, y):
        # r_hat of a pedestrian standing there: the personal return's rate after an early end
        return -self.goal_distance_at(x, y) / (2 * self.cfg.sidewalk[1])

    # ---- drawing: the default dots and trajectories, over the lane
    @classmethod
    def frames(cls, record, size=360):
        from failmaker.envs.drawing import dot_frames

        c = record["world"]["config"]

        def lane(ax):
            for y in (-c["lane_half_width"], c["lane_half_width"]):
                ax.axhline(y, color="0.6", lw=1)
            ax.axvline(c["car_goal"], color="gold", lw=1, ls=":")

        return dot_frames(record, size, cls.hit_text, background=lane)


class BrakingDriver:
    """The rule under test: cruise at car_speed; for a pedestrian inside the lane ahead, brake
    (up to max_brake) to stop 2 m short of them. People on the sidewalk are ignored."""

    def __init__(self, car_speed: float = 10.0, max_brake: float = 8.0, lane_half_width: float = 1.75):
        self.car_speed, self.max_brake, self.lane = car_speed, max_brake, lane_half_width

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        v = obs[:, 1]
        acc = np.clip(1.0 * (self.car_speed - v), -self.max_brake, self.max_brake)
        dx, y, present = obs[:, 2::5], obs[:, 3::5], obs[:, 6::5] > 0.5
        ahead = present & (np.abs(y) < self.lane) & (dx > 0)
        gap = np.maximum(dx - CAR_LENGTH / 2 - 2.0, 0.05)
        need = np.where(ahead & (gap < 40.0), v[:, None] ** 2 / (2 * gap), 0.0).max(axis=1, initial=0.0)
        acc = np.where(need > 0.5, -need, acc)
        return np.clip(acc / self.max_brake, -1.0, 1.0)[:, None]
