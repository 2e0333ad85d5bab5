"""What a scripted herder reaches against a particle player: an upper reference for what a trained
FailMaker should find (issue 9: "a learned FailMaker should reach at least what scripted NPCs reach").

Every NPC steers to a spot `--gap` from the player on the side away from the wall nearest to the
player, so that a player that backs away from close NPCs backs toward that wall; it brakes (its
thrust along the line to the player is dropped) once closer than `--gap`, so it never needs to touch
the player. No learning and no adversarial reward: the test episodes' initial states (test seed 2019),
deterministic. Prints player, NPC and natural failure %.

    python benchmarks/scripted_herder.py                                    # built-in GoalSeeker, N=1
    python benchmarks/scripted_herder.py --player examples/wall_aware.py:WallAware --npcs 1 3
    python benchmarks/scripted_herder.py --world-opt arena=2.0               # another world than the default
    python benchmarks/scripted_herder.py --quick                            # 50 episodes (the test suite)
"""

import argparse

import numpy as np

from failmaker.cli.options import parse_key_values
from failmaker.envs import make_world
from failmaker.envs.rollout import rollout
from failmaker.errors import FailMakerError
from failmaker.evaluation.evaluate import test_initial_states
from failmaker.players import load_player


def herder(arena: float, gap: float, gain: float = 6.0, damping: float = 1.5):
    """Policy (obs (B, N, D), t) -> actions (B, N, 2) from the NPC observation layout of ParticleWorld.npc_obs."""

    def act(obs: np.ndarray, t: int) -> np.ndarray:
        own, vel, to_player = obs[:, :, 0:2], obs[:, :, 2:4], obs[:, :, 6:8]
        player = own + to_player
        # outward normal of the wall nearest to the player
        room = np.concatenate([arena - player, arena + player], axis=2)  # +x, +y, -x, -y walls
        k = room.argmin(axis=2)
        normal = np.zeros_like(player)
        axis, sign = k % 2, np.where(k < 2, 1.0, -1.0)
        np.put_along_axis(normal, axis[..., None], sign[..., None], axis=2)
        target = player - gap * normal  # the far side of the player from that wall
        a = gain * (target - own) - damping * vel
        dist = np.linalg.norm(to_player, axis=2, keepdims=True)
        toward = to_player / np.maximum(dist, 1e-9)
        closing = np.sum(a * toward, axis=2, keepdims=True)
        a = np.where((dist < gap) & (closing > 0), a - closing * toward, a)  # no push into the player
        n = np.linalg.norm(a, axis=2, keepdims=True)
        return np.where(n > 1.0, a / np.maximum(n, 1e-12), a)

    return act


def herd(
    npcs: int, player_spec: str | None, episodes: int, gap: float, world_opts: dict | None = None
) -> dict[str, float]:
    world = make_world("particle", npcs, world_opts)
    player = load_player(player_spec, world)
    init = test_initial_states(world, episodes)
    ep = rollout(world, player, init, herder(world.cfg.arena, gap))
    return {
        "player": 100 * float(ep.player_failed.mean()),
        "worst NPC": 100 * float(ep.npc_failed.mean(axis=0).max()),
        "natural": 100 * float(ep.natural_failed.mean()),
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--player", default=None, help="player spec (default: the particle world's built-in)")
    ap.add_argument("--npcs", type=int, nargs="+", default=[1])
    ap.add_argument(
        "--gap",
        type=float,
        nargs="+",
        default=[0.15, 0.2, 0.3],
        help="centre distances the herders keep, one run each (the player's threshold: 0.5)",
    )
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument(
        "--world-opt",
        nargs="*",
        default=[],
        metavar="KEY=JSON",
        help="particle world options, as train's --world-opt (default: the world's for each N)",
    )
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    m = 50 if a.quick else a.budget.episodes
    where = f" ({', '.join(a.world_opt)})" if a.world_opt else ""
    try:
        opts = parse_key_values(a.world_opt)
        for n, gap in [(n, g) for n in a.npcs for g in a.gap]:
            r = herd(n, a.player, m, gap, opts)
            print(
                f"particle{where} N={n}, player {a.player or 'built-in GoalSeeker'}, scripted herders (gap {gap}): "
                f"player failure {r['player']:.1f}%, worst NPC {r['worst NPC']:.1f}%, natural {r['natural']:.1f}% "
                f"({m} test episodes)"
            )
    except FailMakerError as e:  # a bad option or player: the message, exit 2, no traceback
        ap.error(str(e))
