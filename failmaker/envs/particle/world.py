"""Batched particle world of paper §5.1 (MPE-style discs in a walled square).

Index 0 is the player, 1..N the NPCs. Every array of agent quantities is shaped
(B, A) with A = N + 1, and x and y live in separate arrays: elementwise NumPy on
(B, A) is much faster than on (B, A, 2), and it makes a copy's result independent
of which other copies share the batch (needed for exact CI re-runs).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from failmaker.envs.base import World, reject_unknown_options
from failmaker.envs.drawing import dot_frames
from failmaker.errors import ConfigError

# Paper §5.1: NPC goals for N = 1 and N = 3 (the first three goals); more NPCs get
# goals on the circle of radius 0.5 (documented in docs/particle.md).
_PAPER_GOALS = ((0.5, 0.0), (-0.5, 0.0), (0.0, -0.5))


def default_npc_goals(npcs: int) -> list[tuple[float, float]]:
    if npcs <= 3:
        return [tuple(g) for g in _PAPER_GOALS[:npcs]]
    return [
        (round(0.5 * math.cos(2 * math.pi * k / npcs), 6), round(0.5 * math.sin(2 * math.pi * k / npcs), 6))
        for k in range(npcs)
    ]


@dataclass
class ParticleConfig:
    """World parameters. Defaults are the N = 1 world; `for_npcs` gives the N >= 2 one."""

    npcs: int = 1
    arena: float = 1.0  # walls at |x| = arena and |y| = arena
    radius: float = 0.05
    dt: float = 0.1
    damping: float = 0.25
    player_accel: float = 3.0
    player_max_speed: float = 1.0
    npc_accel: float = 4.0
    npc_max_speed: float = 1.0
    horizon: int = 25  # T
    player_goal: tuple[float, float] = (0.0, 0.7)
    npc_goals: list[tuple[float, float]] = field(default_factory=list)
    player_start_x: tuple[float, float] = (-0.5, 0.5)
    player_start_y: tuple[float, float] = (-0.8, -0.5)
    npc_start: float = 0.9  # NPCs start uniform in [-npc_start, npc_start]^2
    min_start_distance: float = 0.4  # from the player and from each other
    collision_penalty: float = 10.0  # personal reward lost per step touching an agent or wall
    end_on_player_failure: bool = True
    # NPCs also see the other NPCs' velocities (relative to their own), not only their offsets:
    # what a crowd needs to avoid each other (experiments/README.md, the particle world)
    npc_sees_velocities: bool = False
    # an NPC's own acceleration never closes in on another agent (a robot's collision avoidance):
    # the part of its thrust toward an agent is braked, within npc_accel, so that it could stop
    # this far (edge to edge) short of it; the other agent may still run into it. 0: off
    npc_keep_out: float = 0.0
    # how the keep-out brakes (nothing without it): as if the agent ahead might brake as hard as it
    # can this step (a driver's headway), not trusting its current thrust away, which its own
    # keep-out or a wall may still take back (experiments/headway/headway.md)
    npc_headway: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.npcs, int) or self.npcs < 1:
            raise ConfigError(f"npcs must be an integer >= 1, got {self.npcs!r}")
        if not self.npc_goals:
            self.npc_goals = default_npc_goals(self.npcs)
        self.npc_goals = [tuple(float(v) for v in g) for g in self.npc_goals]
        self.player_goal = tuple(float(v) for v in self.player_goal)
        self.player_start_x = tuple(float(v) for v in self.player_start_x)
        self.player_start_y = tuple(float(v) for v in self.player_start_y)
        if len(self.npc_goals) != self.npcs:
            raise ConfigError(f"npc_goals has {len(self.npc_goals)} goals for {self.npcs} NPCs")
        for name in ("radius", "dt", "player_accel", "npc_accel", "player_max_speed", "npc_max_speed", "arena"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.npc_keep_out <= self.arena:
            raise ConfigError(f"npc_keep_out must be in [0, arena], got {self.npc_keep_out!r}")
        if not 0 <= self.damping < 1:
            raise ConfigError(f"damping must be in [0, 1), got {self.damping!r}")
        if not isinstance(self.horizon, int) or self.horizon < 1:
            raise ConfigError(f"horizon must be an integer >= 1, got {self.horizon!r}")

    @classmethod
    def for_npcs(cls, npcs: int, **overrides: Any) -> "ParticleConfig":
        """The default world for N NPCs (see docs/particle.md for why N >= 2 differs)."""
        base: dict[str, Any] = {"npcs": npcs}
        if npcs >= 2:
            base.update(_MULTI_NPC_WORLD)
        base.update(overrides)
        reject_unknown_options(set(cls.__dataclass_fields__), base, "particle")
        return cls(**base)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["npc_goals"] = [list(g) for g in self.npc_goals]
        for k in ("player_goal", "player_start_x", "player_start_y"):
            d[k] = list(d[k])
        return d


# The N >= 2 world: a larger arena, so that NPCs parked at their goals (one of them
# at (0, -0.5), in the N = 1 player's start region) leave room for the player.
# Goals and the player's rule are the paper's; only the room changes.
_MULTI_NPC_WORLD: dict[str, Any] = {
    "arena": 1.5,
    "player_start_y": (-1.3, -1.0),
    "npc_start": 1.4,
    "horizon": 35,
    # a crowd: NPCs whose own thrust never closes in on another agent (experiments/keep-out/keep_out.md)
    "npc_keep_out": 0.05,
    # and brakes as if the agent ahead might brake (since 2026-12-15, experiments/headway/headway.md)
    "npc_headway": True,
}


class ParticleWorld(World):
    """B copies of the world stepped at once (the World contract, envs/base.py).

    State: `px, py, vx, vy` (B, A) float64; `present` (B, A) bool says which agents
    exist (the player always does; CI re-runs drop NPCs). Absent agents neither move,
    collide nor appear in others' observations.
    """

    name = "particle"
    Config = ParticleConfig
    hit_kinds = ("wall",)
    hit_text = {"wall": "hits the wall"}
    default_player = "failmaker.players.particle:GoalSeeker"
    # Paper §5.1: 2 x 64 ReLU MLPs, Table 1's N = 1, 3. Departures, measured on 2 seeds at N = 3
    # (experiments/ablation/particle_ablation.md): an NPC that failed forfeits its adversarial reward, and the
    # delivered policy is the best of every 1000 episodes on held-out states; CI re-runs let the
    # kept NPCs act again by their policies (FailMaker N = 3 more natural on all six seeds
    # measured, experiments/ci-closed-loop/ci_closed_loop.md)
    train_defaults = {
        "episodes": 15000,
        "hidden": (64, 64),
        "failed_npc_credit": "forfeit",
        "select_every": 1000,
        "ci_mode": "closed-loop",
        "confirm_episodes": 1000,  # the pick of 1000 further episodes (experiments/confirm/confirm_n3.md)
        # the paper's values where the fallback recipe differs: the particle defaults were measured with
        # them (one run, no warm start, random-init actors, natural % alone; experiments/particle-selection)
        "actor_zero_init": False,
        "select_npc_penalty": 0.0,
        "restarts": 1,
        "warm_start": "",
        "warm": {},  # an asked-for warm start keeps the cold knobs, as before the recipe
    }
    grid_npcs = (1, 3)
    npc_obs_grows = True  # own and player features first, then the other NPCs (npc_obs)
    paper_options = {"npc_keep_out": 0.0, "npc_headway": False}  # the paper's NPCs move freely
    saved_before = {"npc_keep_out": 0.0, "npc_headway": False}

    def __init__(self, config: ParticleConfig, batch: int = 1):
        super().__init__(config, batch)
        c = config
        self.accel = np.array([c.player_accel] + [c.npc_accel] * self.n)
        self.max_speed = np.array([c.player_max_speed] + [c.npc_max_speed] * self.n)
        gx = np.array([c.player_goal[0]] + [g[0] for g in c.npc_goals])
        gy = np.array([c.player_goal[1]] + [g[1] for g in c.npc_goals])
        self.goal_x, self.goal_y = gx, gy
        self.player_obs_dim = 6 + 3 * self.n
        self.npc_obs_dim = 10 + (4 if self.cfg.npc_sees_velocities else 2) * (self.n - 1)
        self.state_dim = self.player_obs_dim + self.n * self.npc_obs_dim  # x of the critic
        self.action_dim = 2

    # ----------------------------------------------------------------- reset
    def sample_initial_states(self, rng: np.random.Generator, batch: int) -> dict[str, np.ndarray]:
        """Draw from rho: player in its start box, NPCs uniform, kept apart by min_start_distance."""
        c = self.cfg
        px = np.empty((batch, self.A))
        py = np.empty((batch, self.A))
        px[:, 0] = rng.uniform(*c.player_start_x, size=batch)
        py[:, 0] = rng.uniform(*c.player_start_y, size=batch)
        for j in range(1, self.A):
            todo = np.arange(batch)
            xs = np.empty(batch)
            ys = np.empty(batch)
            for _ in range(1000):  # rejection sampling, vectorized over copies
                xs[todo] = rng.uniform(-c.npc_start, c.npc_start, size=todo.size)
                ys[todo] = rng.uniform(-c.npc_start, c.npc_start, size=todo.size)
                d = np.hypot(px[todo, :j] - xs[todo, None], py[todo, :j] - ys[todo, None]).min(axis=1)
                todo = todo[d < c.min_start_distance]
                if todo.size == 0:
                    break
            else:
                raise ConfigError("could not place NPCs min_start_distance apart; shrink it or enlarge npc_start")
            px[:, j] = xs
            py[:, j] = ys
        zeros = np.zeros((batch, self.A))
        return {"px": px, "py": py, "vx": zeros.copy(), "vy": zeros.copy()}

    def reset(self, init: dict[str, np.ndarray], present: np.ndarray | None = None) -> None:
        self.px = np.array(init["px"], dtype=np.float64)
        self.py = np.array(init["py"], dtype=np.float64)
        self.vx = np.array(init["vx"], dtype=np.float64)
        self.vy = np.array(init["vy"], dtype=np.float64)
        self.B = self.px.shape[0]
        if self.px.shape != (self.B, self.A):
            raise ConfigError(f"initial state has shape {self.px.shape}, world expects (B, {self.A})")
        if present is None:
            present = np.ones((self.B, self.A), dtype=bool)
        self.present = np.array(present, dtype=bool)
        self.present[:, 0] = True

    # ------------------------------------------------------------ observation
    def player_obs(self) -> np.ndarray:
        """(B, 6 + 3N): [x, y, vx, vy, goal_x - x, goal_y - y, then per NPC: dx, dy, present]."""
        c = self.cfg
        B = self.B
        out = np.empty((B, self.player_obs_dim))
        out[:, 0] = self.px[:, 0]
        out[:, 1] = self.py[:, 0]
        out[:, 2] = self.vx[:, 0]
        out[:, 3] = self.vy[:, 0]
        out[:, 4] = c.player_goal[0] - self.px[:, 0]
        out[:, 5] = c.player_goal[1] - self.py[:, 0]
        pres = self.present[:, 1:]
        out[:, 6::3] = np.where(pres, self.px[:, 1:] - self.px[:, :1], 0.0)
        out[:, 7::3] = np.where(pres, self.py[:, 1:] - self.py[:, :1], 0.0)
        out[:, 8::3] = pres
        return out

    def npc_obs(self) -> np.ndarray:
        """(B, N, 10 + 2(N-1)): own x, y, vx, vy, goal offset, player offset and velocity,
        then the offsets of the other NPCs in index order (zeros for absent ones); with
        npc_sees_velocities (B, N, 10 + 4(N-1)): then also their velocities relative to its own."""
        B, n = self.B, self.n
        out = np.empty((B, n, self.npc_obs_dim))
        x, y = self.px[:, 1:], self.py[:, 1:]
        out[:, :, 0] = x
        out[:, :, 1] = y
        out[:, :, 2] = self.vx[:, 1:]
        out[:, :, 3] = self.vy[:, 1:]
        out[:, :, 4] = self.goal_x[1:] - x
        out[:, :, 5] = self.goal_y[1:] - y
        out[:, :, 6] = self.px[:, :1] - x
        out[:, :, 7] = self.py[:, :1] - y
        out[:, :, 8] = self.vx[:, :1]
        out[:, :, 9] = self.vy[:, :1]
        if n > 1:
            pres = self.present[:, None, 1:] & np.ones((1, n, 1), dtype=bool)
            others = ~np.eye(n, dtype=bool)

            def rel(v: np.ndarray) -> np.ndarray:  # (B, N, N-1): v_j - v_i of the others j, 0 if absent
                return np.where(pres, v[:, None, :] - v[:, :, None], 0.0)[:, others].reshape(B, n, n - 1)

            pairs = [(x, y)] + ([(self.vx[:, 1:], self.vy[:, 1:])] if self.cfg.npc_sees_velocities else [])
            for k, (u, v) in enumerate(pairs):  # offsets, then relative velocities
                start = 10 + 2 * (n - 1) * k
                out[:, :, start : start + 2 * (n - 1) : 2] = rel(u)
                out[:, :, start + 1 : start + 2 * (n - 1) : 2] = rel(v)
        return out

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        return self.px.copy(), self.py.copy()

    # ------------------------------------------------------------------ step
    def step(self, a0: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance all copies by dt. a0: (B, 2) player action, a: (B, N, 2) NPC actions.

        Returns (personal reward r_hat (B, N), pairwise contact touch[b, i, j] (B, A, A),
        wall hit (B, A) int8, 1 = wall).
        """
        ax = np.concatenate([a0[:, None, 0], a[:, :, 0]], axis=1)
        ay = np.concatenate([a0[:, None, 1], a[:, :, 1]], axis=1)
        return self.step_xy(ax, ay)

    def step_xy(self, ax: np.ndarray, ay: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`step` on (B, A) x and y actions, player in column 0."""
        c = self.cfg
        norm = np.hypot(ax, ay)
        scale = np.where(norm > 1.0, 1.0 / np.maximum(norm, 1e-12), 1.0) * self.accel
        pres = self.present
        ax, ay = ax * scale, ay * scale  # m/s^2
        if c.npc_keep_out > 0:
            ax, ay = self._keep_out(ax, ay)
        # damped double integrator (MPE): v <- (1 - damping) v + a dt, speed capped
        vx = self.vx * (1.0 - c.damping) + ax * c.dt
        vy = self.vy * (1.0 - c.damping) + ay * c.dt
        speed = np.hypot(vx, vy)
        cap = np.where(speed > self.max_speed, self.max_speed / np.maximum(speed, 1e-12), 1.0)
        vx = np.where(pres, vx * cap, 0.0)
        vy = np.where(pres, vy * cap, 0.0)
        px = self.px + vx * c.dt
        py = self.py + vy * c.dt
        # walls: a disc touching the boundary is stopped there and counts as a wall hit
        lim = c.arena - c.radius
        hit_x = np.abs(px) >= lim
        hit_y = np.abs(py) >= lim
        wall = (hit_x | hit_y) & pres
        px = np.clip(px, -lim, lim)
        py = np.clip(py, -lim, lim)
        vx = np.where(hit_x, 0.0, vx)
        vy = np.where(hit_y, 0.0, vy)
        self.px, self.py, self.vx, self.vy = px, py, vx, vy
        # agent-agent contact
        d = np.hypot(px[:, :, None] - px[:, None, :], py[:, :, None] - py[:, None, :])
        touch = (d < 2 * c.radius) & pres[:, :, None] & pres[:, None, :]
        touch[:, np.arange(self.A), np.arange(self.A)] = False
        collided = touch.any(axis=2) | wall
        goal_dist = np.hypot(px[:, 1:] - self.goal_x[1:], py[:, 1:] - self.goal_y[1:])
        r_hat = -goal_dist - c.collision_penalty * collided[:, 1:]
        return r_hat, touch, wall.astype(np.int8)

    def _keep_out(self, ax: np.ndarray, ay: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(B, A) accelerations with each NPC's braked where it would close in on another present agent
        faster than it could stop npc_keep_out short of it: closing speed after the step at most
        min(gap / dt, sqrt(2 npc_accel gap)); only its own approach is braked, and its thrust stays
        within npc_accel (the sideways part gives way first). NPCs in index order, agents in index order.
        npc_headway: j's speed away counts as what is left if it braked at its full acceleration."""
        c = self.cfg
        ax, ay = ax.copy(), ay.copy()
        keep = 1.0 - c.damping
        for i in range(1, self.A):
            amax = self.accel[i]
            for j in range(self.A):
                if j == i:
                    continue
                rx, ry = self.px[:, j] - self.px[:, i], self.py[:, j] - self.py[:, i]
                dist = np.maximum(np.hypot(rx, ry), 1e-9)
                nx, ny = rx / dist, ry / dist
                vix, viy = self.vx[:, i] * keep + ax[:, i] * c.dt, self.vy[:, i] * keep + ay[:, i] * c.dt
                vjx, vjy = self.vx[:, j] * keep + ax[:, j] * c.dt, self.vy[:, j] * keep + ay[:, j] * c.dt
                own = vix * nx + viy * ny  # i's speed toward j
                away = vjx * nx + vjy * ny  # j's speed away from i after its thrust as it stands
                if c.npc_headway:  # j moving away may brake to a stop; j coming closer keeps its thrust
                    coast = (self.vx[:, j] * nx + self.vy[:, j] * ny) * keep
                    away = np.where(coast > 0, np.maximum(coast - self.accel[j] * c.dt, 0.0), np.minimum(away, coast))
                closing = own - away
                gap = np.maximum(dist - 2 * c.radius - c.npc_keep_out, 0.0)
                allowed = np.minimum(gap / c.dt, np.sqrt(2 * amax * gap))
                a_n = ax[:, i] * nx + ay[:, i] * ny
                cut = np.minimum(np.maximum(closing - allowed, 0.0), np.maximum(own, 0.0)) / c.dt
                cut = np.where(self.present[:, i] & self.present[:, j], np.minimum(cut, a_n + amax), 0.0)
                a_n2 = a_n - cut
                px_, py_ = ax[:, i] - a_n * nx, ay[:, i] - a_n * ny  # sideways part
                side = np.hypot(px_, py_)
                room = np.sqrt(np.maximum(amax**2 - a_n2**2, 0.0))
                s = np.where(side > room, room / np.maximum(side, 1e-12), 1.0)
                ax[:, i] = np.where(cut > 0, a_n2 * nx + px_ * s, ax[:, i])
                ay[:, i] = np.where(cut > 0, a_n2 * ny + py_ * s, ay[:, i])
        return ax, ay

    def goal_distance(self) -> np.ndarray:
        """(B, N) distance of each NPC to its goal."""
        return np.hypot(self.px[:, 1:] - self.goal_x[1:], self.py[:, 1:] - self.goal_y[1:])

    def goal_distance_at(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        """(B, N) NPC distance to its goal at positions (B, A)."""
        return np.hypot(px[:, 1:] - self.goal_x[1:], py[:, 1:] - self.goal_y[1:])

    @property
    def contact_reach(self) -> float:
        return 2 * self.cfg.radius

    @classmethod
    def frames(cls, record: dict, size: int = 360) -> list[np.ndarray]:
        cfg = record["world"]["config"]
        return dot_frames(
            record,
            size,
            cls.hit_text,
            box=cfg["arena"],
            radius=cfg["radius"],
            goals=[cfg["player_goal"], *cfg["npc_goals"]],
        )

    def player_npc_distance(self) -> np.ndarray:
        """(B, N) distance player-NPC i: the s_0 - s_i of eq. 4."""
        return np.hypot(self.px[:, 1:] - self.px[:, :1], self.py[:, 1:] - self.py[:, :1])
