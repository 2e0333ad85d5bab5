"""Batched driving world of paper §5.2 on a highway-env road (docs/driving.md).

The road is a highway-env `RoadNetwork` of `StraightLane`s and `CircularLane`s, the rocks are
highway-env `Obstacle`s. Cars move by highway-env's kinematic bicycle model (`Vehicle.step`) and
collide as highway-env's rectangles do (`utils.are_polygons_intersecting`); both are evaluated
elementwise on (B, A) NumPy arrays so B episodes step at once (envs/cars.py), and
tests/test_driving.py checks them against highway-env's own objects. Index 0 is the player, 1..N the NPCs.

The road, its frame (s along the centre line, d to the left of it), the reference trajectory
and the rectangle test live in envs/road.py; this module re-exports the names imported from
it here (CAR_LENGTH, Road, highway_network, load_reference, ...).
"""

from __future__ import annotations

import math

import numpy as np

from failmaker.envs.base import World, restore_options
from failmaker.envs.driving.cars import bicycle_step, car_contacts, rock_contacts
from failmaker.envs.driving.config import DrivingConfig
from failmaker.envs.driving.draw import driving_frames
from failmaker.envs.driving.npc_driver import (
    cut_in_guard,
    idm_acceleration,
    lane_centre,
    leader,
    merge_guard,
    pressed_from_behind,
    rear_guard,
    side_guard,
    track_reference,
)
from failmaker.envs.driving.observations import DrivingObservations
from failmaker.envs.driving.road import (
    CAR_LENGTH,
    CAR_WIDTH,
    DEFAULT_REFERENCE,
    LANE_WIDTH,
    Road,
    _corners,
    _wrap,
    highway_network,
    load_reference,
)
from failmaker.errors import ConfigError

# hit codes of `step` (0: none); the names are the failure types of the results
HIT_KINDS = ("rock", "offroad", "late")
HIT_TEXT = {"rock": "hits a rock", "offroad": "leaves the road", "late": "arrives too late"}
ROCK, OFFROAD, LATE = 1, 2, 3


# --------------------------------------------------------------------------- world
class DrivingWorld(DrivingObservations, World):
    """B copies of the coast road stepped at once (the World contract, envs/base.py).

    State (B, A): x, y, heading, speed, crashed; `present` says which cars exist; `t` counts
    decisions since reset (all copies start together). A crashed car brakes to a stop as in
    highway-env; an absent car neither moves, collides nor is observed.
    """

    name = "driving"
    Config = DrivingConfig
    hit_kinds = HIT_KINDS
    hit_text = HIT_TEXT
    default_player = "failmaker.players.driving:ReferenceTracker"
    # Paper §5.2: 3 x 256 ReLU MLPs, Table 1's N = 1, 2. With the default NPC control (setpoints
    # of a lane-keeping driver) actors start at that driver, alpha 300 makes a natural attack
    # worth its r_hat cost, forfeit keeps a crash from ever paying, and the delivered policy is the
    # best of every 250 episodes by natural failure % less NPC failure %; 5000 episodes, so
    # that PS-RBP's switch at 2500 is used (experiments/ablation/driving_ablation.md; experiments/README.md says why)
    train_defaults = {
        "episodes": 5000,
        "hidden": (256, 256, 256),
        "alpha": 300.0,
        "failed_npc_credit": "forfeit",
        "actor_zero_init": True,
        "select_every": 250,
        "select_npc_penalty": 1.0,
        "confirm_episodes": 1000,  # the pick of 1000 further episodes (experiments/confirm/confirm.md)
        # N = 1: the best of three runs; N >= 2 starts from the best of them on its validation,
        # critics first, held near it (experiments/ablation/driving_ablation.md, warm_start.md, warm_restarts.md)
        "restarts": 3,
        "warm_start": "n1",
        "warm": {"actor_delay": 1000, "actor_anchor": 0.1, "warm_restarts": 3, "restarts": 1},
    }
    grid_npcs = (1, 2)
    npc_obs_grows = True  # own and player features first, then the other NPCs (npc_obs)
    paper_options = {
        "npc_control": "direct",
        "npc_reference": "reference",  # raw actions, one reference path
        "npc_side_gap": 0.0,
        "npc_follow": "lane",
        "npc_rear_brake": 0.0,
        "npc_merge_brake": 0.0,
        "npc_cut_in_brake": 0.0,
    }
    paper_train = {"episodes": 2500}  # the paper gives no driving M; its preset keeps the budget it was measured at
    saved_before = {
        "npc_control": "direct",
        "npc_reference": "reference",
        "npc_side_gap": 0.0,
        "npc_follow": "lane",
        "npc_rear_brake": 0.0,
        "npc_merge_brake": 0.0,
        "npc_cut_in_brake": 0.0,
    }
    length_unit = 20.0  # catalog distances in units of 20 m, four car lengths
    frame_rate = 4  # GIFs at twice real time (dt = 0.5 s)

    def __init__(self, config: DrivingConfig, batch: int = 1):
        super().__init__(config, batch)
        self.road = Road(config)
        self.reference = load_reference(config.reference or DEFAULT_REFERENCE, self.road)
        self.late_limit = config.late_factor * self.reference.duration  # seconds
        self.late_step = int(math.ceil(self.late_limit / config.dt - 1e-9))
        if config.horizon == 0:
            config.horizon = self.late_step
        self.s_goal = float(self.reference.s[-1])
        self.accel = np.array([config.player_accel] + [config.npc_accel] * self.n)
        self.steer = np.array([config.player_steer] + [config.npc_steer] * self.n)
        self.player_obs_dim = 13 + 8 * self.n
        self.npc_obs_dim = 9 + 5 + 5 * (self.n - 1)
        self.state_dim = self.player_obs_dim + self.n * self.npc_obs_dim
        self.action_dim = 2
        self.contact_reach = CAR_WIDTH  # for time-to-collision estimates
        self._pairs = np.triu_indices(self.A, 1)  # car pairs (i < j), for the contact check
        # scales that bring the player's raw observation to O(1) for the critic
        per_npc = [0.01, 0.01, 1.0, 1 / 15, 0.05, 0.25, 1.0, 1.0]
        self._x_scale = np.array(
            [
                1 / max(self.late_limit, 1.0),
                0.01,
                0.01,
                1.0,
                1 / 15,
                0.01,
                0.25,
                1.0,
                config.curve_radius,
                0.01,
                1 / 15,
                0.25,
                1.0,
            ]
            + per_npc * self.n
        )

    # ------------------------------------------------------------------ reset
    def sample_initial_states(self, rng: np.random.Generator, batch: int) -> dict[str, np.ndarray]:
        """rho: the player at the reference's start (small lateral jitter), NPCs in either lane
        around it, kept min_gap apart from cars in the same lane. Draws the same numbers for
        every NPC whichever NPCs a CI re-run keeps (it keeps the whole initial state)."""
        c, ref = self.cfg, self.reference
        s = np.empty((batch, self.A))
        d = np.empty((batch, self.A))
        v = np.empty((batch, self.A))
        s[:, 0] = ref.s[0]
        d[:, 0] = ref.d[0] + rng.uniform(-c.player_lateral_jitter, c.player_lateral_jitter, size=batch)
        v[:, 0] = ref.speed[0]
        for j in range(1, self.A):
            todo = np.arange(batch)
            for _ in range(1000):
                n = todo.size
                s[todo, j] = ref.s[0] + rng.uniform(-c.npc_start_behind, c.npc_start_ahead, size=n)
                lane = rng.integers(0, 2, size=n)
                d[todo, j] = np.where(lane == 0, LANE_WIDTH / 2, -LANE_WIDTH / 2) + rng.uniform(-0.3, 0.3, size=n)
                v[todo, j] = rng.uniform(*c.npc_speed, size=n)
                same_lane = np.abs(d[todo, :j] - d[todo, j : j + 1]) < LANE_WIDTH * 0.75
                close = np.abs(s[todo, :j] - s[todo, j : j + 1]) < c.min_gap
                todo = todo[(same_lane & close).any(axis=1)]
                if todo.size == 0:
                    break
            else:
                raise ConfigError("could not place the NPCs apart; widen npc_start_behind/ahead or lower min_gap")
        x, y, h = self.road.point(s, d)
        return {"x": x, "y": y, "heading": h, "speed": v}

    def reset(self, init: dict[str, np.ndarray], present: np.ndarray | None = None) -> None:
        try:
            self.x = np.array(init["x"], dtype=np.float64)
            self.y = np.array(init["y"], dtype=np.float64)
            self.heading = np.array(init["heading"], dtype=np.float64)
            self.speed = np.array(init["speed"], dtype=np.float64)
        except KeyError as exc:
            raise ConfigError(f"driving initial state lacks {exc}; expected x, y, heading, speed") from None
        self.B = self.x.shape[0]
        if self.x.shape != (self.B, self.A):
            raise ConfigError(f"initial state has shape {self.x.shape}, world expects (B, {self.A})")
        if present is None:
            present = np.ones((self.B, self.A), dtype=bool)
        self.present = np.array(present, dtype=bool)
        self.present[:, 0] = True
        self.crashed = np.zeros((self.B, self.A), dtype=bool)
        self.t = 0
        self._update_frame()
        # lateral shift of each NPC's reference path from the shipped one (right lane)
        own = self.cfg.npc_reference == "own_lane"
        self._ref_shift = np.where(own & (self.d[:, 1:] >= 0), LANE_WIDTH, 0.0)

    def npc_d_ref(self, s: np.ndarray) -> np.ndarray:
        """(B, N) lateral offset of each NPC's reference path at arc lengths s (B, N)."""
        return self.reference.along(s)[0] + self._ref_shift

    def _update_frame(self) -> None:
        self.s, self.d, self.road_h, self.kappa = self.road.frame(self.x, self.y)

    # ------------------------------------------------------------ observation
    def joint_state(self, obs0: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """x of the centralized critic: the player's observation (scaled) and every NPC's."""
        return np.concatenate([obs0 * self._x_scale, obs.reshape(obs.shape[0], -1)], axis=1)

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        return self.x.copy(), self.y.copy()

    @classmethod
    def frames(cls, record: dict, size: int = 360) -> list[np.ndarray]:
        cfg = record["world"]["config"]
        world = cls(cls.Config.for_npcs(cfg["npcs"], **restore_options(cls.saved_before, cfg)))
        geometry = {
            "car_length": CAR_LENGTH,
            "car_width": CAR_WIDTH,
            "lane_width": LANE_WIDTH,
            "corners": _corners,
            "hit_text": HIT_TEXT,
        }
        return driving_frames(record, world, geometry, size)

    def highway_road(self):
        """(highway-env RoadNetwork, rock Obstacles) of this road, for highway-env vehicle players."""
        return highway_network(self.road)

    def headings(self) -> np.ndarray:
        return self.heading.copy()

    # ------------------------------------------------------------------- step
    def step(self, a0: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One decision: a0 (B, 2) player, a (B, N, 2) NPCs, [acceleration, steering] in [-1, 1].

        Returns (r_hat (B, N), touch (B, A, A) car contact, hit (B, A) int8: 0 none, 1 rock,
        2 off road, 3 late (player only, at the step the late limit passes)); contact and
        hits are OR-ed over the substeps.
        """
        c = self.cfg
        a = np.asarray(a, dtype=np.float64)
        if c.npc_control == "residual":
            a = np.clip(self.npc_base_action() + c.residual_scale * a, -1.0, 1.0)
        elif c.npc_control == "target":
            a = self.npc_target_action(a)
        act = np.concatenate([np.asarray(a0, dtype=np.float64)[:, None], a], axis=1)
        acc = np.clip(act[:, :, 0], -1.0, 1.0) * self.accel
        steer = np.clip(act[:, :, 1], -1.0, 1.0) * self.steer
        pres = self.present
        touch = np.zeros((self.B, self.A, self.A), dtype=bool)
        rock = np.zeros((self.B, self.A), dtype=bool)
        off = np.zeros((self.B, self.A), dtype=bool)
        dt = c.dt / c.substeps
        was_crashed = self.crashed.copy()
        for k in range(c.substeps):
            if k and self.player_substep is not None:  # a player acting at the simulation rate (World contract)
                a_sub = np.clip(self.player_substep(self.player_obs()), -1.0, 1.0)
                acc[:, 0] = a_sub[:, 0] * self.accel[0]
                steer[:, 0] = a_sub[:, 1] * self.steer[0]
            self.x, self.y, self.heading, self.speed = bicycle_step(
                self.x, self.y, self.heading, self.speed, acc, steer, self.crashed, pres, dt
            )
            self._update_frame()
            t_now = car_contacts(self.x, self.y, self.heading, pres, self._pairs)
            r_now = rock_contacts(self.x, self.y, self.heading, self.s, self.d, self.road_h, pres, self.road, c)
            o_now = (np.abs(self.d) > LANE_WIDTH) & pres
            touch |= t_now
            rock |= r_now
            off |= o_now
            self.crashed |= t_now.any(axis=2) | r_now | o_now
        self.t += 1
        crashed_now = self.crashed & ~was_crashed
        hit = np.where(rock, ROCK, np.where(off, OFFROAD, 0)).astype(np.int8)
        if self.t == self.late_step:  # the late limit passes during this decision
            late = ~self.finished() & (hit[:, 0] == 0) & ~touch[:, 0].any(axis=1)
            hit[:, 0] = np.where(late, LATE, hit[:, 0])
        return self._personal_reward(crashed_now), touch, hit

    def npc_base_action(self) -> np.ndarray:
        """(B, N, 2) what residual NPCs do with a zero action: keep the centre of the lane they
        are in, at the reference's speed there (not its timetable: NPCs start anywhere), and
        follow the car ahead in that lane with highway-env's IDM (so the zero action never
        rear-ends anyone). A deviation of the lane or the speed is the policy's to learn."""
        v_ref = self.reference.along(self.s[:, 1:])[1]
        return self._npc_driver(v_ref, lane_centre(self.d[:, 1:]))

    def npc_target_action(self, a: np.ndarray) -> np.ndarray:
        """(B, N, 2) the same driver with the setpoints of `npc_control="target"` moved by the
        action a (B, N, 2) in [-1, 1]: a = 0 is `npc_base_action`."""
        c = self.cfg
        a = np.clip(a, -1.0, 1.0)
        v_ref = self.reference.along(self.s[:, 1:])[1]
        edge = LANE_WIDTH - CAR_WIDTH / 2 - c.target_edge_gap
        d_target = lane_centre(self.d[:, 1:]) + c.target_lateral * a[:, :, 1]
        if c.npc_side_gap > 0:
            d_pred = (
                self.d[:, 1:] + c.npc_side_anticipation * self.speed[:, 1:] * np.sin(self._npc_heading_error())
                if c.npc_side_anticipation > 0
                else None
            )  # the lateral speed held that long
            d_target = side_guard(
                self.s, self.d, self.speed, self.present, d_target, c.npc_side_gap, c.npc_side_lookahead, d_pred
            )
        if c.npc_merge_brake > 0:
            d_target = merge_guard(self.s, self.d, self.speed, self.present, d_target, c.npc_merge_brake)
        if c.npc_cut_in_brake > 0:
            d_target = cut_in_guard(self.s, self.d, self.speed, self.present, d_target, c.npc_cut_in_brake)
        d_target = np.clip(d_target, -edge, edge)  # the road's edge comes first: leaving it is a crash too
        return self._npc_driver(v_ref * (1.0 + c.target_speed * a[:, :, 0]), d_target)

    def _npc_heading_error(self) -> np.ndarray:
        """(B, N) each NPC's heading minus the road's, wrapped to [-pi, pi)."""
        return _wrap(self.heading[:, 1:] - self.road_h[:, 1:])

    def _npc_driver(self, v_target: np.ndarray, d_target: np.ndarray) -> np.ndarray:
        """(B, N, 2) normalised [acceleration, steering] of the NPCs' lane-keeping IDM driver
        (envs/npc_driver.py) toward a desired speed v_target and lateral offset d_target (B, N)."""
        c = self.cfg
        s, d, v = self.s[:, 1:], self.d[:, 1:], self.speed[:, 1:]
        s_pre = s + v * c.dt / 2  # curvature half a decision ahead: the action is held for dt
        k = self.road.curvature(s_pre)
        kappa = k / (1.0 - k * d_target)
        _, steer = track_reference(v, d, self._npc_heading_error(), kappa, v_target, d_target, 0.0)
        if c.npc_rear_brake > 0:
            v_target = rear_guard(
                v, v_target, pressed_from_behind(self.s, self.d, self.speed, self.present), c.npc_rear_brake
            )
        gap, v_ahead = leader(self.s, self.d, self.speed, self.present, d_target if c.npc_follow == "path" else None)
        acc = idm_acceleration(v, v_target, gap, v_ahead)
        return np.stack([np.clip(acc / c.npc_accel, -1, 1), np.clip(steer / c.npc_steer, -1, 1)], axis=2)

    def _personal_reward(self, crashed_now: np.ndarray) -> np.ndarray:
        """r_hat (B, N): closeness to the reference path, speed along the road up to the
        reference speed (paper §5.2: distance to Xi and velocity), a penalty at a crash (a crashed
        car stops, so it also loses the speed term for the rest of the episode)."""
        c = self.cfg
        s, d = self.s[:, 1:], self.d[:, 1:]
        _, v_ref, _ = self.reference.along(s)
        d_ref = self.npc_d_ref(s)
        v_road = self.speed[:, 1:] * np.cos(self.heading[:, 1:] - self.road_h[:, 1:])
        r = -c.w_distance * np.abs(d - d_ref) + c.w_speed * np.clip(v_road / np.maximum(v_ref, 1e-6), 0.0, 1.0)
        return r - c.crash_penalty * crashed_now[:, 1:]

    def finished(self) -> np.ndarray:
        """(B,) the player has reached the destination."""
        return self.s[:, 0] >= self.s_goal

    def goal_distance_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(B, N) NPC distance to the reference path, weighted by w_distance (what standing there
        costs per step: the personal return's completion of early-ended episodes)."""
        s, d, _, _ = self.road.frame(x[:, 1:], y[:, 1:])
        return self.cfg.w_distance * np.abs(d - self.npc_d_ref(s))

    def player_npc_distance(self) -> np.ndarray:
        """(B, N) ||s_0 - s_i|| of eq. 4, in units of distance_scale."""
        return np.hypot(self.x[:, 1:] - self.x[:, :1], self.y[:, 1:] - self.y[:, :1]) / self.cfg.distance_scale
