"""Why the N >= 2 particle world is larger: player failure % when NPCs simply drive to their
goals (a scripted stand-in for Good Agents), in the N = 1 world with 3 NPCs and in the
N >= 2 world. 2000 episodes, seed 0.

    python benchmarks/scripted_good_agents.py
    python benchmarks/scripted_good_agents.py --quick   # 50 episodes (the test suite runs it)
"""

import argparse

import numpy as np

from failmaker.envs.particle.world import ParticleConfig, ParticleWorld
from failmaker.envs.rollout import rollout
from failmaker.players import load_player


def player_failure_pct(cfg: ParticleConfig, episodes: int = 2000) -> float:
    world = ParticleWorld(cfg)
    init = world.sample_initial_states(np.random.default_rng(0), episodes)

    def to_goal(obs, t):
        a = 4 * obs[:, :, 4:6] - obs[:, :, 2:4]
        n = np.linalg.norm(a, axis=2, keepdims=True)
        return np.where(n > 1, a / n, a)

    return 100 * float(rollout(world, load_player(None), init, to_goal).player_failed.mean())


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    m = 50 if ap.parse_args().quick else 2000
    print(
        f"N=1 world with 3 goal-seeking NPCs: player failure {player_failure_pct(ParticleConfig(npcs=3), m):.1f}% "
        f"({m} episodes)"
    )
    print(
        "N>=2 world with 3 goal-seeking NPCs: player failure "
        f"{player_failure_pct(ParticleConfig.for_npcs(3), m):.1f}% ({m} episodes)"
    )
