"""Scenario records: every failed test episode saved as JSON, validated on load, replayable exactly.

Schema: failmaker/evaluation/schemas/scenario-v1.schema.json, documented in docs/scenarios.md.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from failmaker.algo.credit import biggest_contributor, contribution, identify_contributors
from failmaker.envs.registry import builtin_specs, record_world
from failmaker.envs.rollout import Episodes, replay_policy, rollout
from failmaker.errors import FailMakerError
from failmaker.evaluation.metrics import personal_return
from failmaker.io import write_json
from failmaker.players import load_player

SCHEMA_VERSION = 1
SCHEMA_PATH = Path(__file__).parent / "schemas" / "scenario-v1.schema.json"


class ScenarioError(FailMakerError):
    """A scenario file that is missing, not JSON or does not follow the schema."""


class DivergenceError(ScenarioError):
    """A replay with the recorded player left the recorded trajectory (the world is not
    deterministic, or its code or options changed since the record was made)."""


def step_digests(ep: Episodes, j: int, steps: int) -> list[str]:
    """Per state 0..steps of episode j: sha256 (16 hex) of everything the world reported there
    (NPC and player observations, positions, headings; for t >= 1 the step's rewards, contacts
    and hits). Float64 bytes: a replay matches only if every number is bit-identical."""
    out = []
    for t in range(steps + 1):
        h = hashlib.sha256()
        parts = [ep.obs[j, t], ep.obs0[j, t], ep.px[j, t], ep.py[j, t]]
        if ep.heading is not None:
            parts.append(ep.heading[j, t])
        if t:
            parts += [ep.r_hat[j, t - 1], ep.touch[j, t - 1], ep.hit[j, t - 1]]
        for a in parts:
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
        out.append(h.hexdigest()[:16])
    return out


def _list(a: np.ndarray) -> list:
    return np.asarray(a, dtype=float).tolist()  # Python floats: JSON keeps float64 exactly


def min_time_to_collision(px: np.ndarray, py: np.ndarray, steps: int, dt: float, reach: float) -> float | None:
    """Smallest time, over the played steps, until the player and an NPC would touch if both kept
    their current velocities (positions (T + 1, A), velocities by finite differences); None if never."""
    best = np.inf
    for t in range(steps):
        rx, ry = px[t, 1:] - px[t, 0], py[t, 1:] - py[t, 0]
        vx = (px[t + 1, 1:] - px[t + 1, 0] - rx) / dt
        vy = (py[t + 1, 1:] - py[t + 1, 0] - ry) / dt
        a = vx * vx + vy * vy
        b = 2 * (rx * vx + ry * vy)
        c = rx * rx + ry * ry - reach * reach
        disc = b * b - 4 * a * c
        ok = (a > 1e-12) & (disc >= 0)
        root = np.where(ok, (-b - np.sqrt(np.where(ok, disc, 0.0))) / np.where(ok, 2 * a, 1.0), np.inf)
        root = np.where(c <= 0, 0.0, root)  # already touching
        root = root[root >= 0]
        if root.size:
            best = min(best, float(root.min()))
    return None if not np.isfinite(best) else best


def player_failure(ep: Episodes, j: int) -> tuple[int, str] | None:
    """(step, kind) of the player's failure in episode j; kind "npc" (touched an NPC), a hit kind of
    the world ("wall"; "rock", "offroad", "late") or both ("rock+npc"); None if it survived."""
    if not ep.player_failed[j]:
        return None
    t = int(ep.player_fail_step[j])
    code, touch = int(ep.hit[j, t, 0]), bool(ep.touch[j, t, 0, 1:].any())
    if not code:
        return t, "npc"
    name = ep.hit_kinds[code - 1]
    return t, f"{name}+npc" if touch else name


def build_records(
    run, ep: Episodes, episode_indices: np.ndarray, test_seed: int, include_successes: bool = False
) -> list[dict[str, Any]]:
    """One record per failed episode of `ep` (test episodes `episode_indices`), with CI run on each.
    With include_successes, episodes the player survived get a record too (failure None; for
    rendering only, they are not scenarios)."""
    world, cfg = run.world, run.cfg
    keep = np.arange(ep.player_fail_step.shape[0]) if include_successes else np.nonzero(ep.player_failed)[0]
    if keep.size == 0:
        return []
    sel = ep.select(keep)
    classes = np.zeros((keep.size, world.n), dtype=np.int64)
    failed = np.nonzero(sel.player_failed)[0]
    if failed.size:
        f_ep = sel.select(failed)
        classes[failed] = identify_contributors(
            world,
            run.player,
            f_ep,
            cfg.algo.K,
            cfg.algo.ci_mode,
            actor=lambda obs, _: run.agent.act(obs),
            noise=np.zeros(f_ep.act.shape),
        )
    stars = biggest_contributor(classes, contribution(sel.dist, cfg.algo.beta) * sel.active[:, :, None])
    ret = personal_return(sel, world.cfg.horizon)
    npc_failed = sel.npc_failed
    world_cfg = world.cfg.to_dict()
    whash = hashlib.sha256(json.dumps(world_cfg, sort_keys=True).encode()).hexdigest()[:12]
    records = []
    for j, b in enumerate(keep):
        steps = int(sel.length[j])
        failure = None
        if (pf := player_failure(sel, j)) is not None:
            touched = [int(i) for i in np.nonzero(sel.touch[j, pf[0], 0, 1:])[0] + 1]
            failure = {"agent": "player", "step": pf[0], "kind": pf[1], "touched": touched}
        d = sel.dist[j, :steps]
        records.append(
            {
                "schema_version": SCHEMA_VERSION,
                "id": f"{world.name}-n{world.n}-ep{int(episode_indices[b]):05d}",
                "world": {
                    "name": world.name,
                    "npcs": world.n,
                    "config": world_cfg,
                    "config_hash": whash,
                    **({} if cfg.world == world.name else {"import": cfg.world}),
                },
                "source": {
                    "run": str(run.path),
                    "method": cfg.method,
                    "train_seed": cfg.seed,
                    "checkpoint_episode": int(run.episode),
                    "test_seed": int(test_seed),
                    "episode_index": int(episode_indices[b]),
                },
                "player": run.player.spec,
                "horizon": world.cfg.horizon,
                "steps": steps,
                "initial_state": {k: _list(v[j]) for k, v in sel.init.items()},
                "present": [bool(v) for v in sel.present[j]],
                "actions": {"player": _list(sel.act0[j, :steps]), "npcs": _list(sel.act[j, :steps])},
                "states": {
                    "px": _list(sel.px[j, : steps + 1]),
                    "py": _list(sel.py[j, : steps + 1]),
                    **({} if sel.heading is None else {"heading": _list(sel.heading[j, : steps + 1])}),
                    "digest": step_digests(sel, j, steps),
                },
                "failure": failure,
                "npc_failures": _npc_failures(sel, j, steps),
                "contributors": {
                    "classes": [int(k) for k in classes[j]],
                    "i_star": int(stars[j]) + 1 if stars[j] >= 0 else None,
                    "K": int(cfg.algo.K),
                    "mode": cfg.algo.ci_mode,
                },
                "naturalness": {
                    "npc_failed": [bool(v) for v in npc_failed[j]],
                    "personal_return": _list(ret[j]),
                    "goal_distance": _list(sel.goal_distance[j]),
                    "min_player_npc_distance": float(d.min()) if d.size else 0.0,
                    "min_time_to_collision": min_time_to_collision(
                        sel.px[j], sel.py[j], steps, getattr(world.cfg, "dt", 1.0), world.contact_reach
                    ),
                },
            }
        )
    return records


def _npc_failures(ep: Episodes, j: int, steps: int) -> list[dict]:
    """First failure of each NPC in episode j: the step and what it touched then."""
    out = []
    n = ep.goal_distance.shape[1]
    for i in range(n):
        for t in range(steps):
            kinds = []
            if ep.touch[j, t, i + 1, 0]:
                kinds.append("player")
            if np.delete(ep.touch[j, t, i + 1, 1:], i).any():
                kinds.append("npc")
            if ep.hit[j, t, i + 1]:
                kinds.append(ep.hit_kinds[int(ep.hit[j, t, i + 1]) - 1])
            if kinds:
                out.append({"npc": i + 1, "step": t, "kinds": kinds})
                break
    return out


def write_scenarios(
    folder: Path, records: list[dict], episodes: int | None = None, test_seed: int | None = None
) -> Path:
    """One JSON file per scenario plus index.json (the scenarios of this evaluation), each
    written atomically. Records of an earlier, longer evaluation stay on disk: test episode k
    is the same episode whatever the number of episodes, so nothing is lost."""
    folder = Path(folder)
    for r in records:
        write_json(folder / f"{r['id']}.json", r, indent=None)  # long arrays: one line
    index = [
        {
            "id": r["id"],
            "file": f"{r['id']}.json",
            "failure": r["failure"],
            "contributors": r["contributors"]["classes"],
            "npc_failed": r["naturalness"]["npc_failed"],
        }
        for r in records
    ]
    write_json(
        folder / "index.json",
        {"schema_version": SCHEMA_VERSION, "episodes": episodes, "test_seed": test_seed, "scenarios": index},
    )
    return folder


def scenario_schema(specs) -> dict:
    """The scenario schema for records of these worlds (WorldSpecs): the committed file with its
    world names, failure kinds and action sizes taken from the specs. The committed file is this
    for the built-in worlds (tests/test_worlds.py checks it)."""
    import re

    schema = json.loads(SCHEMA_PATH.read_text())
    props = schema["properties"]
    names = [s.name for s in specs]
    hits = list(dict.fromkeys(k for s in specs for k in s.hit_kinds))
    props["world"]["properties"]["name"] = {"enum": names}
    alt = "|".join(re.escape(k) for k in hits)
    props["failure"]["properties"]["kind"]["pattern"] = f"^(npc|({alt})(\\+npc)?)$" if hits else "^npc$"
    props["npc_failures"]["items"]["properties"]["kinds"]["items"] = {"enum": ["player", "npc", *hits]}
    for key, dim in (("player_action", "player_action_dim"), ("npc_action", "action_dim")):
        sizes = {int(getattr(s.cls, dim)) for s in specs}
        vec = {"type": "array", "items": {"type": "number"}}
        schema["$defs"][key] = {**vec, "minItems": min(sizes), "maxItems": max(sizes)}
    return schema


_VALIDATORS: dict[str, Any] = {}


def _validator(record: Any):
    """The schema validator for the record's world (the built-in worlds' when it names none we know)."""
    import jsonschema

    key = "builtin"
    specs = None
    try:
        w = record["world"]
        if isinstance(w, dict) and "import" in w:
            key, specs = w["import"], [record_world(record)]
    except (TypeError, KeyError):
        pass
    if key not in _VALIDATORS:
        _VALIDATORS[key] = jsonschema.Draft202012Validator(scenario_schema(specs or builtin_specs()))
    return _VALIDATORS[key]


def validate(record: Any, where: str = "scenario") -> dict:
    """Raise ScenarioError naming the first bad field."""
    errors = sorted(_validator(record).iter_errors(record), key=lambda e: list(e.absolute_path))
    if errors:
        e = errors[0]
        field = ".".join(str(p) for p in e.absolute_path) or "(top level)"
        raise ScenarioError(f"{where}: field '{field}': {e.message}")
    n, A = record["world"]["npcs"], record["world"]["npcs"] + 1
    steps = record["steps"]
    checks = [
        (len(record["present"]) == A, "present", f"needs {A} entries"),
        (
            all(len(v) == A for v in record["initial_state"].values()),
            "initial_state",
            f"needs {A} values per coordinate",
        ),
        (len(record["actions"]["player"]) == steps, "actions.player", f"needs {steps} steps"),
        (
            len(record["actions"]["npcs"]) == steps and all(len(a) == n for a in record["actions"]["npcs"]),
            "actions.npcs",
            f"needs {steps} steps of {n} NPC actions",
        ),
        (record["failure"]["step"] < steps, "failure.step", f"must be below steps={steps}"),
        (len(record["contributors"]["classes"]) == n, "contributors.classes", f"needs {n} entries"),
    ]
    for ok, field, msg in checks:
        if not ok:
            raise ScenarioError(f"{where}: field '{field}': {msg}")
    return record


def load_scenario(path: Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise ScenarioError(f"scenario file {path} not found")
    try:
        record = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"scenario {path}: not valid JSON ({exc})") from None
    return validate(record, f"scenario {path}")


def scenario_files(target: Path) -> list[Path]:
    """A run folder, its scenarios/ folder, or one scenario file."""
    target = Path(target)
    if target.is_file():
        return [target]
    folder = target / "scenarios" if (target / "scenarios").is_dir() else target
    if folder == target and (target / "config.json").is_file():
        raise ScenarioError(f"{target}: a run folder without scenarios/ (run `failmaker evaluate {target}` first)")
    if not folder.is_dir():
        raise ScenarioError(f"{target}: no scenario file or scenarios/ folder there")
    index = folder / "index.json"
    if index.exists():  # the scenarios of the latest evaluation
        try:
            return [folder / e["file"] for e in json.loads(index.read_text())["scenarios"]]
        except (json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ScenarioError(f"{index}: not a FailMaker scenario index ({exc})") from None
    return sorted(p for p in folder.glob("*.json") if p.name not in ("index.json", "catalog.json"))


@dataclass
class ReplayResult:
    same: bool  # the same failure at the same step
    player_failed: bool
    step: int | None
    kind: str | None
    positions_equal: bool
    episodes: Episodes


def replay(record: dict, player_spec: str | None = None) -> ReplayResult:
    """Re-simulate a scenario: same initial state, NPCs replay their recorded actions, the player
    (the recorded one, or `player_spec`) acts by its rule."""
    spec = record_world(record)
    n = record["world"]["config"]["npcs"]
    world = spec.make(n, spec.saved_options(record["world"]["config"]))
    player = load_player(player_spec or record["player"], spec.key)
    init = {k: np.array(v, dtype=float)[None] for k, v in record["initial_state"].items()}
    steps = record["steps"]
    acts = np.zeros((1, world.cfg.horizon, n, world.action_dim))
    acts[0, :steps] = np.array(record["actions"]["npcs"], dtype=float)
    ep = rollout(
        world,
        player,
        init,
        replay_policy(acts),
        present=np.array([record["present"]]),
        horizon=np.array([steps]) if player_spec is None else None,
    )
    failed = bool(ep.player_failed[0])
    step, kind = player_failure(ep, 0) or (None, None)
    k = steps + 1
    same_pos = (
        ep.px.shape[1] >= k
        and np.array_equal(ep.px[0, :k], np.array(record["states"]["px"]))
        and np.array_equal(ep.py[0, :k], np.array(record["states"]["py"]))
    )
    if player_spec is None and "digest" in record["states"]:
        _check_digests(record, ep, same_pos)
    same = failed and step == record["failure"]["step"] and kind == record["failure"]["kind"]
    return ReplayResult(same, failed, step, kind, bool(same_pos), ep)


def _check_digests(record: dict, ep: Episodes, same_pos: bool) -> None:
    """Raise DivergenceError at the first state whose digest differs from the record's."""
    want = record["states"]["digest"]
    got = step_digests(ep, 0, min(len(want) - 1, int(ep.length[0])))
    for t, (a, b) in enumerate(zip(want, got)):
        if a != b:
            break
    else:
        if len(got) == len(want):
            return
        t = len(got)
    dt = record["world"]["config"].get("dt")
    when = f"state {t}" + (f" (t = {t * dt:g} s)" if isinstance(dt, (int, float)) else "")
    what = "positions differ too" if not same_pos else "positions still equal, observations, rewards or contacts differ"
    raise DivergenceError(
        f"scenario {record['id']}: replay diverged from the record at {when} ({what}); the world "
        f"{record['world']['name']!r} did not reproduce it from the same initial state and actions: it is not "
        f"deterministic, or its code or options changed since the record was made (failmaker check-world "
        f"tests determinism)"
    )
