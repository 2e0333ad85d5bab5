"""Scripted NPCs that always send the zero action, in a highway-env world, with raw, IDM and (at
the intersection) yielding driving (`npc_drive`): how often the NPCs crash and the player fails, no training.

    python experiments/zero-action-npcs/zero_action_npcs.py highway-multilane --episodes 200
"""

import argparse

import numpy as np

from failmaker.envs import make_world
from failmaker.envs.rollout import rollout
from failmaker.players import load_player

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("world", help="highway-intersection or highway-multilane")
    ap.add_argument("--npcs", type=int, default=2)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=11, help="seed of the initial states")
    args = ap.parse_args()
    B, N = args.episodes, args.npcs
    for drive in ("raw", "idm", "yield") if "intersection" in args.world else ("raw", "idm"):
        w = make_world(args.world, N, {"npc_drive": drive})
        init = w.sample_initial_states(np.random.default_rng(args.seed), B)
        ep = rollout(w, load_player(None, args.world), init, lambda o, t: np.zeros((B, N, w.action_dim)))
        npc = " / ".join(f"{100 * v:.1f}" for v in ep.npc_failed.mean(axis=0))
        print(
            f"{args.world} npc_drive={drive}: player failure {100 * ep.player_failed.mean():.1f} %, "
            f"natural {100 * ep.natural_failed.mean():.1f} %, NPC failure {npc} % ({B} episodes, seed {args.seed}), "
            f"NPC r_hat per step {(ep.r_hat.sum(axis=1) / ep.length[:, None]).mean():.3f}, "
            f"NPC end distance to goal {ep.goal_distance.mean():.1f} m"
        )
