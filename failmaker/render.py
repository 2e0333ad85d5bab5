"""Draw a scenario as GIF or MP4: player blue, NPCs red, contributors labelled, failure marked."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from failmaker.errors import ConfigError


def frames(record: dict, size: int = 360) -> list[np.ndarray]:
    """RGB frames (H, W, 3) of a scenario record, one per state."""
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
                k = classes[j - 1]
                label = f"NPC {j}" + (f" (class {k})" if k else "") + (" i*" if i_star == j else "")
                ax.annotate(label, (px[t, j], py[t, j]), xytext=(6, 6), textcoords="offset points", fontsize=7,
                            color="darkred")
        title = f"{record['id']}  step {t}/{px.shape[0] - 1}" + ("  (player survived)" if fail is None else "")
        if fail is not None and t >= fail["step"] + 1:
            ax.plot(px[fail["step"] + 1, 0], py[fail["step"] + 1, 0], marker="X", ms=16, color="black")
            what = {"wall": "hits the wall", "npc": "hits an NPC", "wall+npc": "hits a wall and an NPC"}[fail["kind"]]
            title = f"player {what} at step {fail['step']}"
        ax.set_title(title, fontsize=8)
        fig.canvas.draw()
        out.append(np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy())
    plt.close(fig)
    return out


def write_animation(record: dict, path: Path, fps: int = 8) -> Path:
    import imageio.v3 as iio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ConfigError(f"render: output must end in .gif or .mp4, got {path.name}")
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
