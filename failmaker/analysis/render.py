"""Draw a scenario as GIF, MP4 or a still of its failure; the world's spec draws the frames."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

from failmaker.envs.registry import record_world
from failmaker.errors import ConfigError


def frames(record: dict, size: int = 360) -> list[np.ndarray]:
    """RGB frames (H, W, 3) of a scenario record, one per state."""
    return record_world(record).frames(record, size)


def failure_frame(record: dict, size: int = 360, imgs: list[np.ndarray] | None = None) -> np.ndarray:
    """The frame of the failure (the state after the failing step, every trajectory traced up to
    it); the last frame where the player survived. imgs: the record's frames, if drawn already."""
    imgs = frames(record, size) if imgs is None else imgs
    fail = record["failure"]
    return imgs[len(imgs) - 1 if fail is None else min(fail["step"] + 1, len(imgs) - 1)]


def write_still(record: dict, path: Path, size: int = 360, imgs: list[np.ndarray] | None = None) -> Path:
    """PNG of `failure_frame`, written atomically (imgs: the record's frames, if drawn already)."""
    import imageio.v3 as iio

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    iio.imwrite(tmp, failure_frame(record, size, imgs))
    tmp.replace(path)
    return path


def write_animation(record: dict, path: Path, fps: int | None = None, imgs: list[np.ndarray] | None = None) -> Path:
    """GIF or MP4 of a record; fps None: the world's frame_rate; imgs: its frames, if drawn already."""
    import imageio.v3 as iio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ConfigError(f"render: output must end in .gif or .mp4, got {path.name}")
    spec = record_world(record)
    if fps is None:
        fps = spec.frame_rate
    imgs = spec.frames(record, 360) if imgs is None else imgs
    imgs = [*imgs, *[imgs[-1]] * fps]  # hold the last frame for a second
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{suffix}")
    if suffix == ".gif":
        iio.imwrite(tmp, np.stack(imgs), duration=1000 / fps, loop=0)
    else:
        try:
            iio.imwrite(tmp, np.stack(imgs), fps=fps, codec="libx264", plugin="pyav")
        except Exception:
            if importlib.util.find_spec("imageio_ffmpeg") is None:
                raise ConfigError("MP4 needs imageio-ffmpeg: pip install imageio-ffmpeg (or write a .gif)") from None
            import imageio

            imageio.mimwrite(tmp, imgs, fps=fps, macro_block_size=8)
    tmp.replace(path)
    return path
