"""Test-episode metrics (Table 1's failure rates, naturalness, confidence intervals), shared by
evaluate and the scenario records; below both, so neither imports the other."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from failmaker.envs.rollout import Episodes, npc_moved_in


def wilson(k: int, n: int, z: float = 1.96) -> list[float]:
    """95% Wilson score interval of a proportion, in percent."""
    if n == 0:
        return [0.0, 100.0]
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [round(100 * max(0.0, mid - half), 2), round(100 * min(1.0, mid + half), 2)]


def difference_ci(p1: float, ci1: list[float], p2: float, ci2: list[float]) -> list[float]:
    """95% interval of p1 - p2 (percent) from the two Wilson intervals: Newcombe's hybrid score
    method (1998, method 10). Two intervals can overlap while this one excludes 0."""
    lo = p1 - p2 - math.sqrt((p1 - ci1[0]) ** 2 + (ci2[1] - p2) ** 2)
    hi = p1 - p2 + math.sqrt((ci1[1] - p1) ** 2 + (p2 - ci2[0]) ** 2)
    return [round(lo, 2), round(hi, 2)]


def mean_ci(x: np.ndarray, z: float = 1.96) -> list[float]:
    m, s = float(np.mean(x)), float(np.std(x, ddof=1)) if len(x) > 1 else 0.0
    h = z * s / math.sqrt(len(x))
    return [round(m - h, 4), round(m + h, 4)]


def personal_return(ep: Episodes, horizon: int) -> np.ndarray:
    """(B, N) sum of r_hat over the full horizon T. When an episode ended early, each missing
    step counts the world's idle reward at the last state (World.idle_reward_at: particle, the
    NPC staying where it was, -goal distance)."""
    played = (ep.r_hat * ep.active[:, :, None]).sum(axis=1)
    missing = horizon - ep.length
    return played + missing[:, None] * ep.idle_reward


def failure_kinds(ep: Episodes) -> dict[str, Any]:
    """How agents failed, as % of episodes: the player at its failure step (each of the world's
    hit kinds — wall; rock, offroad, late — and NPC contact; a step can count for two), each NPC
    over the played steps (touched the player / another NPC / each hit kind)."""
    B, N = ep.goal_distance.shape
    act = ep.active[:, :, None]
    failed = ep.player_failed
    rows = np.nonzero(failed)[0]
    step = ep.player_fail_step[rows]
    code0 = np.zeros(B, dtype=np.int64)
    npc0 = np.zeros(B, dtype=bool)
    code0[rows] = ep.hit[rows, step, 0]
    npc0[rows] = ep.touch[rows, step, 0, 1:].any(axis=1)
    hit_player = (ep.touch[:, :, 1:, 0] & act).any(axis=1)
    # who closed the gap: at the player's failure step (the NPC it touched, lowest index first),
    # and at each NPC's first contact with the player
    by_npc0 = np.zeros(B, dtype=bool)
    c_rows = np.nonzero(npc0)[0]
    if c_rows.size:
        who = ep.touch[c_rows, ep.player_fail_step[c_rows], 0, 1:].argmax(axis=1) + 1
        by_npc0[c_rows] = npc_moved_in(ep.px, ep.py, c_rows, ep.player_fail_step[c_rows], who)
    by_npc = np.zeros((B, N), dtype=bool)
    for i in range(N):
        r_i = np.nonzero(hit_player[:, i])[0]
        if r_i.size:
            t_i = (ep.touch[r_i, :, i + 1, 0] & ep.active[r_i]).argmax(axis=1)
            by_npc[r_i, i] = npc_moved_in(ep.px, ep.py, r_i, t_i, np.full(r_i.size, i + 1))
    others = ep.touch[:, :, 1:, 1:] & ~np.eye(N, dtype=bool)
    hit_npc = (others.any(axis=3) & act).any(axis=1)
    pct = lambda x: [round(100 * float(v), 2) for v in np.atleast_1d(x.mean(axis=0))]
    kinds = list(ep.hit_kinds)
    npc_hits = {k: pct(((ep.hit[:, :, 1:] == c + 1) & act).any(axis=1)) for c, k in enumerate(kinds)}
    return {
        "player": {
            **{k: pct(code0 == c + 1)[0] for c, k in enumerate(kinds)},
            "npc": pct(npc0)[0],
            "npc_drove_in": pct(npc0 & by_npc0)[0],
            "player_drove_in": pct(npc0 & ~by_npc0)[0],
        },
        "npc": [
            {
                "player": pct(hit_player)[i],
                "npc": pct(hit_npc)[i],
                **{k: npc_hits[k][i] for k in kinds},
                "player_npc_drove_in": pct(hit_player & by_npc)[i],
                "player_player_drove_in": pct(hit_player & ~by_npc)[i],
            }
            for i in range(N)
        ],
    }


def metrics(ep: Episodes, horizon: int) -> dict[str, Any]:
    """The JSON of `failmaker evaluate --json`."""
    n_ep = ep.player_fail_step.shape[0]
    pf = ep.player_failed
    nf = ep.npc_failed
    natural = ep.natural_failed
    ret = personal_return(ep, horizon)
    return {
        "episodes": int(n_ep),
        "player_failure_pct": round(100 * float(pf.mean()), 2),
        "npc_failure_pct": [round(100 * float(v), 2) for v in nf.mean(axis=0)],
        "natural_failure_pct": round(100 * float(natural.mean()), 2),
        "personal_return": [round(float(v), 4) for v in ret.mean(axis=0)],
        "goal_distance": [round(float(v), 4) for v in ep.goal_distance.mean(axis=0)],
        "failure_kinds": failure_kinds(ep),
        "ci95": {
            "player_failure_pct": wilson(int(pf.sum()), n_ep),
            "npc_failure_pct": [wilson(int(v), n_ep) for v in nf.sum(axis=0)],
            "natural_failure_pct": wilson(int(natural.sum()), n_ep),
            "personal_return": [mean_ci(ret[:, i]) for i in range(ret.shape[1])],
            "goal_distance": [mean_ci(ep.goal_distance[:, i]) for i in range(ret.shape[1])],
        },
    }
