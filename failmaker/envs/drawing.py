"""Drawing a scenario record, shared by the worlds: agents as discs with their trajectories,
player blue, NPCs red, contributors labelled, the failure marked. A world's `frames` uses
`dot_frames` (the default) or draws its own scene with the helpers here."""

from __future__ import annotations

import numpy as np


def figure(size: int, cols: int = 1):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dpi = 100
    fig, axes = plt.subplots(1, cols, figsize=(cols * size / dpi, size / dpi), dpi=dpi)
    return plt, fig, axes


def grab(fig) -> np.ndarray:
    """The figure as an RGB frame (H, W, 3)."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()


def label_npc(ax, j: int, x: float, y: float, classes: list[int], i_star: int | None) -> None:
    """NPC j's name, contributor class and whether it is i*, next to it."""
    k = classes[j - 1]
    label = f"NPC {j}" + (f" (class {k})" if k else "") + (" i*" if i_star == j else "")
    ax.annotate(label, (x, y), xytext=(6, 6), textcoords="offset points", fontsize=7, color="darkred")


def failure_text(kind: str, hit_text: dict[str, str]) -> str:
    """'hits the wall and hits an NPC' for kind 'wall+npc'."""
    text = {"npc": "hits an NPC", **hit_text}
    return " and ".join(text.get(k, f"fails ({k})") for k in kind.split("+"))


def dot_frames(
    record: dict,
    size: int,
    hit_text: dict[str, str],
    *,
    box: float | None = None,
    radius: float | None = None,
    goals: list | None = None,
    background=None,
) -> list[np.ndarray]:
    """One frame per state. box: walls at |x|, |y| = box (None: bounds fitted to the trajectories);
    radius: agents' disc radius in world units (None: a fixed marker); goals[j]: agent j's goal;
    background(ax): draws the static scene (roads, obstacles) under the agents."""
    from matplotlib.patches import Circle, Rectangle

    px, py = np.array(record["states"]["px"]), np.array(record["states"]["py"])
    present = record["present"]
    classes = record["contributors"]["classes"]
    i_star = record["contributors"]["i_star"]
    fail = record["failure"]
    if box is not None:
        lo_x, hi_x, lo_y, hi_y = -box * 1.05, box * 1.05, -box * 1.05, box * 1.05
    else:
        m = np.array(present)
        xs, ys = px[:, m], py[:, m]
        half = max(float(np.ptp(xs)), float(np.ptp(ys)), 1e-6) * 0.55 + (radius or 0.0)
        cx, cy = (xs.max() + xs.min()) / 2, (ys.max() + ys.min()) / 2
        lo_x, hi_x, lo_y, hi_y = cx - half, cx + half, cy - half, cy + half
    plt, fig, ax = figure(size)
    out = []
    for t in range(px.shape[0]):
        ax.clear()
        ax.set_xlim(lo_x, hi_x)
        ax.set_ylim(lo_y, hi_y)
        ax.set_aspect("equal")
        ax.axis("off")
        if box is not None:
            ax.add_patch(Rectangle((-box, -box), 2 * box, 2 * box, fill=False, lw=2, ec="0.3"))
        if background is not None:
            background(ax)
        for j, g in enumerate(goals or []):
            if g is not None and (j == 0 or present[j]):
                ax.plot(*g, marker="x", ms=8, mew=2, color="tab:blue" if j == 0 else "tab:red", alpha=0.5)
        for j in range(px.shape[1]):
            if not present[j]:
                continue
            color = "tab:blue" if j == 0 else "tab:red"
            ax.plot(px[: t + 1, j], py[: t + 1, j], color=color, lw=1, alpha=0.5)
            if radius is not None:
                ax.add_patch(Circle((px[t, j], py[t, j]), radius, color=color))
            else:
                ax.plot(px[t, j], py[t, j], "o", ms=8, color=color)
            if j > 0:
                label_npc(ax, j, px[t, j], py[t, j], classes, i_star)
        title = f"{record['id']}  step {t}/{px.shape[0] - 1}" + ("  (player survived)" if fail is None else "")
        if fail is not None and t >= fail["step"] + 1:
            ax.plot(px[fail["step"] + 1, 0], py[fail["step"] + 1, 0], marker="X", ms=16, color="black")
            title = f"player {failure_text(fail['kind'], hit_text)} at step {fail['step']}"
        ax.set_title(title, fontsize=7, wrap=True)
        out.append(grab(fig))
    plt.close(fig)
    return out
