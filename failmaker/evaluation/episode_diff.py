"""Where two rollouts differ: the episode arrays a contract check compares (check.py), their
order of report, and the first difference within the steps both played."""

from __future__ import annotations

import numpy as np

# Episodes arrays compared, most telling first (a tie on the step reports the first listed)
STATE_ARRAYS = ("px", "py", "heading", "obs0", "obs")  # (B, T + 1, ...): index i is the state after step i - 1
STEP_ARRAYS = ("touch", "hit", "r_hat", "act0", "active")  # (B, T, ...)
EPISODE_ARRAYS = ("player_fail_step",)  # (B,)
ALL = STATE_ARRAYS + STEP_ARRAYS + EPISODE_ARRAYS
# the axis (after batch and time) that names an agent or an NPC, for the report
WHO = {"px": "agent", "py": "agent", "heading": "agent", "hit": "agent", "touch": "agent", "obs": "NPC", "r_hat": "NPC"}


def copy_init(init: dict) -> dict:
    return {k: np.array(v, copy=True) for k, v in init.items()}


def lengths(ep) -> str:
    L = ep.length
    return f"{L.min()}-{L.max()}" if L.min() != L.max() else f"{L.min()}"


def arrays(ep, names: tuple[str, ...] = ALL) -> dict[str, np.ndarray | None]:
    return {n: getattr(ep, n) for n in names}


def equal(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Elementwise equality, NaN equal to NaN."""
    eq = x == y
    if np.issubdtype(x.dtype, np.inexact) and np.issubdtype(y.dtype, np.inexact):
        eq |= np.isnan(x) & np.isnan(y)
    return eq


def first_diff(a: dict, b: dict, absent: np.ndarray | None = None) -> str | None:
    """Where the episode arrays `a` and `b` first differ within the played steps (`active`; what
    lies past an episode's length is padding, and a batch goes on stepping a copy whose episode
    ended while others play): the earliest step, then the lowest episode, then the first array
    in ALL's order; None when identical."""
    best = None  # (state index, episode, order, message)
    played = np.minimum(a["active"].sum(axis=1), b["active"].sum(axis=1))  # (B,) steps both played
    for order, name in enumerate(n for n in ALL if n in a):
        x, y = a[name], b[name]
        if x is None and y is None:
            continue
        if x is None or y is None or x.shape != y.shape:
            return (
                f"{name} has shape {None if x is None else x.shape} in one run and "
                f"{None if y is None else y.shape} in the other"
            )
        neq = ~equal(x, y)
        if name in STATE_ARRAYS or (name in STEP_ARRAYS and name != "active"):
            last = played + 1 if name in STATE_ARRAYS else played  # states 0..L, steps 0..L-1
            inside = np.arange(x.shape[1])[None, :] < last[:, None]
            neq &= inside.reshape(inside.shape + (1,) * (x.ndim - 2))
        if not neq.any():
            continue
        idx = np.argwhere(neq)
        if name in EPISODE_ARRAYS:
            e = int(idx[0][0])
            cand = (np.inf, e, order, f"{name} differs in episode {e} ({x[e]} vs {y[e]})")
        else:
            key = idx[:, 1] if name in STATE_ARRAYS else idx[:, 1] + 1
            first = np.lexsort((idx[:, 0], key))[0]
            e, t = int(idx[first, 0]), int(idx[first, 1])
            who = ""
            if name in WHO and idx.shape[1] > 2:
                who = f" ({WHO[name]} {int(idx[first, 2]) + (1 if WHO[name] == 'NPC' else 0)})"
            where = ("initial state" if t == 0 else f"step {t - 1}") if name in STATE_ARRAYS else f"step {t}"
            extra = f" (NPC {int(absent[e])} absent)" if absent is not None else ""
            cand = (int(key[first]), e, order, f"{where}: {name}{who} differs in episode {e}{extra}")
        if best is None or cand[:3] < best[:3]:
            best = cand
    return None if best is None else best[3]
