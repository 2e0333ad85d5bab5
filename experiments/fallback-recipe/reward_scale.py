"""How large is a world's personal reward r_hat? Per-NPC episode return sum r_hat under the zero action
and under uniform random actions, for the worlds FailMaker knows (the scale alpha is set against)."""

from __future__ import annotations

import argparse

import numpy as np

from failmaker.envs.registry import world_spec
from failmaker.envs.rollout import rollout
from failmaker.players import load_player


def returns(world: str, npcs: int, episodes: int, seed: int) -> dict:
    spec = world_spec(world)
    w = spec.make(npcs, batch=episodes)
    player = load_player(None, spec.key)
    out = {}
    for name in ("zero", "random"):
        rng = np.random.default_rng([seed, 1])
        init = w.sample_initial_states(np.random.default_rng([seed, 0]), episodes)
        if name == "zero":
            policy = lambda obs, t: np.zeros((episodes, npcs, w.action_dim))  # noqa: E731
        else:
            policy = lambda obs, t: rng.uniform(-1, 1, (episodes, npcs, w.action_dim))  # noqa: E731
        ep = rollout(w, player, init, policy)
        ret = (ep.r_hat * ep.active[:, :, None]).sum(axis=1)  # (B, N)
        out[name] = (
            float(ret.mean()),
            float(ret.std()),
            100 * float(ep.player_failed.mean()),
            100 * float(ep.npc_failed.any(axis=1).mean()),
            float(ep.length.mean()),
        )
    return out


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--worlds", nargs="+", default=["particle", "driving", "examples/crossing.py:CrossingWorld"])
    p.add_argument("--npcs", type=int, default=1)
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    print(
        "| world | N | zero: return mean (std) | zero: player % / NPC % / length "
        "| random: return mean (std) | random: player % / NPC % |"
    )
    print("|---|---:|---:|---:|---:|---:|")
    for world in a.worlds:
        r = returns(world, a.npcs, a.episodes, a.seed)
        z, x = r["zero"], r["random"]
        print(
            f"| {world} | {a.npcs} | {z[0]:.2f} ({z[1]:.2f}) | {z[2]:.1f} / {z[3]:.1f} / {z[4]:.1f} | "
            f"{x[0]:.2f} ({x[1]:.2f}) | {x[2]:.1f} / {x[3]:.1f} |"
        )
