"""How often does exploration alone try the cut-in that makes highway-env's IDMVehicle late?

    python experiments/exploration-noise/idm_exploration.py --episodes 300
    python experiments/exploration-noise/idm_exploration.py --episodes 300 --around slow-down

One NPC with the zero action (the lane-keeping driver: what a zero-initialised actor plays) plus
each exploration-noise option of `failmaker train`, on the first test initial states, with
highway-env's IDMVehicle as the player. Counts, among the episodes in which the NPC starts in the
other lane (where only a cut-in makes a natural failure), those in which the NPC spends at least
`--hold` consecutive decisions ahead of the player (3-25 m) inside the IDM's lane as highway-env
sees it (centre within half a lane + 1 m of the player's lane centre): the state-action region the
critic must see before a cut-in can be learned. Also the player's failure and natural failure %,
overall and from the other-lane starts. With `--around slow-down` the noise is added to a scripted
version of the attack every learned run finds first (an NPC ahead in the IDM's lane paces it at half
its speed; else the zero action): does exploring around it reach the cut-in?
"""

from __future__ import annotations

import argparse

import numpy as np

from failmaker.envs import make_world
from failmaker.envs.driving.road import LANE_WIDTH
from failmaker.envs.rollout import rollout
from failmaker.evaluation.evaluate import test_initial_states
from failmaker.players import load_player
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer

NOISES = {  # label: training options
    "per-step sigma 0.2 (default)": {},
    "AR(1) rho 0.9": {"noise_correlation": 0.9},
    "held [0.3, 0.6]": {"noise_hold_sigma": [0.3, 0.6]},
    "held [0.3, 0.6], 3 segments": {"noise_hold_sigma": [0.3, 0.6], "noise_hold_segments": 3},
    "held [0.3, 1.0]": {"noise_hold_sigma": [0.3, 1.0]},
}


def longest_run(mask: np.ndarray) -> np.ndarray:
    """(B,) longest run of True along axis 1."""
    best = cur = np.zeros(mask.shape[0], dtype=int)
    for t in range(mask.shape[1]):
        cur = np.where(mask[:, t], cur + 1, 0)
        best = np.maximum(best, cur)
    return best


def slow_down(obs: np.ndarray) -> np.ndarray:
    """Pace the player at half its speed 6 m ahead when inside its lane ahead of it; else the zero action."""
    lead, dd, vp, v = -obs[:, :, 9] * 20, obs[:, :, 10] * 4, obs[:, :, 12] * 15, obs[:, :, 3] * 15
    pace = np.clip((0.5 * vp - v) / 3.0 + 0.1 * (6.0 - lead), -1, 1)
    inside = (lead > 0) & (lead < 25) & (np.abs(dd) <= LANE_WIDTH / 2 + 1.0)
    return np.stack([np.where(inside, pace, 0.0), np.zeros_like(pace)], axis=2)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--hold", type=int, default=4, help="consecutive decisions in the IDM's lane ahead of it")
    ap.add_argument("--around", choices=["zero", "slow-down"], default="zero", help="the policy the noise is added to")
    args = ap.parse_args()
    world = make_world("driving", 1)
    player = load_player("highway_env.vehicle.behavior:IDMVehicle", "driving")
    init = test_initial_states(world, args.episodes)
    _, d0, _, _ = world.road.frame(init["x"], init["y"])
    other = np.sign(d0[:, 1]) != np.sign(d0[:, 0])
    print(
        f"- {args.episodes} test initial states (seed 2019), {other.sum()} with the NPC in the other lane; "
        f"cut-in region: ahead 3-25 m, inside the IDM's lane, >= {args.hold} consecutive decisions\n"
    )
    base = slow_down if args.around == "slow-down" else (lambda obs: np.zeros(obs.shape[:2] + (2,)))
    print(f"- around: {args.around}\n")
    print(
        "| exploration noise | other-lane starts in the cut-in region % | player failure % | natural failure % "
        "| natural failure %, other-lane starts |"
    )
    print("|---|---:|---:|---:|---:|")
    for label, opts in NOISES.items():
        tr = Trainer(
            make_config(world="driving", npcs=1, method="failmaker", seed=0, warm_start="", **opts),
            None,
            progress=False,
        )
        noise = tr.exploration_noise(args.episodes, world.cfg.horizon)
        ep = rollout(world, player, init, lambda obs, t: base(obs) + noise[:, t])
        s, d, _, _ = world.road.frame(ep.px, ep.py)
        lane0 = np.sign(d[:, :, 0]) * LANE_WIDTH / 2  # the player's lane centre at each step
        lead = s[:, :, 1] - s[:, :, 0]
        inside = (np.abs(d[:, :, 1] - lane0) <= LANE_WIDTH / 2 + 1.0) & (lead > 3) & (lead < 25)
        inside &= np.concatenate([ep.active, ep.active[:, -1:]], axis=1).astype(bool)
        hit = longest_run(inside) >= args.hold
        print(
            f"| {label} | {100 * hit[other].mean():.1f} | {100 * ep.player_failed.mean():.1f} | "
            f"{100 * ep.natural_failed.mean():.1f} | {100 * ep.natural_failed[other].mean():.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
