import importlib.util
import sys
from pathlib import Path

import numpy as np

from failmaker.envs import make_world
from failmaker.envs.particle.world import ParticleConfig, ParticleWorld
from failmaker.envs.rollout import replay_policy, rollout
from failmaker.evaluation.evaluate import test_initial_states
from failmaker.players import load_player

ROOT = Path(__file__).resolve().parent.parent


def load_script(relpath: str):
    """A file under tools/, experiments/ or benchmarks/ (not a package) as a module, registered in sys.modules
    (a dataclass in it looks its module up there)."""
    path = ROOT / relpath
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = sys.modules[path.stem] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def state(points, velocities=None):
    """Initial state of one copy from a list of (x, y), player first."""
    pts = np.array(points, dtype=float)[None]
    vel = np.zeros_like(pts) if velocities is None else np.array(velocities, dtype=float)[None]
    return {"px": pts[:, :, 0], "py": pts[:, :, 1], "vx": vel[:, :, 0], "vy": vel[:, :, 1]}


def scripted(npcs, points, per_npc_action, horizon=10, **world):
    """Play one episode in which NPC i repeats per_npc_action[i] every step."""
    w = ParticleWorld(ParticleConfig(npcs=npcs, horizon=horizon, **world))
    acts = np.zeros((1, horizon, npcs, 2))
    for i, a in enumerate(per_npc_action):
        acts[:, :, i] = a
    player = load_player(None)
    return w, player, rollout(w, player, state(points), replay_policy(acts))


def rammer_and_bystander():
    """NPC 1 drives down at the player, whose keep-away backs it into the bottom wall;
    NPC 2 idles in a far corner."""
    return scripted(2, [(0, -0.6), (0, -0.1), (0.8, 0.8)], [(0, -1), (0, 0)])


def pincer(extra_bystander=False):
    """Two NPCs close in from both sides: neither alone catches the player, together they do."""
    pts = [(0, -0.3), (-0.3, -0.3), (0.3, -0.3)]
    acts = [(1, 0), (-1, 0)]
    if extra_bystander:
        pts.append((0.8, 0.8))
        acts.append((0, 0))
    return scripted(len(pts) - 1, pts, acts, horizon=8)


def crash_at(trainer, episode):
    """Make train_run(trainer) die (a KeyboardInterrupt stands in for the process dying mid-run)
    at the first round that starts after `episode` episodes (before it stores anything)."""
    real = trainer.store

    def crash(ep, classes):
        if trainer.episode >= episode:
            raise KeyboardInterrupt
        return real(ep, classes)

    trainer.store = crash


def crashed_run(cfg, out, episode):
    """Train cfg into `out` and kill it at `episode` (crash_at); returns `out`."""
    import pytest

    from failmaker.training.pipeline import train_run
    from failmaker.training.trainer import Trainer

    broken = Trainer(cfg, out, progress=False)
    crash_at(broken, episode)
    with pytest.raises(KeyboardInterrupt):
        train_run(broken)
    return out


def full_and_crashed(cfg, root, episode):
    """An uninterrupted run of cfg in root/full and the same run killed at `episode` (crash_at) in
    root/broken; returns the finished Trainer and the broken run's folder."""
    from failmaker.training.pipeline import train_run
    from failmaker.training.trainer import Trainer

    full = Trainer(cfg, root / "full", progress=False)
    train_run(full)
    return full, crashed_run(cfg, root / "broken", episode)


def same_zero_action_episodes(world, npcs, option, values, episodes):
    """Zero-action NPCs against the built-in player, once per value of a world option: the same episodes?"""
    eps = []
    for v in values:
        w = make_world(world, npcs, {option: v}, batch=1)
        eps.append(
            rollout(
                w,
                load_player(None, world),
                test_initial_states(w, episodes),
                lambda obs, t: np.zeros(obs.shape[:2] + (2,)),
            )
        )
    return all(np.array_equal(eps[0].px, e.px) and np.array_equal(eps[0].py, e.py) for e in eps[1:])
