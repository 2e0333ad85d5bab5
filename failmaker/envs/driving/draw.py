"""Drawing the driving world: the whole road beside a view that follows the player."""

from __future__ import annotations

import numpy as np

from failmaker.envs.drawing import failure_text, figure, grab, label_npc


def driving_frames(record: dict, world, geometry: dict, size: int = 360, view: float = 70.0) -> list[np.ndarray]:
    """Driving frames of a record made in `world` (rebuilt from it by DrivingWorld.frames): the
    whole road on the left, a view following the player on the right. Road edges grey, rocks
    brown, the reference trajectory dashed green, cars as rectangles. `geometry`: the driving
    module's car_length, car_width, lane_width, corners and hit_text (passed in, so this module
    does not import the world's)."""
    from matplotlib.patches import Polygon

    CAR_LENGTH, CAR_WIDTH, LANE_WIDTH = geometry["car_length"], geometry["car_width"], geometry["lane_width"]
    _corners, HIT_TEXT = geometry["corners"], geometry["hit_text"]
    road, ref = world.road, world.reference
    px, py = np.array(record["states"]["px"]), np.array(record["states"]["py"])
    heading = np.array(record["states"].get("heading", np.zeros_like(px)))
    present = record["present"]
    classes = record["contributors"]["classes"]
    i_star = record["contributors"]["i_star"]
    fail = record["failure"]
    ss = np.linspace(-5, road.length + 5, 600)
    edges = [road.point(ss, np.full_like(ss, d)) for d in (-LANE_WIDTH, 0.0, LANE_WIDTH)]
    rc = [
        _corners(np.array([x]), np.array([y]), np.array([h]), road.cfg.rock_size, road.cfg.rock_size)
        for x, y, h in zip(road.rock_x, road.rock_y, road.rock_h)
    ]
    plt, fig, (ax_map, ax) = figure(size, cols=2)
    out = []
    goal = road.point(np.array([world.s_goal]), np.array([0.0]))

    def draw_road(a, lw):
        for k, (x, y, _) in enumerate(edges):
            a.plot(x, y, color="0.55", lw=lw, ls="--" if k == 1 else "-")
        for cx, cy in rc:
            a.add_patch(Polygon(np.stack([cx[0], cy[0]], 1), color="saddlebrown"))
        a.plot(ref.x, ref.y, color="tab:green", lw=lw, ls=":", alpha=0.9)
        a.plot(goal[0], goal[1], marker="*", ms=10, color="gold", mec="k")

    for t in range(px.shape[0]):
        for a in (ax_map, ax):
            a.clear()
            a.set_aspect("equal")
            a.axis("off")
        draw_road(ax_map, 0.8)
        draw_road(ax, 1.5)
        ax.set_xlim(px[t, 0] - view / 2, px[t, 0] + view / 2)
        ax.set_ylim(py[t, 0] - view / 2, py[t, 0] + view / 2)
        for j in range(px.shape[1]):
            if not present[j]:
                continue
            color = "tab:blue" if j == 0 else "tab:red"
            ax_map.plot(px[t, j], py[t, j], "o", ms=4, color=color)
            ax.plot(px[: t + 1, j], py[: t + 1, j], color=color, lw=1, alpha=0.5)
            cx, cy = _corners(
                np.array([px[t, j]]), np.array([py[t, j]]), np.array([heading[t, j]]), CAR_LENGTH, CAR_WIDTH
            )
            ax.add_patch(Polygon(np.stack([cx[0], cy[0]], 1), color=color))
            if j > 0:
                label_npc(ax, j, px[t, j], py[t, j], classes, i_star)
        title = f"{record['id']}  t = {t * world.cfg.dt:.1f} s" + ("  (player survived)" if fail is None else "")
        if fail is not None and t >= fail["step"] + 1:
            f = fail["step"] + 1
            for a in (ax_map, ax):
                a.plot(px[f, 0], py[f, 0], marker="X", ms=14, color="black", mec="yellow")
            title = f"player {failure_text(fail['kind'], HIT_TEXT)} at t = {f * world.cfg.dt:.1f} s"
        ax.set_title(title, fontsize=8)
        ax_map.set_title("coast road: player blue, NPCs red, reference green", fontsize=7)
        out.append(grab(fig))
    plt.close(fig)
    return out
