"""Conformance check of a world against the World contract (envs/base.py), in the spirit of
PettingZoo's `parallel_api_test`: `check_world("path/to/file.py:MyWorld", npcs=2)`.

Each contract point is one `CheckResult`, checked in this order:

1. "loads": `world_spec` resolves the world, its class has every contract member
   (`missing_members`), `Config.for_npcs(npcs, **world_opts)` works and its `to_dict()` is
   JSON-serialisable, the world constructs with batch B (= `episodes`) and sets the instance
   attributes of the contract (n = N, A = N + 1, positive integer sizes, horizon >= 1), and the
   player (`player`, or the world's default) loads.
2. "shapes": `sample_initial_states(rng, B)` gives a non-empty dict of (B, A) finite float arrays;
   after `reset` and after each of up to 3 steps with random actions in [-1, 1]:
   player_obs (B, player_obs_dim), npc_obs (B, N, npc_obs_dim), joint_state (B, state_dim),
   positions two (B, A) arrays, player_npc_distance (B, N), goal_distance_at(x, y) (B, N),
   finished (B,) bool, headings None or (B, A), all finite; every step's output passes
   `check_step` (shapes, dtypes, finite r_hat, hit codes) and touch is symmetric.
3. "determinism": two draws with the same seed give identical initial states; two rollouts from
   the same initial state with the same recorded random NPC actions (and a fresh player each)
   give identical episodes (obs0, obs, act0, r_hat, touch, hit, px, py, heading, active,
   player_fail_step), and a rollout leaves the initial-state arrays it was given unchanged.
4. "batch independence": B episodes rolled out as one batch, each one alone (a batch of 1), and
   the batch in reversed order give identical per-episode arrays.
5. "presence mask" (N >= 2; N = 1 passes with nothing to check): in episode b NPC 1 + b % N is
   absent. Two rollouts with the same present mask, the second with the absent NPC's initial
   state replaced by another draw from rho and different actions for it:
   (a) everything not about the absent NPC is identical: the player's observations and actions,
       the other NPCs' observations and r_hat, every other agent's positions and headings, all
       of touch and hit, which steps were played and the player's failure step (so the absent
       NPC appears in no observation and influences nothing);
   (b) in both rollouts the absent NPC never moves (its positions stay constant over the played
       states), touches no agent and hits nothing.
   The two rollouts are not compared with a run where the NPC is present: the player's rule may
   legitimately react to an NPC it sees.
6. "exact replay": episodes recorded with a closed-loop random NPC policy (half of them with one
   NPC absent when N >= 2), replayed open loop with `replay_policy` from the recorded initial
   state and present mask, give identical px, py, heading, touch, hit, active, player_fail_step.

A point whose prerequisite failed is not run: ok False, detail "skipped: <point> failed"
(shapes needs loads; determinism needs shapes; batch independence and exact replay need
determinism; presence mask needs batch independence). Episodes are compared over the steps
they played (past its length an episode's arrays are padding, or the copy's state after its end
where the batch went on). An exception raised inside a check
becomes that point's failure, naming the world method that raised where it can be found.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from failmaker.errors import ConfigError, FailMakerError

POINTS = ("loads", "shapes", "determinism", "batch independence", "presence mask", "exact replay")
REQUIRES = {
    "shapes": "loads",
    "determinism": "shapes",
    "batch independence": "determinism",
    "presence mask": "batch independence",
    "exact replay": "determinism",
}
_MAX_DETAIL = 240
_SHAPE_STEPS = 3  # steps the shapes point takes


@dataclass(frozen=True)
class CheckResult:
    name: str  # the contract point
    ok: bool
    detail: str  # short: what passed, or what failed where ("step 3: touch (agent 0) differs in episode 2")


class _Fail(Exception):
    """A failed contract point with its detail."""


@dataclass
class _Ctx:
    world_str: str
    npcs: int
    world_opts: dict[str, Any]
    player: str | None
    B: int
    seed: int
    spec: Any = None
    world: Any = None

    @property
    def T(self) -> int:
        return int(self.world.cfg.horizon)

    def rng(self, stream: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, stream])


def check_world(world: str, npcs: int = 1, world_opts: dict | None = None, player: str | None = None,
                episodes: int = 8, seed: int = 0) -> list[CheckResult]:
    """Check `world` (a built-in name, 'module:Class' or 'path/to/file.py:Class') with N = `npcs`
    NPCs, options `world_opts`, the player `player` (None: the world's own) and B = `episodes`
    copies; one CheckResult per point of POINTS, in that order (the module docstring says what
    each checks). Never raises for a misbehaving world; a bad `episodes` is a ConfigError."""
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ConfigError(f"episodes must be an integer >= 1, got {episodes!r}")
    ctx = _Ctx(world, npcs, dict(world_opts or {}), player, episodes, int(seed))
    checks: dict[str, Callable[[_Ctx], str]] = {
        "loads": _check_loads, "shapes": _check_shapes, "determinism": _check_determinism,
        "batch independence": _check_batch_independence, "presence mask": _check_presence,
        "exact replay": _check_replay,
    }
    results: list[CheckResult] = []
    root: dict[str, str] = {}  # point -> the failed point it was skipped for
    ok: dict[str, bool] = {}
    for name in POINTS:
        need = REQUIRES.get(name)
        if need is not None and not ok[need]:
            root[name] = root.get(need, need)
            ok[name] = False
            results.append(CheckResult(name, False, f"skipped: {root[name]} failed"))
            continue
        passed, detail = _run(checks[name], ctx)
        ok[name] = passed
        results.append(CheckResult(name, passed, _short(detail)))
    return results


def format_results(results: list[CheckResult]) -> str:
    """One line per point: PASS, FAIL or SKIP (a point it depends on failed), the point, its detail."""
    width = max((len(r.name) for r in results), default=0)
    label = lambda r: "PASS" if r.ok else "SKIP" if r.detail.startswith("skipped:") else "FAIL"
    return "\n".join(f"{label(r)}  {r.name:<{width}}  {r.detail}" for r in results)


def _run(fn: Callable[[_Ctx], str], ctx: _Ctx) -> tuple[bool, str]:
    try:
        return True, fn(ctx)
    except _Fail as f:
        return False, str(f)
    except FailMakerError as exc:  # WorldError from check_step, PlayerError, ConfigError: they name the problem
        return False, str(exc)
    except Exception as exc:
        where = _raised_in(exc, ctx.world)
        return False, f"{where + '() ' if where else ''}raised {type(exc).__name__}: {exc}"


def _raised_in(exc: BaseException, world: Any) -> str | None:
    """The outermost method of `world` in the traceback of `exc`."""
    if world is None:
        return None
    tb = exc.__traceback__
    while tb is not None:
        if tb.tb_frame.f_locals.get("self") is world:
            return tb.tb_frame.f_code.co_name
        tb = tb.tb_next
    return None


def _short(s: str) -> str:
    s = " ".join(str(s).split())
    return s if len(s) <= _MAX_DETAIL else s[:_MAX_DETAIL - 3] + "..."


def _call(member: str, fn: Callable, *args):
    """fn(*args); an exception becomes a failure naming `member`."""
    try:
        return fn(*args)
    except FailMakerError as exc:
        raise _Fail(f"{member}(): {exc}") from None
    except Exception as exc:
        raise _Fail(f"{member}() raised {type(exc).__name__}: {exc}") from None


# ------------------------------------------------------------------------------------ 1. loads
def _check_loads(ctx: _Ctx) -> str:
    from failmaker.envs.base import CONTRACT, missing_members
    from failmaker.envs.registry import world_spec
    from failmaker.players import load_player

    try:
        spec = world_spec(ctx.world_str)
    except FailMakerError as exc:
        raise _Fail(str(exc)) from None
    missing = missing_members(spec.cls)
    if missing:
        raise _Fail(f"{spec.cls.__name__} lacks contract members: {', '.join(missing)}")
    cls_name = spec.cls.__name__
    try:
        cfg = spec.config_class.for_npcs(ctx.npcs, **ctx.world_opts)
    except FailMakerError as exc:
        raise _Fail(f"Config.for_npcs: {exc}") from None
    except Exception as exc:
        raise _Fail(f"Config.for_npcs({ctx.npcs}, ...) raised {type(exc).__name__}: {exc}") from None
    d = _call("Config.to_dict", cfg.to_dict)
    try:
        json.dumps(d, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise _Fail(f"Config.to_dict() is not JSON-serialisable: {exc}") from None
    try:
        world = spec.make(ctx.npcs, ctx.world_opts, batch=ctx.B)
    except FailMakerError as exc:
        raise _Fail(str(exc)) from None
    except Exception as exc:
        raise _Fail(f"constructing {cls_name} raised {type(exc).__name__}: {exc}") from None
    lacks = [m for m in CONTRACT["instance attributes"] if not hasattr(world, m)]
    if lacks:
        raise _Fail(f"{cls_name}.__init__ does not set {', '.join(lacks)}")
    bad = []
    if world.n != ctx.npcs:
        bad.append(f"n = {world.n!r}, expected {ctx.npcs}")
    if world.A != ctx.npcs + 1:
        bad.append(f"A = {world.A!r}, expected {ctx.npcs + 1}")
    for m in ("player_obs_dim", "npc_obs_dim", "state_dim", "action_dim", "player_action_dim"):
        v = getattr(world, m)
        if not isinstance(v, (int, np.integer)) or isinstance(v, bool) or v < 1:
            bad.append(f"{m} = {v!r}, expected an integer >= 1")
    horizon = getattr(world.cfg, "horizon", None)
    if not isinstance(horizon, (int, np.integer)) or horizon < 1:
        bad.append(f"cfg.horizon = {horizon!r}, expected an integer >= 1")
    if bad:
        raise _Fail("; ".join(bad))
    ctx.spec, ctx.world = spec, world
    try:
        p = load_player(ctx.player, spec.key)
    except FailMakerError as exc:
        raise _Fail(f"player: {exc}") from None
    return f"{spec.name} ({cls_name}), N={ctx.npcs}, B={ctx.B}, T={ctx.T}, player {getattr(p, 'spec', ctx.player)}"


# ----------------------------------------------------------------------------------- 2. shapes
def _check_shapes(ctx: _Ctx) -> str:
    w, B, N, A = ctx.world, ctx.B, ctx.npcs, ctx.npcs + 1
    rng = ctx.rng(1)
    init = _call("sample_initial_states", w.sample_initial_states, ctx.rng(0), B)
    problems = _init_problems(init, B, A)
    if problems:
        raise _Fail("sample_initial_states: " + "; ".join(problems))
    _call("reset", w.reset, _copy(init), None)
    if w.B != B:
        raise _Fail(f"reset: world.B is {w.B!r}, expected {B} (the initial state's batch)")
    problems = _observation_problems(w, B, N, A)
    if problems:
        raise _Fail("after reset: " + "; ".join(problems))
    from failmaker.envs.base import check_step

    steps = min(_SHAPE_STEPS, ctx.T)
    for t in range(steps):
        a0 = rng.uniform(-1.0, 1.0, (B, w.player_action_dim))
        a = rng.uniform(-1.0, 1.0, (B, N, w.action_dim))
        out = _call("step", w.step, a0, a)
        try:
            _, touch, _ = check_step(w, out)
        except FailMakerError as exc:
            raise _Fail(f"step {t}: {exc}") from None
        asym = np.argwhere(touch != np.swapaxes(touch, 1, 2))
        if asym.size:
            b, i, j = asym[0]
            raise _Fail(f"step {t}: touch not symmetric in episode {b} (touch[{i}, {j}] != touch[{j}, {i}])")
        problems = _observation_problems(w, B, N, A)
        if problems:
            raise _Fail(f"after step {t}: " + "; ".join(problems))
    return f"initial state keys {', '.join(sorted(init))}; every member's shape right after reset and {steps} steps"


def _init_problems(init: Any, B: int, A: int) -> list[str]:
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


def _observation_problems(w, B: int, N: int, A: int) -> list[str]:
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


# ------------------------------------------------------------------------------ 3. determinism
# Episodes arrays compared, most telling first (a tie on the step reports the first listed)
_STATE_ARRAYS = ("px", "py", "heading", "obs0", "obs")  # (B, T + 1, ...): index i is the state after step i - 1
_STEP_ARRAYS = ("touch", "hit", "r_hat", "act0", "active")  # (B, T, ...)
_EPISODE_ARRAYS = ("player_fail_step",)  # (B,)
_ALL = _STATE_ARRAYS + _STEP_ARRAYS + _EPISODE_ARRAYS
# the axis (after batch and time) that names an agent or an NPC, for the report
_WHO = {"px": "agent", "py": "agent", "heading": "agent", "hit": "agent", "touch": "agent",
        "obs": "NPC", "r_hat": "NPC"}


def _check_determinism(ctx: _Ctx) -> str:
    w, B = ctx.world, ctx.B
    i1 = _call("sample_initial_states", w.sample_initial_states, ctx.rng(2), B)
    i2 = _call("sample_initial_states", w.sample_initial_states, ctx.rng(2), B)
    if sorted(i1) != sorted(i2):
        raise _Fail(f"sample_initial_states: keys differ between two draws with one seed ({sorted(i1)} vs {sorted(i2)})")
    for k in sorted(i1):
        neq = np.argwhere(~_equal(np.asarray(i1[k]), np.asarray(i2[k])))
        if neq.size:
            b, j = neq[0]
            raise _Fail(f"sample_initial_states: {k} differs between two draws with one seed (episode {b}, agent {j})")
    acts = _random_actions(ctx, ctx.rng(3))
    kept = _copy(i1)
    from failmaker.rollout import replay_policy

    e1 = _roll(ctx, i1, replay_policy(acts), copy=False)
    for k in sorted(kept):
        if not np.array_equal(np.asarray(i1[k]), kept[k], equal_nan=True):
            raise _Fail(f"a rollout changed the initial-state array {k!r} it was given (reset must copy it)")
    e2 = _roll(ctx, i1, replay_policy(acts))
    diff = _first_diff(_arrays(e1), _arrays(e2))
    if diff:
        raise _Fail(f"second run from the same state and actions: {diff}")
    return f"{B} episodes identical in two runs (lengths {_lengths(e1)})"


# ----------------------------------------------------------------------- 4. batch independence
def _check_batch_independence(ctx: _Ctx) -> str:
    from failmaker.rollout import Episodes, replay_policy

    w, B = ctx.world, ctx.B
    init = _call("sample_initial_states", w.sample_initial_states, ctx.rng(4), B)
    acts = _random_actions(ctx, ctx.rng(5))
    full = _roll(ctx, init, replay_policy(acts))
    alone = Episodes.concat([_roll(ctx, _rows(init, [b]), replay_policy(acts[b:b + 1])) for b in range(B)])
    diff = _first_diff(_arrays(full), _arrays(alone))
    if diff:
        raise _Fail(f"each episode alone vs in the batch: {diff}")
    rev = np.arange(B)[::-1]
    back = _roll(ctx, _rows(init, rev), replay_policy(acts[rev])).select(rev)
    diff = _first_diff(_arrays(full), _arrays(back))
    if diff:
        raise _Fail(f"batch in reversed order vs in order: {diff}")
    return f"{B} episodes identical in one batch, one by one and in reversed order"


# ---------------------------------------------------------------------------- 5. presence mask
def _check_presence(ctx: _Ctx) -> str:
    from failmaker.rollout import replay_policy

    w, B, N, A = ctx.world, ctx.B, ctx.npcs, ctx.npcs + 1
    if N < 2:
        return "N=1: nothing to check"
    absent = 1 + np.arange(B) % N  # agent index of the absent NPC in each episode
    rows = np.arange(B)
    present = np.ones((B, A), dtype=bool)
    present[rows, absent] = False
    init = _call("sample_initial_states", w.sample_initial_states, ctx.rng(6), B)
    other = _call("sample_initial_states", w.sample_initial_states, ctx.rng(7), B)
    moved = _copy(init)
    for k in moved:
        moved[k][rows, absent] = np.asarray(other[k])[rows, absent]
    acts = _random_actions(ctx, ctx.rng(8))
    acts2 = acts.copy()
    acts2[rows, :, absent - 1] = _random_actions(ctx, ctx.rng(9))[rows, :, absent - 1]
    e1 = _roll(ctx, init, replay_policy(acts), present=present)
    e2 = _roll(ctx, moved, replay_policy(acts2), present=present)
    for label, ep in (("", e1), ("with its state changed: ", e2)):
        bad = _absent_activity(ep, absent)
        if bad:
            raise _Fail(label + bad)
    a1, a2 = _arrays(e1), _arrays(e2)
    for d in (a1, a2):  # blank what belongs to the absent NPC
        for name in ("px", "py", "heading"):
            if d.get(name) is not None:
                d[name] = d[name].copy()
                d[name][rows, :, absent] = 0.0
        for name in ("obs", "r_hat"):
            d[name] = d[name].copy()
            d[name][rows, :, absent - 1] = 0.0
    diff = _first_diff(a1, a2, absent=absent)
    if diff:
        raise _Fail(f"the absent NPC's state leaks: {diff}")
    return (f"an absent NPC (one per episode, each of the {N} in turn) stays put, touches nothing and "
            f"changes nothing else when its state and actions change")


def _absent_activity(ep, absent: np.ndarray) -> str | None:
    """What the absent NPC did in `ep`: moved, touched an agent, hit something (None: nothing)."""
    length = ep.length
    for b, k in enumerate(absent):
        L = int(length[b])
        for name, arr in (("px", ep.px), ("py", ep.py)):
            moved = np.nonzero(arr[b, 1:L + 1, k] != arr[b, 0, k])[0]
            if moved.size:
                return f"step {moved[0]}: absent NPC {k} moved in episode {b} ({name})"
        touch = ep.touch[b, :L, k, :] | ep.touch[b, :L, :, k]
        if touch.any():
            t, j = np.argwhere(touch)[0]
            return f"step {t}: absent NPC {k} touches agent {j} in episode {b}"
        hits = np.nonzero(ep.hit[b, :L, k])[0]
        if hits.size:
            return f"step {hits[0]}: absent NPC {k} hit code {int(ep.hit[b, hits[0], k])} in episode {b}"
    return None


# ----------------------------------------------------------------------------- 6. exact replay
def _check_replay(ctx: _Ctx) -> str:
    from failmaker.rollout import replay_policy

    w, B, N, A = ctx.world, ctx.B, ctx.npcs, ctx.npcs + 1
    init = _call("sample_initial_states", w.sample_initial_states, ctx.rng(10), B)
    present = np.ones((B, A), dtype=bool)
    if N >= 2:
        half = np.arange(0, B, 2)
        present[half, 1 + (half // 2) % N] = False
    rng = ctx.rng(11)
    weights = rng.normal(0.0, 1.0, (w.npc_obs_dim, w.action_dim)) / np.sqrt(w.npc_obs_dim)
    noise = rng.normal(0.0, 0.5, (B, ctx.T, N, w.action_dim))

    def policy(obs: np.ndarray, t: int) -> np.ndarray:  # closed loop, sometimes outside [-1, 1] (clipped)
        return np.tanh(np.nan_to_num(obs) @ weights) * 1.2 + noise[:, t]

    rec = _roll(ctx, init, policy, present=present)
    rep = _roll(ctx, rec.init, replay_policy(rec.act), present=rec.present)
    names = ("px", "py", "heading", "touch", "hit", "active", "player_fail_step")
    diff = _first_diff(_arrays(rec, names), _arrays(rep, names))
    if diff:
        raise _Fail(f"replaying the recorded NPC actions: {diff}")
    return f"{B} closed-loop episodes replayed exactly (lengths {_lengths(rec)})"


# ----------------------------------------------------------------------------------- helpers
def _roll(ctx: _Ctx, init: dict, policy, present: np.ndarray | None = None, copy: bool = True):
    """One rollout on the checked world with a freshly loaded player."""
    from failmaker.players import load_player
    from failmaker.rollout import rollout

    player = load_player(ctx.player, ctx.spec.key)
    return rollout(ctx.world, player, _copy(init) if copy else init, policy,
                   present=None if present is None else present.copy())


def _random_actions(ctx: _Ctx, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (ctx.B, ctx.T, ctx.npcs, ctx.world.action_dim))


def _copy(init: dict) -> dict:
    return {k: np.array(v, copy=True) for k, v in init.items()}


def _rows(init: dict, idx) -> dict:
    return {k: np.asarray(v)[idx] for k, v in init.items()}


def _lengths(ep) -> str:
    L = ep.length
    return f"{L.min()}-{L.max()}" if L.min() != L.max() else f"{L.min()}"


def _arrays(ep, names: tuple[str, ...] = _ALL) -> dict[str, np.ndarray | None]:
    return {n: getattr(ep, n) for n in names}


def _equal(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Elementwise equality, NaN equal to NaN."""
    eq = x == y
    if np.issubdtype(x.dtype, np.inexact) and np.issubdtype(y.dtype, np.inexact):
        eq |= np.isnan(x) & np.isnan(y)
    return eq


def _first_diff(a: dict, b: dict, absent: np.ndarray | None = None) -> str | None:
    """Where the episode arrays `a` and `b` first differ within the played steps (`active`; what
    lies past an episode's length is padding, and a batch goes on stepping a copy whose episode
    ended while others play): the earliest step, then the lowest episode, then the first array
    in _ALL's order; None when identical."""
    best = None  # (state index, episode, order, message)
    played = np.minimum(a["active"].sum(axis=1), b["active"].sum(axis=1))  # (B,) steps both played
    for order, name in enumerate(n for n in _ALL if n in a):
        x, y = a[name], b[name]
        if x is None and y is None:
            continue
        if x is None or y is None or x.shape != y.shape:
            return (f"{name} has shape {None if x is None else x.shape} in one run and "
                    f"{None if y is None else y.shape} in the other")
        neq = ~_equal(x, y)
        if name in _STATE_ARRAYS or (name in _STEP_ARRAYS and name != "active"):
            last = played + 1 if name in _STATE_ARRAYS else played  # states 0..L, steps 0..L-1
            inside = np.arange(x.shape[1])[None, :] < last[:, None]
            neq &= inside.reshape(inside.shape + (1,) * (x.ndim - 2))
        if not neq.any():
            continue
        idx = np.argwhere(neq)
        if name in _EPISODE_ARRAYS:
            e = int(idx[0][0])
            cand = (np.inf, e, order, f"{name} differs in episode {e} ({x[e]} vs {y[e]})")
        else:
            key = idx[:, 1] if name in _STATE_ARRAYS else idx[:, 1] + 1
            first = np.lexsort((idx[:, 0], key))[0]
            e, t = int(idx[first, 0]), int(idx[first, 1])
            who = ""
            if name in _WHO and idx.shape[1] > 2:
                who = f" ({_WHO[name]} {int(idx[first, 2]) + (1 if _WHO[name] == 'NPC' else 0)})"
            where = (("initial state" if t == 0 else f"step {t - 1}") if name in _STATE_ARRAYS else f"step {t}")
            extra = f" (NPC {int(absent[e])} absent)" if absent is not None else ""
            cand = (int(key[first]), e, order, f"{where}: {name}{who} differs in episode {e}{extra}")
        if best is None or cand[:3] < best[:3]:
            best = cand
    return None if best is None else best[3]
