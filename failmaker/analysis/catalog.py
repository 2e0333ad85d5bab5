"""Failure modes (clustering of scenario records) and regression runs against a new player."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from failmaker.envs.registry import record_world
from failmaker.envs.rollout import npc_moved_in, rollout
from failmaker.evaluation.evaluate import Run
from failmaker.evaluation.scenarios import load_scenario, player_failure, replay, scenario_files
from failmaker.io import write_json, write_text

# Two failures belong to one mode when they have the same failure kind and the same
# contributor set, and happened near each other in space and time: distance between
# the player's failure positions (arena units) plus the step difference as a fraction of
# T, scaled, below MERGE_RADIUS.
MERGE_RADIUS = 0.35
TIME_WEIGHT = 1.0  # a difference of the whole horizon counts as 1.0 arena unit


def length_unit(r: dict) -> float:
    """World length per catalog distance unit of the record's world (its WorldSpec; driving: 20 m)."""
    return record_world(r).length_unit


def signature(r: dict) -> tuple:
    contributors = tuple((i + 1, k) for i, k in enumerate(r["contributors"]["classes"]) if k > 0)
    return r["failure"]["kind"], contributors


def npc_drove_in(r: dict) -> bool | None:
    """For a failure by contact with an NPC: did the NPC close the gap (True) or the player (False)?"""
    f = r["failure"]
    if not f.get("touched"):
        return None
    px = np.asarray(r["states"]["px"], dtype=float)[None]
    py = np.asarray(r["states"]["py"], dtype=float)[None]
    one = lambda v: np.array([v])
    return bool(npc_moved_in(px, py, one(0), one(f["step"]), one(f["touched"][0]))[0])


def where_when(r: dict) -> np.ndarray:
    t = r["failure"]["step"]
    unit = length_unit(r)
    x, y = r["states"]["px"][t + 1][0] / unit, r["states"]["py"][t + 1][0] / unit
    return np.array([x, y, TIME_WEIGHT * t / r["horizon"]])


@dataclass
class Mode:
    kind: str
    contributors: tuple
    members: list[dict] = field(default_factory=list)
    points: list[np.ndarray] = field(default_factory=list)

    @property
    def centre(self) -> np.ndarray:
        return np.mean(self.points, axis=0)

    def example(self) -> dict:
        """The member closest to the mode's centre."""
        c = self.centre
        return self.members[int(np.argmin([np.linalg.norm(p - c) for p in self.points]))]

    def summary(self, index: int) -> dict[str, Any]:
        nat = [m["naturalness"] for m in self.members]
        c = self.centre
        return {
            "mode": index,
            "count": len(self.members),
            "kind": self.kind,
            "contributors": [{"npc": i, "class": k} for i, k in self.contributors],
            "example": self.example()["id"],
            "members": [m["id"] for m in self.members],
            "where": [
                round(float(c[0]) * length_unit(self.members[0]), 3),
                round(float(c[1]) * length_unit(self.members[0]), 3),
            ],
            "when_step": round(float(c[2] / TIME_WEIGHT * self.members[0]["horizon"]), 1),
            "npc_failure_pct": round(100 * float(np.mean([any(n["npc_failed"]) for n in nat])), 1),
            "mean_personal_return": round(float(np.mean([np.mean(n["personal_return"]) for n in nat])), 3),
            "mean_min_distance": round(float(np.mean([n["min_player_npc_distance"] for n in nat])), 3),
            "npc_drove_in_pct": _pct_true([npc_drove_in(m) for m in self.members]),
        }


def _pct_true(flags: list[bool | None]) -> float | None:
    """% of True among the members where the question applies (None: no contact failures)."""
    known = [f for f in flags if f is not None]
    return round(100 * float(np.mean(known)), 1) if known else None


def cluster(records: list[dict], radius: float = MERGE_RADIUS) -> list[Mode]:
    """Leader clustering inside each (failure kind, contributor set) group; largest modes first."""
    modes: list[Mode] = []
    for r in sorted(records, key=lambda r: r["id"]):
        kind, contributors = signature(r)
        p = where_when(r)
        best, best_d = None, radius
        for m in modes:
            if (m.kind, m.contributors) == (kind, contributors):
                d = float(np.linalg.norm(m.centre - p))
                if d < best_d:
                    best, best_d = m, d
        if best is None:
            best = Mode(kind, contributors)
            modes.append(best)
        best.members.append(r)
        best.points.append(p)
    return sorted(modes, key=lambda m: (-len(m.members), m.members[0]["id"]))


def load_records(target: Path) -> list[dict]:
    return [load_scenario(f) for f in scenario_files(target)]


def catalog(target: Path, write: bool = True) -> list[dict]:
    records = load_records(target)
    summaries = [m.summary(i + 1) for i, m in enumerate(cluster(records))]
    if write and Path(target).is_dir():
        write_json(Path(target) / "catalog.json", {"radius": MERGE_RADIUS, "modes": summaries})
    return summaries


def format_catalog(summaries: list[dict]) -> str:
    """One line per mode. NPC in%: of a mode's failures by contact with an NPC, the % in which
    the NPC closed the gap (the rest: the player backed or drove into it)."""
    head = (
        f"{'mode':>4} {'count':>5}  {'failure':<9} {'contributors':<22} {'where':<15} {'step':>5} "
        f"{'NPC fail%':>9} {'pers.ret':>9} {'min dist':>8} {'NPC in%':>7}  example"
    )
    lines = [head, "-" * len(head)]
    for s in summaries:
        contrib = ", ".join(f"NPC{c['npc']}(k{c['class']})" for c in s["contributors"]) or "none"
        lines.append(
            f"{s['mode']:>4} {s['count']:>5}  {s['kind']:<9} {contrib:<22} "
            f"({s['where'][0]:+.2f},{s['where'][1]:+.2f})  {s['when_step']:>5.1f} "
            f"{s['npc_failure_pct']:>9.1f} {s['mean_personal_return']:>9.2f} {s['mean_min_distance']:>8.3f} "
            f"{'–' if s.get('npc_drove_in_pct') is None else format(s['npc_drove_in_pct'], '.0f'):>7}  "
            f"{s['example']}"
        )
    return "\n".join(lines)


# ---------------------------------------------------------------- regression
@dataclass
class Verdict:
    id: str
    outcome: str  # "same failure", "other failure", "passes"
    detail: str

    @property
    def still_fails(self) -> bool:
        return self.outcome != "passes"


def regress(target: Path, player: str, closed_loop_run: Path | None = None) -> list[Verdict]:
    """Replay every scenario against `player`: NPCs replay their recorded actions, or, with
    `closed_loop_run`, act with that run's trained policies from the same initial states."""
    records = load_records(target)
    if closed_loop_run is not None:
        return _regress_closed_loop(records, player, Path(closed_loop_run))
    return [_verdict(r, res.player_failed, res.step, res.kind) for r, res in ((r, replay(r, player)) for r in records)]


def _verdict(r: dict, failed: bool, step: int | None, kind: str | None) -> Verdict:
    want = r["failure"]
    if not failed:
        return Verdict(r["id"], "passes", f"was: {want['kind']} at step {want['step']}")
    same = step == want["step"] and kind == want["kind"]
    return Verdict(
        r["id"],
        "same failure" if same else "other failure",
        f"{kind} at step {step} (was: {want['kind']} at step {want['step']})",
    )


def _regress_closed_loop(records: list[dict], player: str, run_dir: Path) -> list[Verdict]:
    run = Run.load(run_dir, player=player)
    if not records:
        return []
    init = {k: np.array([r["initial_state"][k] for r in records], dtype=float) for k in records[0]["initial_state"]}
    ep = rollout(run.world, run.player, init, lambda obs, t: run.agent.act(obs))
    return [
        _verdict(r, bool(ep.player_failed[j]), *(player_failure(ep, j) or (None, None))) for j, r in enumerate(records)
    ]


def junit_xml(verdicts: list[Verdict], player: str) -> str:
    suite = ET.Element(
        "testsuite",
        name="failmaker-regress",
        tests=str(len(verdicts)),
        failures=str(sum(v.still_fails for v in verdicts)),
        errors="0",
        skipped="0",
    )
    ET.SubElement(ET.SubElement(suite, "properties"), "property", name="player", value=player)
    for v in verdicts:
        case = ET.SubElement(suite, "testcase", classname="failmaker.evaluation.scenarios", name=v.id, time="0")
        if v.still_fails:
            ET.SubElement(case, "failure", message=f"player still fails: {v.outcome}", type=v.outcome).text = v.detail
    return ET.tostring(ET.ElementTree(suite).getroot(), encoding="unicode", xml_declaration=True) + "\n"


def write_junit(path: Path, verdicts: list[Verdict], player: str) -> None:
    write_text(path, junit_xml(verdicts, player))
