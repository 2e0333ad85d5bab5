"""The World contract: what a simulator gives FailMaker. docs/worlds.md is the tutorial.

A world is B copies of one scene stepped at once. Agent 0 is the player under test (its rule
lives outside the world and acts on `player_obs`), agents 1..N are the NPCs FailMaker trains.
Every per-agent array is (B, A) with A = N + 1. Copies never influence each other (CI re-runs
one copy alone and must get the same episode), and a world is deterministic: the same initial
state, presence mask and actions give the same trajectory.

Subclass `World`, set the class attributes of the registration block, implement the abstract
methods, and run `failmaker check-world path/to/file.py:MyWorld`.
"""

from __future__ import annotations

import numbers
from abc import ABC, abstractmethod
from dataclasses import MISSING, asdict, dataclass, fields
from typing import Any, Callable, ClassVar

import numpy as np

from failmaker.envs.drawing import dot_frames
from failmaker.errors import ConfigError, WorldError


def reject_unknown_options(known: set[str], given: dict[str, Any], world: str = "") -> None:
    """ConfigError naming every key of `given` that is not a world option (and the known ones)."""
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise ConfigError(
            f"unknown {world + ' ' if world else ''}world option(s): {', '.join(unknown)}; "
            f"known: {', '.join(sorted(known))}"
        )


@dataclass
class WorldConfig:
    """Base of a world's options (a dataclass; every field has a default, each is a `--world-opt`).

    The three fields here are read by FailMaker itself; a world adds its own below them."""

    npcs: int = 1  # N, set from --npcs
    horizon: int = 25  # T, steps per episode
    end_on_player_failure: bool = True  # the episode ends at the player's failure (paper Algorithm 1)

    def __post_init__(self) -> None:
        if not isinstance(self.npcs, int) or self.npcs < 1:
            raise ConfigError(f"npcs must be an integer >= 1, got {self.npcs!r}")
        if not isinstance(self.horizon, int) or self.horizon < 1:
            raise ConfigError(f"horizon must be an integer >= 1, got {self.horizon!r}")

    @classmethod
    def for_npcs(cls, npcs: int, **overrides: Any) -> "WorldConfig":
        """The default options for N NPCs with `overrides` applied; unknown keys are a ConfigError.
        Override to make defaults depend on N (the particle world's arena grows with N)."""
        reject_unknown_options({f.name for f in fields(cls)}, overrides)
        try:
            return cls(**{**overrides, "npcs": npcs})
        except TypeError as exc:
            raise ConfigError(f"bad world option: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready options (tuples become lists); saved with every run and scenario."""
        return _jsonable(asdict(self))


def option_type_problems(config_class: type, overrides: dict[str, Any]) -> list[str]:
    """What is wrong with the types of `overrides` for a WorldConfig dataclass, judged by each
    field's default: a bool option takes true/false only ("no" would be truthy), a number a number
    (an integer option an integer), a string a string, a list a list. Fields without a default of
    those kinds are the world's own to check."""
    out = []
    for f in fields(config_class):
        if f.name not in overrides:
            continue
        v = overrides[f.name]
        default = (
            f.default
            if f.default is not MISSING
            else (f.default_factory() if f.default_factory is not MISSING else None)
        )
        if isinstance(default, bool):
            ok, want = isinstance(v, (bool, np.bool_)), "true or false"
        elif isinstance(default, numbers.Integral):
            ok, want = isinstance(v, numbers.Integral) and not isinstance(v, (bool, np.bool_)), "an integer"
        elif isinstance(default, numbers.Real):
            ok, want = isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_)), "a number"
        elif isinstance(default, str):
            ok, want = isinstance(v, str), "a string"
        elif isinstance(default, (list, tuple)):
            ok, want = isinstance(v, (list, tuple)), "a list"
        else:
            continue
        if not ok:
            out.append(f"world option {f.name} must be {want}, got {v!r}")
    return out


def restore_options(saved_before: dict[str, Any], saved: dict[str, Any]) -> dict[str, Any]:
    """A world's options as saved in a run or scenario (without "npcs"), with options added since at
    the value they had before (`saved_before`), so the world is rebuilt as it was."""
    return {**saved_before, **{k: v for k, v in saved.items() if k != "npcs"}}


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    return v


class World(ABC):
    """B copies of a scene with a rule-based player (agent 0) and N learning NPCs (1..N)."""

    # ---- registration: read once by WorldSpec (failmaker/envs/registry.py) ----------------------
    name: ClassVar[str]  # short name: run folders, scenario ids, the report
    Config: ClassVar[type]  # the options dataclass (a WorldConfig subclass)
    hit_kinds: ClassVar[tuple[str, ...]] = ()  # what an agent can hit besides agents: code k = hit_kinds[k - 1]
    hit_text: ClassVar[dict[str, str]] = {}  # how a title says "the player <text>" for each hit kind
    default_player: ClassVar[str | None] = None  # 'module:Class' of the built-in player; None: --player needed
    # TrainConfig values this world needs when the user gives none: "episodes" (M), "hidden"
    # (network sizes) and any knob whose TrainConfig default is None (alpha, select_every, ...)
    train_defaults: ClassVar[dict[str, Any]] = {}
    grid_npcs: ClassVar[tuple[int, ...]] = (1,)  # NPC counts `reproduce` and `sweep` run by default
    paper_options: ClassVar[dict[str, Any]] = {}  # world options of `--preset paper`
    paper_train: ClassVar[dict[str, Any]] = {}  # TrainConfig values of `--preset paper` (e.g. its budget)
    saved_before: ClassVar[dict[str, Any]] = {}  # values of options added later, for runs saved before
    length_unit: ClassVar[float] = 1.0  # world length per catalog distance unit (driving: 20 m)
    frame_rate: ClassVar[int] = 8  # GIF/MP4 frames per second
    npc_obs_grows: ClassVar[bool] = False  # an NPC's observation with N NPCs begins with its one-NPC one (warm starts)
    player_action_dim: ClassVar[int] = 2  # size of the player's action, <= action_dim (the critic pads it)
    action_dim: int = 2  # size of an NPC's action, each entry in [-1, 1]

    # ---- set by __init__ -----------------------------------------------------------------------
    cfg: Any  # the Config instance
    n: int  # N, NPCs
    A: int  # N + 1, agents
    B: int  # copies; reset() sets it from the initial state
    player_obs_dim: int
    npc_obs_dim: int
    state_dim: int  # size of the critic's joint state (joint_state's width)
    # set by the rollout before each episode: a player that acts at every simulation sub-step
    # (a highway-env vehicle) is called here with player_obs() -> (B, player_action_dim); a world
    # without sub-steps ignores it
    player_substep: Callable[[np.ndarray], np.ndarray] | None = None

    def __init__(self, config: Any, batch: int = 1):
        self.cfg = config
        self.n = config.npcs
        self.A = config.npcs + 1
        self.B = batch

    @classmethod
    def default_config(cls, npcs: int = 1) -> dict[str, Any]:
        """The world's default options for N NPCs (highway-env's `default_config()`)."""
        return cls.Config.for_npcs(npcs).to_dict()

    @property
    def end_on_player_failure(self) -> bool:
        return bool(self.cfg.end_on_player_failure)

    # ---- episodes --------------------------------------------------------------------------------
    @abstractmethod
    def sample_initial_states(self, rng: np.random.Generator, batch: int) -> dict[str, np.ndarray]:
        """Draw `batch` initial states from rho: named (batch, A) float arrays, all agents drawn
        (CI drops NPCs with the mask, never by drawing differently). Only `rng` is random."""

    @abstractmethod
    def reset(self, init: dict[str, np.ndarray], present: np.ndarray | None = None) -> None:
        """Start B = len(init arrays) copies. `present` (B, A) bool, None = all: an absent NPC does
        not move, touch, hit or appear in any observation (the player, column 0, is always present)."""

    @abstractmethod
    def step(self, a0: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one step. a0 (B, player_action_dim) the player's action, a (B, N, action_dim)
        the NPCs' in [-1, 1]. Returns r_hat (B, N) the NPCs' personal rewards, touch (B, A, A) bool
        symmetric agent contacts after the step, hit (B, A) int8: 0 nothing, k hit_kinds[k - 1].
        The player fails at its first contact or hit."""

    # ---- observations -------------------------------------------------------------------------------
    @abstractmethod
    def player_obs(self) -> np.ndarray:
        """(B, player_obs_dim) what the player's rule sees."""

    @abstractmethod
    def npc_obs(self) -> np.ndarray:
        """(B, N, npc_obs_dim) what each NPC's actor sees (absent NPCs: zeros of others' entries)."""

    def joint_state(self, obs0: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """(B, state_dim) the centralized critic's x: by default every observation, the player's first."""
        return np.concatenate([obs0, obs.reshape(obs.shape[0], -1)], axis=1)

    # ---- geometry (eq. 4, naturalness, drawing) ----------------------------------------------------
    @abstractmethod
    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, y), each (B, A): where every agent is, for drawing and exact-replay checks."""

    def headings(self) -> np.ndarray | None:
        """(B, A) heading angles where agents have one (drawn as cars), else None."""
        return None

    @abstractmethod
    def player_npc_distance(self) -> np.ndarray:
        """(B, N) ||s_0 - s_i||, the distance eq. 4's g = exp(-beta ||s_0 - s_i||) uses."""

    @abstractmethod
    def goal_distance_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(B, N) how far each NPC at positions (B, A) is from its own goal (naturalness report)."""

    def idle_reward_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """(B, N) r_hat per step an NPC at positions (B, A) would collect if the episode went on
        there: how the personal return counts the steps after an early end (metrics.personal_return).
        Default -goal_distance_at (r_hat = -distance to goal, the particle world's)."""
        return -self.goal_distance_at(x, y)

    contact_reach: float = 0.1  # centre distance at which two agents touch (time-to-collision estimates)

    def finished(self) -> np.ndarray:
        """(B,) the player is done before T (arrived): its episode ends without failure."""
        return np.zeros(self.B, dtype=bool)

    # ---- drawing ----------------------------------------------------------------------------------
    @classmethod
    def frames(cls, record: dict, size: int = 360) -> list[np.ndarray]:
        """RGB frames (size, size, 3) of a scenario record, one per state. The default draws every
        agent as a dot with its trajectory, the player blue, NPCs red, the failure marked."""
        return dot_frames(record, size, cls.hit_text)


CONTRACT = {
    "class attributes": ("name", "Config", "hit_kinds", "action_dim", "player_action_dim"),
    "methods": (
        "sample_initial_states",
        "reset",
        "step",
        "player_obs",
        "npc_obs",
        "joint_state",
        "positions",
        "headings",
        "player_npc_distance",
        "goal_distance_at",
        "finished",
        "frames",
        "default_config",
    ),
    "instance attributes": ("cfg", "n", "A", "B", "player_obs_dim", "npc_obs_dim", "state_dim"),
}


def missing_members(cls: type) -> list[str]:
    """Contract members a world class lacks (a World subclass inherits the optional ones)."""
    out = [m for m in CONTRACT["class attributes"] + CONTRACT["methods"] if not hasattr(cls, m)]
    out += [f"{m} (abstract, not implemented)" for m in sorted(getattr(cls, "__abstractmethods__", ()))]
    if (
        isinstance(getattr(cls, "player_action_dim", 0), int)
        and isinstance(getattr(cls, "action_dim", 0), int)
        and cls.player_action_dim > cls.action_dim
    ):
        out.append(f"player_action_dim <= action_dim (got {cls.player_action_dim} > {cls.action_dim})")
    if hasattr(cls, "Config"):
        out += [f"Config.{m}" for m in ("for_npcs", "to_dict") if not hasattr(cls.Config, m)]
    return out


def check_step(world, out) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`world.step`'s output, checked: shapes, dtypes and finite rewards (a WorldError naming the world)."""
    name = type(world).__name__
    try:
        r_hat, touch, hit = out
    except (TypeError, ValueError):
        raise WorldError(f"world {name}: step() must return (r_hat, touch, hit)") from None
    B, N, A = world.B, world.n, world.A
    r_hat, touch, hit = np.asarray(r_hat, dtype=np.float64), np.asarray(touch), np.asarray(hit)
    for key, arr, shape in (("r_hat", r_hat, (B, N)), ("touch", touch, (B, A, A)), ("hit", hit, (B, A))):
        if arr.shape != shape:
            raise WorldError(f"world {name}: step() returned {key} of shape {arr.shape}, expected {shape}")
    if not np.all(np.isfinite(r_hat)):
        raise WorldError(f"world {name}: step() returned a non-finite personal reward (NaN or inf)")
    if touch.dtype != bool:
        raise WorldError(f"world {name}: step() returned touch of dtype {touch.dtype}, expected bool")
    if hit.size and (hit.min() < 0 or hit.max() > len(world.hit_kinds)):
        raise WorldError(f"world {name}: step() returned a hit code outside 0..{len(world.hit_kinds)} (hit_kinds)")
    return r_hat, touch, hit.astype(np.int8, copy=False)


def initial_state_problems(init: Any, B: int, A: int) -> list[str]:
    """What is wrong with `sample_initial_states`' output: a non-empty dict of (B, A) finite float arrays."""
    if not isinstance(init, dict) or not init:
        return [f"returned {type(init).__name__}, expected a non-empty dict of (B, A) arrays"]
    out = []
    for k, v in init.items():
        arr = np.asarray(v)
        if arr.shape != (B, A):
            out.append(f"{k}: shape {arr.shape}, expected {(B, A)}")
        elif not np.issubdtype(arr.dtype, np.floating):
            out.append(f"{k}: dtype {arr.dtype}, expected float")
        elif not np.all(np.isfinite(arr)):
            out.append(f"{k}: not finite (NaN or inf)")
    return out


def observation_problems(w, B: int, N: int, A: int) -> list[str]:
    """What is wrong with the world's observations and geometry in its current state."""
    out: list[str] = []

    def get(member: str, fn: Callable, *args):
        try:
            return fn(*args)
        except Exception as exc:
            out.append(f"{member}() raised {type(exc).__name__}: {exc}")
            return None

    def arr(member: str, v: Any, shape: tuple, dtype: str = "float") -> np.ndarray | None:
        if v is None:
            return None
        try:
            a = np.asarray(v)
        except Exception as exc:  # ragged
            out.append(f"{member}: not an array ({exc})")
            return None
        if a.shape != shape:
            out.append(f"{member}: shape {a.shape}, expected {shape}")
            return None
        if dtype == "bool":
            if a.dtype != bool:
                out.append(f"{member}: dtype {a.dtype}, expected bool")
                return None
            return a
        if not np.issubdtype(a.dtype, np.number) or np.iscomplexobj(a):
            out.append(f"{member}: dtype {a.dtype}, expected real numbers")
            return None
        if not np.all(np.isfinite(a)):
            out.append(f"{member}: not finite (NaN or inf)")
            return None
        return a

    obs0 = arr("player_obs", get("player_obs", w.player_obs), (B, w.player_obs_dim))
    obs = arr("npc_obs", get("npc_obs", w.npc_obs), (B, N, w.npc_obs_dim))
    if obs0 is not None and obs is not None:
        arr("joint_state", get("joint_state", w.joint_state, obs0, obs), (B, w.state_dim))
    pos = get("positions", w.positions)
    x = y = None
    if pos is not None:
        if not isinstance(pos, (tuple, list)) or len(pos) != 2:
            out.append(f"positions: returned {type(pos).__name__}, expected (x, y)")
        else:
            x = arr("positions x", pos[0], (B, A))
            y = arr("positions y", pos[1], (B, A))
    arr("player_npc_distance", get("player_npc_distance", w.player_npc_distance), (B, N))
    if x is not None and y is not None:
        arr("goal_distance_at", get("goal_distance_at", w.goal_distance_at, x.copy(), y.copy()), (B, N))
    arr("finished", get("finished", w.finished), (B,), dtype="bool")
    try:
        h = w.headings()
    except Exception as exc:
        out.append(f"headings() raised {type(exc).__name__}: {exc}")
    else:
        if h is not None:
            arr("headings", h, (B, A))
    return out
