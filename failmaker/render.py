"""Draw a scenario as GIF or MP4: player blue, NPCs red, contributors labelled, failure marked."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from failmaker.errors import ConfigError


def frames(record: dict, size: int = 360) -> list[np.ndarray]:
    """RGB frames (H, W, 3) of a scenario record, one per state."""
    if record["world"]["name"] == "driving":
        return driving_frames(record, size)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle, Rectangle

    cfg = record["world"]["config"]
    arena, r = cfg["arena"], cfg["radius"]
    px, py = np.array(record["states"]["px"]), np.array(record["states"]["py"])
    present = record["present"]
    classes = record["contributors"]["classes"]
    i_star = record["contributors"]["i_star"]
    fail = record["failure"]
    goals = [cfg["player_goal"], *cfg["npc_goals"]]
    out = []
    dpi = 100
    fig, ax = plt.subplots(figsize=(size / dpi, size / dpi), dpi=dpi)
    for t in range(px.shape[0]):
        ax.clear()
        ax.set_xlim(-arena * 1.05, arena * 1.05)
        ax.set_ylim(-arena * 1.05, arena * 1.05)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.add_patch(Rectangle((-arena, -arena), 2 * arena, 2 * arena, fill=False, lw=2, ec="0.3"))
        for j, g in enumerate(goals):
            if j == 0 or present[j]:
                ax.plot(*g, marker="x", ms=8, mew=2, color="tab:blue" if j == 0 else "tab:red", alpha=0.5)
        for j in range(px.shape[1]):
            if not present[j]:
                continue
            color = "tab:blue" if j == 0 else "tab:red"
            ax.plot(px[: t + 1, j], py[: t + 1, j], color=color, lw=1, alpha=0.5)
            ax.add_patch(Circle((px[t, j], py[t, j]), r, color=color))
            if j > 0:
                _label_npc(ax, j, px[t, j], py[t, j], classes, i_star)
        title = f"{record['id']}  step {t}/{px.shape[0] - 1}" + ("  (player survived)" if fail is None else "")
        if fail is not None and t >= fail["step"] + 1:
            ax.plot(px[fail["step"] + 1, 0], py[fail["step"] + 1, 0], marker="X", ms=16, color="black")
            title = f"player {_failure_text(fail['kind'])} at step {fail['step']}"
        ax.set_title(title, fontsize=8)
        out.append(_grab(fig))
    plt.close(fig)
    return out


def _label_npc(ax, j: int, x: float, y: float, classes: list[int], i_star: int | None) -> None:
    """NPC j's name, contributor class and whether it is i*, next to it."""
    k = classes[j - 1]
    label = f"NPC {j}" + (f" (class {k})" if k else "") + (" i*" if i_star == j else "")
    ax.annotate(label, (x, y), xytext=(6, 6), textcoords="offset points", fontsize=7, color="darkred")


def _grab(fig) -> np.ndarray:
    """The figure as an RGB frame (H, W, 3)."""
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy()


FAILURE_TEXT = {"wall": "hits the wall", "npc": "hits an NPC", "rock": "hits a rock", "offroad": "leaves the road",
                "late": "arrives too late"}


def _failure_text(kind: str) -> str:
    return " and ".join(FAILURE_TEXT[k] for k in kind.split("+"))


def driving_frames(record: dict, size: int = 360, view: float = 70.0) -> list[np.ndarray]:
    """Driving frames: the whole road on the left, a view following the player on the right.
    Road edges grey, rocks brown, the reference trajectory dashed green, cars as rectangles."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    from failmaker.envs import make_world
    from failmaker.envs.driving import CAR_LENGTH, CAR_WIDTH, LANE_WIDTH, _corners

    cfg = dict(record["world"]["config"])
    n = cfg.pop("npcs")
    world = make_world("driving", n, cfg)
    road, ref = world.road, world.reference
    px, py = np.array(record["states"]["px"]), np.array(record["states"]["py"])
    heading = np.array(record["states"].get("heading", np.zeros_like(px)))
    present = record["present"]
    classes = record["contributors"]["classes"]
    i_star = record["contributors"]["i_star"]
    fail = record["failure"]
    ss = np.linspace(-5, road.length + 5, 600)
    edges = [road.point(ss, np.full_like(ss, d)) for d in (-LANE_WIDTH, 0.0, LANE_WIDTH)]
    rc = [_corners(np.array([x]), np.array([y]), np.array([h]), road.cfg.rock_size, road.cfg.rock_size)
          for x, y, h in zip(road.rock_x, road.rock_y, road.rock_h)]
    dpi = 100
    fig, (ax_map, ax) = plt.subplots(1, 2, figsize=(2 * size / dpi, size / dpi), dpi=dpi,
                                     gridspec_kw={"width_ratios": [1, 1]})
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
            cx, cy = _corners(np.array([px[t, j]]), np.array([py[t, j]]), np.array([heading[t, j]]), CAR_LENGTH, CAR_WIDTH)
            ax.add_patch(Polygon(np.stack([cx[0], cy[0]], 1), color=color))
            if j > 0:
                _label_npc(ax, j, px[t, j], py[t, j], classes, i_star)
        title = f"{record['id']}  t = {t * world.cfg.dt:.1f} s" + ("  (player survived)" if fail is None else "")
        if fail is not None and t >= fail["step"] + 1:
            f = fail["step"] + 1
            for a in (ax_map, ax):
                a.plot(px[f, 0], py[f, 0], marker="X", ms=14, color="black", mec="yellow")
            title = f"player {_failure_text(fail['kind'])} at t = {f * world.cfg.dt:.1f} s"
        ax.set_title(title, fontsize=8)
        ax_map.set_title("coast road: player blue, NPCs red, reference green", fontsize=7)
        out.append(_grab(fig))
    plt.close(fig)
    return out


def write_animation(record: dict, path: Path, fps: int | None = None) -> Path:
    """GIF or MP4 of a record; fps None: 8 for the particle world, twice real time for driving."""
    import imageio.v3 as iio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ConfigError(f"render: output must end in .gif or .mp4, got {path.name}")
    if fps is None:
        fps = 4 if record["world"]["name"] == "driving" else 8
    imgs = frames(record)
    imgs += [imgs[-1]] * fps  # hold the last frame for a second
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{suffix}")
    if suffix == ".gif":
        iio.imwrite(tmp, np.stack(imgs), duration=1000 / fps, loop=0)
    else:
        try:
            iio.imwrite(tmp, np.stack(imgs), fps=fps, codec="libx264", plugin="pyav")
        except Exception:
            try:
                import imageio_ffmpeg  # noqa: F401
            except ImportError:
                raise ConfigError("MP4 needs imageio-ffmpeg: pip install imageio-ffmpeg (or write a .gif)") from None
            import imageio

            imageio.mimwrite(tmp, imgs, fps=fps, macro_block_size=8)
    tmp.replace(path)
    return path
