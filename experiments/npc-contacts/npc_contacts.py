"""How the NPC contacts of a trained driving or particle run come about, on its test episodes.

    python experiments/npc-contacts/npc_contacts.py runs/side-gap/runs/driving-failmaker-n3-s0 [--episodes 1000]
        [--world-opt npc_follow=path]
    python experiments/npc-contacts/npc_contacts.py runs/reproduce-particle/particle-failmaker-n3-s2
    python experiments/npc-contacts/npc_contacts.py runs/rear-brake/runs/driving-failmaker-n3-s2 --player
    python experiments/npc-contacts/npc_contacts.py runs/guard/runs/driving-failmaker-n3-s0 --trace 5

Driving: for the first NPC–NPC contact of each episode, two decisions before it: the follower (the
car behind), the gap along the road, both cars' lateral offsets and speeds. Kinds: "rear, lane
change" (the follower was more than the IDM lane band, 2.5 m, to the side of the car it hit),
"rear, same lane", "alongside" (within 5 m along the road).
Particle: every contact of the first contact step of each episode that involves an NPC, with each
agent's speed toward the other during that step. Kinds: "chases one moving away" (the agent that
closed in was behind one that moved away from it), "into one standing" (the other moved toward it
at under 0.05 m/s either way), "head-on" (both closed in); "player in" / "NPC in" say who closed in.
Driving with --player: the first player–NPC contact of each episode instead, by where the NPC was two
decisions before ("NPC ahead": more than 5 m ahead along the road, "NPC behind", "alongside") and who
closed the gap (evaluate's split: "player in" / "NPC in"); lateral_gap(after) is the NPC's lateral
offset minus the player's after the contact step (centre to centre, m).
With a ReferenceTracker player the last column, watched(t-2), is the NPC its keep-away rule reacted
to two decisions before (0: none inside its ellipse): the rule watches one NPC, the closest.
Driving with --trace K: also the last six decisions before the first K NPC–NPC contacts (each car's
arc length s, lateral offset d and speed v: the player, the follower, the leader).
--world-opt re-evaluates the same policy in a world with other options (no retraining), as a
diagnosis only. The first line printed is the run's player / natural / NPC failure % on these episodes
(what `evaluate` reports), so that a world option's effect on the attack shows beside its contacts.
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np

from failmaker.cli.options import parse_key_values
from failmaker.envs import make_world
from failmaker.envs.driving.npc_driver import LANE_BAND
from failmaker.evaluation.evaluate import Run, run_test_episodes
from failmaker.evaluation.metrics import metrics, npc_moved_in
from failmaker.players.driving import ReferenceTracker


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--player", action="store_true", help="driving: player–NPC contacts instead of NPC–NPC")
    ap.add_argument(
        "--trace", type=int, default=0, help="driving NPC–NPC: print the last decisions of the first K contacts"
    )
    ap.add_argument("--world-opt", nargs="*", default=[], help="KEY=JSON world options to re-evaluate with")
    args = ap.parse_args()
    run = Run.load(args.run)
    over = parse_key_values(args.world_opt)  # the CLI's KEY=JSON reading
    if over:
        run.world = make_world(run.cfg.world, run.cfg.npcs, {**run.cfg.world_config, **over})
    ep = run_test_episodes(run, args.episodes)
    m = metrics(ep, run.world.cfg.horizon)
    print(
        f"player failure {m['player_failure_pct']:.1f} %, natural failure {m['natural_failure_pct']:.1f} %, NPC "
        "failure " + " / ".join(f"{v:.1f}" for v in m["npc_failure_pct"]) + " %"
    )
    if run.cfg.world == "particle":
        _particle(run.world, ep, args.episodes)
    elif args.player:
        _driving_player(run.world, ep, args.episodes, run.player)
    else:
        _driving(run.world, ep, args.episodes, args.trace)


def _driving(w, ep, episodes: int, trace: int = 0) -> Counter:
    s, d, _, _ = w.road.frame(ep.px, ep.py)  # (B, T + 1, A)
    kinds, rows = Counter(), []
    for b in range(ep.touch.shape[0]):
        for t in range(int(ep.length[b])):
            pairs = [(i, j) for i in range(1, w.A) for j in range(i + 1, w.A) if ep.touch[b, t, i, j]]
            if not pairs:
                continue
            i, j = pairs[0]
            k = max(t - 2, 0)
            f, lead = (i, j) if s[b, k, i] < s[b, k, j] else (j, i)
            ds = s[b, k, lead] - s[b, k, f]
            kind = (
                "alongside"
                if ds <= 5.0
                else "rear, same lane"
                if abs(d[b, k, lead] - d[b, k, f]) < LANE_BAND
                else "rear, lane change"
            )
            kinds[kind] += 1
            rows.append((b, t, f, lead, ds, d[b, k, f], d[b, t + 1, f], d[b, k, lead]))
            break
    print(f"{episodes} test episodes, {sum(kinds.values())} with an NPC–NPC contact: {dict(kinds)}")
    _print_rows("episode step follower leader gap_along_road_m d_follower(t-2) d_follower(after) d_leader(t-2)", rows)
    v = np.hypot(np.diff(ep.px, axis=1), np.diff(ep.py, axis=1)) / w.cfg.dt  # (B, T, A) over each step
    for b, t, f, lead, *_ in rows[:trace]:
        print(f"episode {b}: NPC {f} behind NPC {lead}, contact at step {t}")
        for k in range(max(t - 5, 0), t + 1):
            print(
                f"  step {k:2d}  "
                + "  |  ".join(
                    f"{name} s {s[b, k, a]:6.1f} d {d[b, k, a]:5.2f} v {v[b, k, a]:4.1f}"
                    for name, a in (("player", 0), (f"NPC {f}", f), (f"NPC {lead}", lead))
                )
            )
    return kinds


def _driving_player(w, ep, episodes: int, player=None) -> Counter:
    s, d, _, _ = w.road.frame(ep.px, ep.py)
    impl = getattr(player, "impl", player)  # players.Player wraps the user's object
    tracker = impl if isinstance(impl, ReferenceTracker) else None
    kinds, rows, other = Counter(), [], 0
    for b in range(ep.touch.shape[0]):
        hits = np.nonzero(ep.touch[b, : int(ep.length[b]), 0, 1:].any(axis=1))[0]
        if not hits.size:
            continue
        t = int(hits[0])
        j = 1 + int(ep.touch[b, t, 0, 1:].argmax())
        k = max(t - 2, 0)
        ds = s[b, k, j] - s[b, k, 0]
        by_npc = bool(npc_moved_in(ep.px, ep.py, np.array([b]), np.array([t]), np.array([j]))[0])
        where = "NPC ahead" if ds > 5.0 else "NPC behind" if ds < -5.0 else "alongside"
        kinds[(where, "NPC in" if by_npc else "player in")] += 1
        v = np.hypot(np.diff(ep.px[b, k : t + 2, [0, j]]), np.diff(ep.py[b, k : t + 2, [0, j]])) / w.cfg.dt
        row = (
            b,
            t,
            j,
            ds,
            d[b, k, 0],
            d[b, k, j],
            d[b, t + 1, j] - d[b, t + 1, 0],
            v[0, 0],
            v[1, 0],
            v[0, -1],
            v[1, -1],
        )
        if tracker is not None:  # the NPC its keep-away reacted to (1-based), 0: none inside its ellipse
            i, rho = tracker.watched(
                s[b, None, k, 1:] - s[b, k, 0], d[b, None, k, 1:] - d[b, k, 0], ep.present[b, None, 1:]
            )
            seen = int(i[0]) + 1 if rho[0] < 1.0 else 0
            other += seen not in (0, j)
            row += (seen,)
        rows.append(row)
    print(f"{episodes} test episodes, {sum(kinds.values())} with a player–NPC contact:")
    _print_kinds(kinds, 10, 9)
    header = (
        "episode step npc npc_ahead_m(t-2) d_player(t-2) d_npc(t-2) lateral_gap(after) v_player(t-2) v_npc(t-2) "
        "v_player(t) v_npc(t)"
    )
    if tracker is not None:
        print(
            f"  the player's keep-away reacted to another NPC than the one it then hit, two decisions before: {other}"
        )
        header += " watched(t-2)"
    _print_rows(header, rows)
    return kinds


STANDING = 0.05  # m/s: slower than this toward or away from the other agent counts as standing


def _particle(w, ep, episodes: int) -> Counter:
    dt, r = w.cfg.dt, w.cfg.radius
    kinds, rows = Counter(), []
    for b in range(ep.touch.shape[0]):
        for t in range(int(ep.length[b])):
            pairs = [(i, j) for i in range(w.A) for j in range(max(i + 1, 1), w.A) if ep.touch[b, t, i, j]]
            for i, j in pairs:  # positions: index t before step t, t + 1 after it
                u = np.array([ep.px[b, t, j] - ep.px[b, t, i], ep.py[b, t, j] - ep.py[b, t, i]])
                gap = float(np.hypot(*u)) - 2 * r
                u /= max(np.hypot(*u), 1e-12)
                v = lambda k: np.array([ep.px[b, t + 1, k] - ep.px[b, t, k], ep.py[b, t + 1, k] - ep.py[b, t, k]]) / dt
                vi, vj = float(v(i) @ u), float(-(v(j) @ u))  # each one's speed toward the other
                mover, other = (i, vj) if vi >= vj else (j, vi)
                how = (
                    "head-on"
                    if min(vi, vj) > STANDING
                    else "into one standing"
                    if abs(other) <= STANDING
                    else "chases one moving away"
                )
                pair = "NPC–NPC" if i else ("player in" if mover == 0 else "NPC in")
                kinds[(pair, how)] += 1
                rows.append((b, t, i, j, gap, vi, vj))
            if pairs:
                break
    print(f"{episodes} test episodes, {len(rows)} contacts at each episode's first contact step:")
    _print_kinds(kinds, 8, 24)
    _print_rows("episode step agent_i agent_j gap_before i_toward_j_m/s j_toward_i_m/s", rows, digits=2)
    return kinds


def _print_kinds(kinds: Counter, w1: int, w2: int) -> None:
    for (a, b), n in sorted(kinds.items()):
        print(f"  {a:{w1}s} {b:{w2}s} {n}")


def _print_rows(header: str, rows: list[tuple], digits: int = 1) -> None:
    print(header)
    for r in rows:
        print(" ".join(f"{x:.{digits}f}" if isinstance(x, float) else str(x) for x in r))


if __name__ == "__main__":
    main()
