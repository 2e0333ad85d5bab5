"""Contributor identification (CI) and adversarial reward allocation (AdvRA), paper §4.2."""

from __future__ import annotations

from itertools import combinations
from typing import Callable

import numpy as np

from failmaker.envs.rollout import Episodes, rollout


def identify_contributors(
    world,
    player,
    episodes: Episodes,
    K: int,
    mode: str = "replay",
    actor: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    noise: np.ndarray | None = None,
) -> np.ndarray:
    """Classes (F, N) of the F failed `episodes`: k >= 1 for a class-k contributor, 0 otherwise.

    Level k re-runs every failed episode from its initial state with the player and each
    k-subset of the NPCs not yet classified (one batched rollout per level); the members
    of a subset under which the player still fails are class k. mode="replay" replays
    the NPCs' recorded actions; "closed-loop" lets them act with `actor(obs, rows)` (rows: which
    of the F episodes each observation's re-run copies) plus the episode's recorded exploration
    `noise`. Episodes with no contributor up to K get every NPC as class K (docs/method.md).
    """
    F, N = episodes.player_fail_step.shape[0], episodes.act.shape[2]
    classes = np.zeros((F, N), dtype=np.int64)
    if F == 0:
        return classes
    if mode not in ("replay", "closed-loop"):
        raise ValueError(f"CI mode must be 'replay' or 'closed-loop', got {mode!r}")
    lengths = episodes.length
    for k in range(1, K + 1):
        rows, subsets = [], []
        for f in range(F):
            free = [i for i in range(N) if classes[f, i] == 0 and episodes.present[f, i + 1]]
            for sub in combinations(free, k):
                rows.append(f)
                subsets.append(sub)
        if not rows:
            break
        rows_a = np.array(rows)
        present = np.zeros((len(rows), N + 1), dtype=bool)
        present[:, 0] = True
        for j, sub in enumerate(subsets):
            present[j, [i + 1 for i in sub]] = True
        if mode == "replay":
            recorded = episodes.act[rows_a]
            policy = lambda obs, t: recorded[:, t]
        else:
            eps = noise[rows_a]
            policy = lambda obs, t: actor(obs, rows_a) + eps[:, t]
        init = {key: v[rows_a] for key, v in episodes.init.items()}
        rerun = rollout(world, player, init, policy, present=present, horizon=lengths[rows_a])
        for j in np.nonzero(rerun.player_failed)[0]:
            for i in subsets[j]:
                if classes[rows[j], i] == 0:
                    classes[rows[j], i] = k
    nobody = ~(classes > 0).any(axis=1)
    classes[nobody] = np.where(episodes.present[nobody, 1:], K, 0)
    return classes


def contribution(dist: np.ndarray, beta: float) -> np.ndarray:
    """g_i^t = exp(-beta * ||s_0^t - s_i^t||)  (eq. 4)."""
    return np.exp(-beta * dist)


def class_weight(k: np.ndarray, base: float = 0.9) -> np.ndarray:
    """w(k) = base^(k-1), monotone non-increasing in k (paper: base 0.9)."""
    return np.where(k > 0, base ** (np.maximum(k, 1) - 1.0), 0.0)


def allocate_adversarial_reward(
    classes: np.ndarray, dist: np.ndarray, active: np.ndarray, beta: float = 2.0, w_base: float = 0.9
) -> np.ndarray:
    """Adversarial reward r_bar (F, T, N) of F failed episodes (eq. 3).

    i* = argmax over C_kmin of max_t g; r_bar_{i*}^t = g_{i*}^t / sum_t g_{i*}^t (sums to 1);
    contributor i of class k: r_bar_i^t = w(k) g_i^t / sum_t g_{i*}^t; others 0.
    """
    g = contribution(dist, beta) * active[:, :, None]
    F, T, N = g.shape
    out = np.zeros((F, T, N))
    stars = biggest_contributor(classes, g)
    for f in range(F):
        c, i_star = classes[f], stars[f]
        if i_star < 0:
            continue
        total = g[f, :, i_star].sum()
        w = class_weight(c, w_base)
        w[i_star] = 1.0  # i* gets the whole unit of reward
        out[f] = w[None, :] * g[f] / total
    return out


def biggest_contributor(classes: np.ndarray, g: np.ndarray) -> np.ndarray:
    """i* = argmax over C_kmin of max_t g_i^t, per episode; -1 where nobody contributed. g: (F, T, N)."""
    stars = np.full(classes.shape[0], -1)
    for f, c in enumerate(classes):
        if (c > 0).any():
            cand = np.nonzero(c == c[c > 0].min())[0]
            stars[f] = cand[np.argmax(g[f, :, cand].max(axis=1))]
    return stars


def terminal_adversarial_reward(classes: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Without AdvRA: r_bar = 1 at the last played step for every contributor."""
    F, T = active.shape
    out = np.zeros((F, T, classes.shape[1]))
    last = active.sum(axis=1) - 1
    out[np.arange(F), last] = (classes > 0).astype(float)
    return out
