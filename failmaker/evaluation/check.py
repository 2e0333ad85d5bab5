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

After the points, when "loads" passed, two reports that never fail: "zero action" (player and NPC
failure % with every NPC at the zero action, where FailMaker's NPCs start; a NOTE where NPCs fail)
and "drawing" (how records of the world are drawn; a NOTE where an env lists rgb_array rendering
but cannot draw, so its records are drawn as dots).

A point whose prerequisite failed is not run: ok False, detail "skipped: <point> failed"
(shapes needs loads; determinism needs shapes; batch independence and exact replay need
determinism; presence mask needs batch independence). Episodes are compared over the steps
they played (past its length an episode's arrays are padding, or the copy's state after its end
where the batch went on). An exception raised inside a check
becomes that point's failure, naming the world method that raised where it can be found.
The points' code is in check_points.py; this module runs them in order.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from failmaker.errors import ConfigError, FailMakerError
from failmaker.evaluation.check_points import CHECKS, REPORTS, Ctx, Fail

POINTS = ("loads", "shapes", "determinism", "batch independence", "presence mask", "exact replay")
REQUIRES = {
    "shapes": "loads",
    "determinism": "shapes",
    "batch independence": "determinism",
    "presence mask": "batch independence",
    "exact replay": "determinism",
}
_MAX_DETAIL = 240


@dataclass(frozen=True)
class CheckResult:
    name: str  # the contract point
    ok: bool
    detail: str  # short: what passed, or what failed where ("step 3: touch (agent 0) differs in episode 2")
    note: bool = False  # a report (never a failure) the user should read


def check_world(
    world: str,
    npcs: int = 1,
    world_opts: dict | None = None,
    player: str | None = None,
    episodes: int = 8,
    seed: int = 0,
) -> list[CheckResult]:
    """Check `world` (a built-in name, 'module:Class' or 'path/to/file.py:Class') with N = `npcs`
    NPCs, options `world_opts`, the player `player` (None: the world's own) and B = `episodes`
    copies; one CheckResult per point of POINTS, in that order (the module docstring says what
    each checks). Never raises for a misbehaving world; a bad `episodes` is a ConfigError."""
    if not isinstance(episodes, int) or isinstance(episodes, bool) or episodes < 1:
        raise ConfigError(f"episodes must be an integer >= 1, got {episodes!r}")
    ctx = Ctx(world, npcs, dict(world_opts or {}), player, episodes, int(seed))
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
        passed, detail = _run(CHECKS[name], ctx)
        ok[name] = passed
        results.append(CheckResult(name, passed, _short(detail)))
    if ok["loads"]:
        for name, report in REPORTS.items():
            detail, note = _report(report, ctx)
            results.append(CheckResult(name, True, _short(detail), note=note))
    return results


def _report(report: Callable[[Ctx], tuple[str, bool]], ctx: Ctx) -> tuple[str, bool]:
    """A report's (detail, note); one that raises is a note saying so, never a failed point."""
    try:
        return report(ctx)
    except Fail as f:
        return f"could not be made: {f}", True
    except Exception as exc:
        return f"could not be made: {type(exc).__name__}: {exc}", True


def format_results(results: list[CheckResult]) -> str:
    """One line per point: PASS, FAIL or SKIP (a point it depends on failed), the point, its detail;
    then the reports: INFO, or NOTE where there is something to read."""
    width = max((len(r.name) for r in results), default=0)
    label = lambda r: (
        ("NOTE" if r.note else "INFO" if r.name in REPORTS else "PASS")
        if r.ok
        else "SKIP"
        if r.detail.startswith("skipped:")
        else "FAIL"
    )
    return "\n".join(f"{label(r)}  {r.name:<{width}}  {r.detail}" for r in results)


def _run(fn: Callable[[Ctx], str], ctx: Ctx) -> tuple[bool, str]:
    try:
        return True, fn(ctx)
    except Fail as f:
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
    return s if len(s) <= _MAX_DETAIL else s[: _MAX_DETAIL - 3] + "..."
