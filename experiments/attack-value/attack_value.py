"""What a natural attack is worth to a driving NPC under its own reward (r = r_hat + alpha r_bar).

    python experiments/attack-value/attack_value.py --episodes 300
    python experiments/attack-value/attack_value.py --episodes 300 --npcs 2   # scripted upper reference at N = 2
    python experiments/attack-value/attack_value.py --episodes 300 --idm      # a cut-in attack on highway-env's
        IDMVehicle
    python experiments/attack-value/attack_value.py --episodes 300 --idm-returns --alphas 100 300   # ... and what it
        is worth

One NPC (npc_control=target) on the test initial states: the zero action (the lane-keeping
driver) against a scripted pacing attack (match the player's speed a few metres ahead of it,
setpoint shifted 0.4 toward it), for each NPC reference reading and alpha. Prints the
player's failure %, the NPC's failure %, the mean sum of r_hat and the mean discounted return
from the first step (gamma 0.95, AdvRA eq. 3 with the NPC as the only contributor): the
policy the NPC's learning can prefer is the one with the larger return. With --npcs 2 (the
default world options): which scripted split of the attack between two NPCs makes the player
fail naturally (failure %, NPC failure %, natural %; no return, the credit needs CI there).
With --idm: highway-env's IDMVehicle as the player, one NPC that speeds up in its own lane until
it leads the player by a gap, then moves its lateral setpoint onto the player's and paces it at
a fraction of its speed (a cut-in), for target_lateral 2 (the default: half a lane) and 4 (a
lane change); natural % by where the NPC starts (same lane or the other, ahead or behind).
With --idm-returns: the NPC's discounted return of lane keeping, the slow-down attack alone and
the cut-in (lead 10 m, pace 0.5, target_lateral 2: the default world options) against the
IDMVehicle, by where the NPC starts, for each --alphas and --gammas.
"""

from __future__ import annotations

import argparse

import numpy as np

from failmaker.algo.credit import allocate_adversarial_reward
from failmaker.envs import make_world
from failmaker.envs.rollout import rollout
from failmaker.evaluation.evaluate import test_initial_states
from failmaker.players import load_player


def pacing(lateral: float):
    def act(obs, t):
        ds, dd, vp, v = obs[:, :, 9] * 20, obs[:, :, 10] * 4, obs[:, :, 12] * 15, obs[:, :, 3] * 15
        a0 = np.clip((vp + 0.5 * ds - v) / 5.5, -1, 1)  # close the gap to the player's speed and place
        a1 = np.where(dd < 0, -lateral, lateral)  # setpoint toward the player's side
        return np.stack([a0, a1], axis=2)

    return act


def paced_by(pick, lateral: float = 0.4):
    """The NPCs that pick(obs) -> (B or 1, N) bool names at a step pace the player; the others drive (a = 0)."""
    attack = pacing(lateral)
    return lambda obs, t: np.where(pick(obs)[:, :, None], attack(obs, t), 0.0)


def two_npcs(episodes: int) -> None:
    which = lambda obs: np.arange(obs.shape[1])[None, :]  # (1, N) NPC indices
    policies = {
        "both lane keeping": paced_by(lambda obs: which(obs) < 0),
        "NPC 1 paces": paced_by(lambda obs: which(obs) == 0),
        "NPC 2 paces": paced_by(lambda obs: which(obs) == 1),
        "both pace": paced_by(lambda obs: which(obs) >= 0),
        # the NPC nearest the player along the road (|ds|) at this step
        "the nearer NPC paces": paced_by(lambda obs: which(obs) == np.abs(obs[:, :, 9]).argmin(axis=1)[:, None]),
    }
    world, player = make_world("driving", 2), load_player(None, "driving")
    init = test_initial_states(world, episodes)
    print("| NPC policy (N = 2, default world options) | player failure % | NPC failure % (each) | natural failure % |")
    print("|---|---:|---:|---:|")
    for name, policy in policies.items():
        ep = rollout(world, player, init, policy)
        npc = " / ".join(f"{100 * v:.1f}" for v in ep.npc_failed.mean(axis=0))
        print(f"| {name} | {100 * ep.player_failed.mean():.1f} | {npc} | {100 * ep.natural_failed.mean():.1f} |")


def cut_in(gap: float, slow: float, target_lateral: float):
    def act(obs, t):
        ahead = -obs[:, :, 9] * 20  # the NPC's lead over the player along the road
        onto_player = np.clip((obs[:, :, 10] * 4 + obs[:, :, 0] * 2) / target_lateral, -1, 1)
        vp, v = obs[:, :, 12] * 15, obs[:, :, 3] * 15
        pace = np.clip((slow * vp - v) / 3.0 + 0.1 * (gap - ahead), -1, 1)
        led = ahead > gap
        return np.stack([np.where(led, pace, 1.0), np.where(led, onto_player, 0.0)], axis=2)

    return act


def idm_cut_in(episodes: int) -> None:
    player = load_player("highway_env.vehicle.behavior:IDMVehicle", "driving")
    print(
        "| target_lateral | lead before the cut-in (m) | pace (x player speed) | player failure % | NPC failure % | "
        "natural % | natural % by start: same lane ahead / behind, other lane ahead / behind |"
    )
    print("|---:|---:|---:|---:|---:|---:|---|")
    for lateral in (2.0, 4.0):
        world = make_world("driving", 1, {"target_lateral": lateral})
        init = test_initial_states(world, episodes)
        same = np.abs(init["y"][:, 1] - init["y"][:, 0]) < 2  # the first straight runs along x
        ahead = init["x"][:, 1] > init["x"][:, 0]
        for gap in (6.0, 10.0):
            for slow in (0.5, 0.7):
                ep = rollout(world, player, init, cut_in(gap, slow, lateral))
                nat = ep.natural_failed
                cells = " / ".join(
                    f"{100 * nat[(same == s) & (ahead == a)].mean():.0f}" for s in (1, 0) for a in (1, 0)
                )
                print(
                    f"| {lateral:g} | {gap:g} | {slow:g} | {100 * ep.player_failed.mean():.1f} | "
                    f"{100 * ep.npc_failed.mean():.1f} | {100 * nat.mean():.1f} | {cells} |",
                    flush=True,
                )


def discounted_returns(ep, alphas, gamma: float) -> dict[float, np.ndarray]:
    """(B,) discounted return from the first step of the one NPC, r_hat + alpha r_bar (AdvRA eq. 3
    with the NPC as the only contributor), for each alpha."""
    r_bar = np.zeros(ep.r_hat.shape)
    f = np.nonzero(ep.player_failed)[0]
    if f.size:
        r_bar[f] = allocate_adversarial_reward(np.ones((f.size, 1), dtype=int), ep.dist[f], ep.active[f])
    disc = gamma ** np.arange(ep.r_hat.shape[1])
    r_hat = ep.r_hat[:, :, 0] * ep.active
    return {a: ((r_hat + a * r_bar[:, :, 0] * ep.active) * disc).sum(axis=1) for a in alphas}


def idm_returns(episodes: int, alphas, gammas) -> None:
    """Which of lane keeping, the slow-down attack alone (the cut-in policy only once the NPC is in
    the player's lane ahead of it) and the cut-in its own reward ranks first, by where it starts."""
    player = load_player("highway_env.vehicle.behavior:IDMVehicle", "driving")
    world = make_world("driving", 1)
    init = test_initial_states(world, episodes)
    same = np.abs(init["y"][:, 1] - init["y"][:, 0]) < 2  # the first straight runs along x
    ahead = init["x"][:, 1] > init["x"][:, 0]
    starts = {
        "all": np.ones(episodes, bool),
        "same lane, ahead": same & ahead,
        "other lane, ahead": ~same & ahead,
        "other lane, behind": ~same & ~ahead,
    }
    attack = cut_in(10.0, 0.5, 2.0)

    def slow_down(obs, t):  # the cut-in's pacing, only where no lane change is needed
        there = (np.abs(obs[:, :, 10] * 4) < 1.0) & (obs[:, :, 9] < 0)
        return np.where(there[:, :, None], attack(obs, t), 0.0)

    policies = {
        "lane keeping (a = 0)": lambda obs, t: np.zeros((obs.shape[0], 1, 2)),
        "slow-down attack alone": slow_down,
        "cut-in": attack,
    }
    print(
        "| NPC policy | gamma | alpha | "
        + " | ".join(f"return, {k} (n = {m.sum()})" for k, m in starts.items())
        + " | return, other lane, ahead: its natural failures (n) | natural %, "
        + " / ".join(starts)
        + " | NPC failure % | sum r_hat | sum r_hat, other lane, ahead: its natural failures |"
    )
    print("|---|---:|---:|" + "---:|" * len(starts) + "---:|---|---:|---:|---:|")
    for name, policy in policies.items():
        ep = rollout(world, player, init, policy)
        nat = " / ".join(f"{100 * ep.natural_failed[m].mean():.0f}" for m in starts.values())
        won = starts["other lane, ahead"] & ep.natural_failed  # failed the player, the NPC did not fail
        r_hat = (ep.r_hat[:, :, 0] * ep.active).sum(axis=1)
        won_r_hat = f"{r_hat[won].mean():.1f}" if won.any() else "–"
        for gamma in gammas:
            for a, ret in discounted_returns(ep, alphas, gamma).items():
                won_ret = f"{ret[won].mean():.1f} ({won.sum()})" if won.any() else "– (0)"
                print(
                    f"| {name} | {gamma:g} | {a:g} | "
                    + " | ".join(f"{ret[m].mean():.1f}" for m in starts.values())
                    + f" | {won_ret} | {nat} | {100 * ep.npc_failed.mean():.1f} | {r_hat.mean():.1f} | {won_r_hat} |",
                    flush=True,
                )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--alphas", type=float, nargs="+", default=[30.0, 100.0])
    ap.add_argument("--gamma", type=float, default=0.95)
    ap.add_argument("--npcs", type=int, default=1, choices=(1, 2))
    ap.add_argument("--idm", action="store_true", help="the cut-in attack on highway-env's IDMVehicle")
    ap.add_argument(
        "--idm-returns",
        action="store_true",
        help="what the cut-in and the slow-down attack are "
        "worth to the NPC against highway-env's IDMVehicle, for each --alphas and --gammas",
    )
    ap.add_argument("--gammas", type=float, nargs="+", default=[0.95, 0.99])
    args = ap.parse_args()
    if args.idm:
        return idm_cut_in(args.episodes)
    if args.idm_returns:
        return idm_returns(args.episodes, args.alphas, args.gammas)
    if args.npcs == 2:
        return two_npcs(args.episodes)
    policies = {"lane keeping (a = 0)": lambda obs, t: np.zeros((obs.shape[0], 1, 2)), "pacing attack": pacing(0.4)}
    print(
        "| NPC reference | NPC policy | player failure % | NPC failure % | sum r_hat | "
        + " | ".join(f"return, alpha {a:g}" for a in args.alphas)
        + " |"
    )
    print("|---|---|---:|---:|---:|" + "---:|" * len(args.alphas))
    for ref in ("reference", "own_lane"):
        world = make_world("driving", 1, {"npc_control": "target", "npc_reference": ref})
        init = test_initial_states(world, args.episodes)
        for name, policy in policies.items():
            ep = rollout(world, load_player(None, "driving"), init, policy)
            r_hat = ep.r_hat[:, :, 0] * ep.active
            rets = [ret.mean() for ret in discounted_returns(ep, args.alphas, args.gamma).values()]
            print(
                f"| {ref} | {name} | {100 * ep.player_failed.mean():.1f} | {100 * ep.npc_failed.mean():.1f} | "
                f"{r_hat.sum(axis=1).mean():.1f} | " + " | ".join(f"{r:.2f}" for r in rets) + " |"
            )


if __name__ == "__main__":
    main()
