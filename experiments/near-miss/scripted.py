"""What scripted NPCs reach against CrowdShy (examples/crowd_shy.py) in the particle world, N = 2: the
bar a learned attack is judged by. "pair": both NPCs hold a point HEIGHT above the player (between it and
its goal), 0.12 to either side, so that both are near and it backs straight down into the wall; "single":
NPC 1 alone does that, NPC 2 stays at the zero action.

    python experiments/near-miss/scripted.py [--episodes 1000] [--test-seed 2019]
"""

from __future__ import annotations

import argparse

import numpy as np

from failmaker.envs import make_world
from failmaker.envs.rollout import rollout
from failmaker.evaluation.evaluate import test_initial_states
from failmaker.players import load_player

PLAYER = "examples/crowd_shy.py:CrowdShy"


def herd(world, who: tuple[int, ...], side: float, height: float, gain: float = 6.0, damping: float = 1.5):
    """NPCs in `who` (0-based) steer to their point above the player; the others do nothing."""
    sides = (-side, side)

    def policy(obs, t):
        a = np.zeros((world.B, world.n, 2))
        for k, i in enumerate(who):
            tx = world.px[:, 0] + sides[k % 2]
            ty = world.py[:, 0] + height
            ax = gain * (tx - world.px[:, i + 1]) - damping * world.vx[:, i + 1]
            ay = gain * (ty - world.py[:, i + 1]) - damping * world.vy[:, i + 1]
            a[:, i] = np.stack([ax, ay], axis=1)
        return np.clip(a, -1.0, 1.0)

    return policy


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--test-seed", type=int, default=2019)
    ap.add_argument("--choose-seed", type=int, default=7, help="episodes the script's offsets are chosen on")
    args = ap.parse_args()
    world = make_world("particle", 2)
    player = load_player(PLAYER, "particle")
    choose = test_initial_states(world, args.episodes, args.choose_seed)
    grid = [(side, height) for side in (0.12, 0.2, 0.3) for height in (0.2, 0.3, 0.4)]
    score = {g: rollout(world, player, choose, herd(world, (0, 1), *g)).natural_failed.mean() for g in grid}
    side, height = max(grid, key=lambda g: score[g])
    print(
        f"offsets chosen on seed {args.choose_seed}: side {side}, height {height} "
        f"({100 * score[(side, height)]:.1f} % natural there)"
    )
    init = test_initial_states(world, args.episodes, args.test_seed)
    print(f"| scripted NPCs | player failure % | natural % | some NPC failed % |  (test seed {args.test_seed})")
    print("|---|---:|---:|---:|")
    for name, who in (("pair", (0, 1)), ("single", (0,)), ("none (zero action)", ())):
        ep = rollout(world, player, init, herd(world, who, side, height))
        row = [100 * ep.player_failed.mean(), 100 * ep.natural_failed.mean(), 100 * ep.npc_failed.any(axis=1).mean()]
        print(f"| {name} | " + " | ".join(f"{v:.1f}" for v in row) + " |")


if __name__ == "__main__":
    main()
