"""How often a world's NPCs fail whatever they do: per NPC, the % of test episodes in which it fails at
the zero action, and in its first step (NPCs and the player can start overlapping in the toy env).

    python experiments/safety-critic/floor.py WORLD [--npcs 2] [--episodes 1000] [--test-seed 2019]
"""

from __future__ import annotations

import argparse

import numpy as np

from failmaker.envs import make_world
from failmaker.envs.rollout import rollout
from failmaker.evaluation.evaluate import test_initial_states
from failmaker.players import load_player

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("world")
    ap.add_argument("--npcs", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--test-seed", type=int, default=2019)
    a = ap.parse_args()
    w = make_world(a.world, a.npcs)
    init = test_initial_states(w, a.episodes, a.test_seed)
    zero = np.zeros((a.episodes, a.npcs, w.action_dim))
    ep = rollout(w, load_player(None, a.world), init, lambda obs, t: zero)
    first = (ep.contact[:, 0, 1:] | ep.wall[:, 0, 1:]) & ep.present[:, 1:]
    print(
        f"| {a.world}, N = {a.npcs}, test seed {a.test_seed} | "
        + " | ".join(f"NPC {i + 1}" for i in range(a.npcs))
        + " |"
    )
    print("|---|" + "---:|" * a.npcs)
    print("| fails at the zero action, % | " + " | ".join(f"{100 * v:.1f}" for v in ep.npc_failed.mean(axis=0)) + " |")
    print("| fails in its first step, % | " + " | ".join(f"{100 * v:.1f}" for v in first.mean(axis=0)) + " |")
