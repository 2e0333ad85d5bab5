"""The six contract points of `failmaker.evaluation.check`, one function each (what each checks is in
check.py's docstring); each takes the shared `Ctx` and returns its detail or raises `Fail`."""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from failmaker.envs.base import (
    CONTRACT,
    World,
    check_step,
    initial_state_problems,
    missing_members,
    observation_problems,
)
from failmaker.envs.pettingzoo.draw import drawing_status
from failmaker.envs.pettingzoo.world import PettingZooWorld
from failmaker.envs.registry import world_spec
from failmaker.envs.rollout import Episodes, replay_policy, rollout
from failmaker.errors import FailMakerError
from failmaker.evaluation.episode_diff import arrays, copy_init, equal, first_diff, lengths
from failmaker.players import load_player

_SHAPE_STEPS = 3  # steps the shapes point takes


class Fail(Exception):
    """A failed contract point with its detail."""


@dataclass
class Ctx:
    """What the points share: the request, and the world the loads point built (spec, world)."""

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


def _call(member: str, fn: Callable, *args):
    """fn(*args); an exception becomes a failure naming `member`."""
    try:
        return fn(*args)
    except FailMakerError as exc:
        raise Fail(f"{member}(): {exc}") from None
    except Exception as exc:
        raise Fail(f"{member}() raised {type(exc).__name__}: {exc}") from None


# ------------------------------------------------------------------------------------ 1. loads
def _check_loads(ctx: Ctx) -> str:
    try:
        spec = world_spec(ctx.world_str)
    except FailMakerError as exc:
        raise Fail(str(exc)) from None
    missing = missing_members(spec.cls)
    if missing:
        raise Fail(f"{spec.cls.__name__} lacks contract members: {', '.join(missing)}")
    cls_name = spec.cls.__name__
    try:
        cfg = spec.config_class.for_npcs(ctx.npcs, **ctx.world_opts)
    except FailMakerError as exc:
        raise Fail(f"Config.for_npcs: {exc}") from None
    except Exception as exc:
        raise Fail(f"Config.for_npcs({ctx.npcs}, ...) raised {type(exc).__name__}: {exc}") from None
    d = _call("Config.to_dict", cfg.to_dict)
    try:
        json.dumps(d, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise Fail(f"Config.to_dict() is not JSON-serialisable: {exc}") from None
    try:
        world = spec.make(ctx.npcs, ctx.world_opts, batch=ctx.B)
    except FailMakerError as exc:
        raise Fail(str(exc)) from None
    except Exception as exc:
        raise Fail(f"constructing {cls_name} raised {type(exc).__name__}: {exc}") from None
    lacks = [m for m in CONTRACT["instance attributes"] if not hasattr(world, m)]
    if lacks:
        raise Fail(f"{cls_name}.__init__ does not set {', '.join(lacks)}")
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
        raise Fail("; ".join(bad))
    ctx.spec, ctx.world = spec, world
    try:
        p = load_player(ctx.player, spec.key)
    except FailMakerError as exc:
        raise Fail(f"player: {exc}") from None
    return f"{spec.name} ({cls_name}), N={ctx.npcs}, B={ctx.B}, T={ctx.T}, player {getattr(p, 'spec', ctx.player)}"


# ----------------------------------------------------------------------------------- 2. shapes
def _check_shapes(ctx: Ctx) -> str:
    w, B, N, A = ctx.world, ctx.B, ctx.npcs, ctx.npcs + 1
    rng = ctx.rng(1)
    init = _call("sample_initial_states", w.sample_initial_states, ctx.rng(0), B)
    problems = initial_state_problems(init, B, A)
    if problems:
        raise Fail("sample_initial_states: " + "; ".join(problems))
    _call("reset", w.reset, copy_init(init), None)
    if w.B != B:
        raise Fail(f"reset: world.B is {w.B!r}, expected {B} (the initial state's batch)")
    problems = observation_problems(w, B, N, A)
    if problems:
        raise Fail("after reset: " + "; ".join(problems))
    steps = min(_SHAPE_STEPS, ctx.T)
    for t in range(steps):
        a0 = rng.uniform(-1.0, 1.0, (B, w.player_action_dim))
        a = rng.uniform(-1.0, 1.0, (B, N, w.action_dim))
        out = _call("step", w.step, a0, a)
        try:
            _, touch, _ = check_step(w, out)
        except FailMakerError as exc:
            raise Fail(f"step {t}: {exc}") from None
        asym = np.argwhere(touch != np.swapaxes(touch, 1, 2))
        if asym.size:
            b, i, j = asym[0]
            raise Fail(f"step {t}: touch not symmetric in episode {b} (touch[{i}, {j}] != touch[{j}, {i}])")
        problems = observation_problems(w, B, N, A)
        if problems:
            raise Fail(f"after step {t}: " + "; ".join(problems))
    return f"initial state keys {', '.join(sorted(init))}; every member's shape right after reset and {steps} steps"


# ------------------------------------------------------------------------------ 3. determinism
def _check_determinism(ctx: Ctx) -> str:
    w, B = ctx.world, ctx.B
    i1 = _call("sample_initial_states", w.sample_initial_states, ctx.rng(2), B)
    i2 = _call("sample_initial_states", w.sample_initial_states, ctx.rng(2), B)
    if sorted(i1) != sorted(i2):
        raise Fail(f"sample_initial_states: keys differ between two draws with one seed ({sorted(i1)} vs {sorted(i2)})")
    for k in sorted(i1):
        neq = np.argwhere(~equal(np.asarray(i1[k]), np.asarray(i2[k])))
        if neq.size:
            b, j = neq[0]
            raise Fail(f"sample_initial_states: {k} differs between two draws with one seed (episode {b}, agent {j})")
    acts = _random_actions(ctx, ctx.rng(3))
    kept = copy_init(i1)

    e1 = _roll(ctx, i1, replay_policy(acts), copy=False)
    for k in sorted(kept):
        if not np.array_equal(np.asarray(i1[k]), kept[k], equal_nan=True):
            raise Fail(f"a rollout changed the initial-state array {k!r} it was given (reset must copy it)")
    e2 = _roll(ctx, i1, replay_policy(acts))
    diff = first_diff(arrays(e1), arrays(e2))
    if diff:
        raise Fail(f"second run from the same state and actions: {diff}")
    return f"{B} episodes identical in two runs (lengths {lengths(e1)})"


# ----------------------------------------------------------------------- 4. batch independence
def _check_batch_independence(ctx: Ctx) -> str:
    w, B = ctx.world, ctx.B
    init = _call("sample_initial_states", w.sample_initial_states, ctx.rng(4), B)
    acts = _random_actions(ctx, ctx.rng(5))
    full = _roll(ctx, init, replay_policy(acts))
    alone = Episodes.concat([_roll(ctx, _rows(init, [b]), replay_policy(acts[b : b + 1])) for b in range(B)])
    diff = first_diff(arrays(full), arrays(alone))
    if diff:
        raise Fail(f"each episode alone vs in the batch: {diff}")
    rev = np.arange(B)[::-1]
    back = _roll(ctx, _rows(init, rev), replay_policy(acts[rev])).select(rev)
    diff = first_diff(arrays(full), arrays(back))
    if diff:
        raise Fail(f"batch in reversed order vs in order: {diff}")
    return f"{B} episodes identical in one batch, one by one and in reversed order"


# ---------------------------------------------------------------------------- 5. presence mask
def _check_presence(ctx: Ctx) -> str:
    w, B, N, A = ctx.world, ctx.B, ctx.npcs, ctx.npcs + 1
    if N < 2:
        return "N=1: nothing to check"
    absent = 1 + np.arange(B) % N  # agent index of the absent NPC in each episode
    rows = np.arange(B)
    present = np.ones((B, A), dtype=bool)
    present[rows, absent] = False
    init = _call("sample_initial_states", w.sample_initial_states, ctx.rng(6), B)
    other = _call("sample_initial_states", w.sample_initial_states, ctx.rng(7), B)
    moved = copy_init(init)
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
            raise Fail(label + bad)
    a1, a2 = arrays(e1), arrays(e2)
    for d in (a1, a2):  # blank what belongs to the absent NPC
        for name in ("px", "py", "heading"):
            if d.get(name) is not None:
                d[name] = d[name].copy()
                d[name][rows, :, absent] = 0.0
        for name in ("obs", "r_hat"):
            d[name] = d[name].copy()
            d[name][rows, :, absent - 1] = 0.0
    diff = first_diff(a1, a2, absent=absent)
    if diff:
        raise Fail(f"the absent NPC's state leaks: {diff}")
    return (
        f"an absent NPC (one per episode, each of the {N} in turn) stays put, touches nothing and "
        f"changes nothing else when its state and actions change"
    )


def _absent_activity(ep, absent: np.ndarray) -> str | None:
    """What the absent NPC did in `ep`: moved, touched an agent, hit something (None: nothing)."""
    length = ep.length
    for b, k in enumerate(absent):
        L = int(length[b])
        for name, arr in (("px", ep.px), ("py", ep.py)):
            moved = np.nonzero(arr[b, 1 : L + 1, k] != arr[b, 0, k])[0]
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
def _check_replay(ctx: Ctx) -> str:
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
    diff = first_diff(arrays(rec, names), arrays(rep, names))
    if diff:
        raise Fail(f"replaying the recorded NPC actions: {diff}")
    return f"{B} closed-loop episodes replayed exactly (lengths {lengths(rec)})"


# ----------------------------------------------------------------------------------- helpers
def _roll(ctx: Ctx, init: dict, policy, present: np.ndarray | None = None, copy: bool = True):
    """One rollout on the checked world with a freshly loaded player."""
    player = load_player(ctx.player, ctx.spec.key)
    return rollout(
        ctx.world,
        player,
        copy_init(init) if copy else init,
        policy,
        present=None if present is None else present.copy(),
    )


def _random_actions(ctx: Ctx, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1.0, 1.0, (ctx.B, ctx.T, ctx.npcs, ctx.world.action_dim))


def _rows(init: dict, idx) -> dict:
    return {k: np.asarray(v)[idx] for k, v in init.items()}


# -------------------------------------------------------- reports (not contract points: never fail)
def _report_zero_action(ctx: Ctx) -> tuple[str, bool]:
    """How competent the world's NPCs are before any training: episodes with every NPC at the zero
    action, which is where FailMaker's NPCs start (with actor_zero_init, exactly there). A note
    where NPCs fail: training then starts from NPCs that crash."""
    w = ctx.world
    init = _call("sample_initial_states", w.sample_initial_states, ctx.rng(11), ctx.B)
    zero = np.zeros((ctx.B, ctx.npcs, w.action_dim))
    ep = _roll(ctx, init, lambda obs, t: zero)
    player, natural = 100 * ep.player_failed.mean(), 100 * ep.natural_failed.mean()
    npc = 100 * ep.npc_failed.any(axis=1).mean()
    detail = (
        f"every NPC at the zero action, {ctx.B} episodes: player failure {player:.1f} % (natural {natural:.1f} %), "
        f"some NPC failed in {npc:.1f} %"
    )
    if npc > 0:
        detail += (
            "; NPCs crash before any training (they start near the zero action): a competent zero action "
            "helps (docs/worlds.md)"
        )
    return detail, npc > 0


def _report_drawing(ctx: Ctx) -> tuple[str, bool]:
    """How `render`, `report` and `catalog` draw this world's records."""
    cls = ctx.spec.cls
    if issubclass(cls, PettingZooWorld):
        draws, detail = drawing_status(cls, ctx.world)
        return detail, not draws
    own = cls.frames.__func__ is not World.frames.__func__
    return ("the world draws its own frames (frames())" if own else "records are drawn as dots and paths"), False


REPORTS: dict[str, Callable[[Ctx], tuple[str, bool]]] = {
    "zero action": _report_zero_action,
    "drawing": _report_drawing,
}  # report -> (its line, whether it is a note to read)

CHECKS: dict[str, Callable[[Ctx], str]] = {
    "loads": _check_loads,
    "shapes": _check_shapes,
    "determinism": _check_determinism,
    "batch independence": _check_batch_independence,
    "presence mask": _check_presence,
    "exact replay": _check_replay,
}  # point -> its check, by the names of check.POINTS
