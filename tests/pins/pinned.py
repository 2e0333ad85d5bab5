"""The pinned runs (issue 52): short runs of every kind the product trains, whose evaluation
numbers and checkpoint tensors were recorded by main before the package was re-laid out
(tools/make_pins.py wrote tests/pins/pins.json). tests/test_pins.py trains them again and
asserts the same numbers and the same tensors, bit for bit. Re-made on 2026-12-25 at 1087274, where
issue 53's fallback recipe changed the defaults of worlds without train_defaults (crossing-n2, pz-toy-n2
changed; the particle and driving pins came out identical but for the retired noise_gen)."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[2]
PINS_FILE = Path(__file__).with_name("pins.json")

SMALL = [
    "--hidden",
    "32,32",
    "--batch-size",
    "64",
    "--warmup",
    "64",
    "--parallel-episodes",
    "16",
    "--select-episodes",
    "12",
    "--confirm-episodes",
    "12",
    "--quiet",
    "--threads",
    "1",
    "--workers",
    "1",
]
# name -> (train arguments, evaluation episodes)
PINS: dict[str, tuple[list[str], int]] = {
    "particle-n1": (
        ["--world", "particle", "--npcs", "1", "--episodes", "96", "--select-every", "32", "--restarts", "2", *SMALL],
        40,
    ),
    "particle-n3": (["--world", "particle", "--npcs", "3", "--episodes", "64", "--select-every", "32", *SMALL], 40),
    "driving-n1": (
        ["--world", "driving", "--npcs", "1", "--episodes", "48", "--select-every", "16", "--restarts", "2", *SMALL],
        16,
    ),
    "driving-n2": (
        [
            "--world",
            "driving",
            "--npcs",
            "2",
            "--episodes",
            "48",
            "--select-every",
            "16",
            "--warm-start",
            "n1",
            "--warm-restarts",
            "2",
            "--actor-delay",
            "8",
            *SMALL,
        ],
        16,
    ),
    "crossing-n2": (
        [
            "--world",
            "examples/crossing.py:CrossingWorld",
            "--npcs",
            "2",
            "--episodes",
            "64",
            "--select-every",
            "32",
            *SMALL,
        ],
        40,
    ),
    "pz-toy-n2": (
        [
            "--world",
            "pettingzoo:tests/pz_toy.py:ToyEnv",
            "--npcs",
            "2",
            "--episodes",
            "64",
            "--select-every",
            "32",
            *SMALL,
        ],
        40,
    ),
}


def _cli(*args: str) -> str:
    env = {**os.environ, "PYTHONHASHSEED": "0", "OMP_NUM_THREADS": "1"}
    res = subprocess.run(
        [sys.executable, "-m", "failmaker.cli", *args], cwd=ROOT, env=env, capture_output=True, text=True
    )
    if res.returncode != 0:
        raise RuntimeError(f"failmaker {' '.join(args)} exited {res.returncode}:\n{res.stdout}\n{res.stderr}")
    return res.stdout


def tensor_digests(obj, prefix: str = "") -> dict[str, str]:
    """sha256 of every tensor in a (nested) checkpoint, by its key path."""
    out: dict[str, str] = {}
    if isinstance(obj, torch.Tensor):
        t = obj.detach().cpu().contiguous()
        out[prefix] = hashlib.sha256(
            str(t.dtype).encode() + str(tuple(t.shape)).encode() + t.reshape(-1).view(torch.uint8).numpy().tobytes()
        ).hexdigest()[:16]
    elif isinstance(obj, dict):
        for k in sorted(obj, key=str):
            out.update(tensor_digests(obj[k], f"{prefix}/{k}"))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            out.update(tensor_digests(v, f"{prefix}/{i}"))
    return out


def run_pin(name: str, runs: Path) -> dict:
    """Train pin `name` into runs/<name> and evaluate it: its numbers and its tensors' digests."""
    args, episodes = PINS[name]
    runs = runs / name  # its own folder: a warm start's sources are trained beside the run
    runs.mkdir(parents=True)
    out = runs / name
    _cli("train", *args, "--out", str(out))
    metrics = json.loads(_cli("evaluate", str(out), "--episodes", str(episodes), "--json", "--no-scenarios"))
    metrics.pop("run", None)
    folders = sorted(p for p in runs.iterdir() if p.is_dir())  # the run, its restarts, its warm sources
    tensors = {}
    for f in folders:
        for ck in ("final.pt", "latest.pt"):
            path = f / "checkpoints" / ck
            if path.is_file():
                tensors[f"{f.name}/{ck}"] = tensor_digests(torch.load(path, weights_only=True, map_location="cpu"))
    return {"evaluate": metrics, "tensors": tensors}
