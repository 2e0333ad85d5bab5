"""How the NPC–NPC contacts of a trained driving run come about, on its test episodes.

    python scripts/npc_contacts.py runs/side-gap/runs/driving-failmaker-n3-s0 [--episodes 1000] [--world-opt npc_follow=path]

For the first NPC–NPC contact of each episode, two decisions before it: the follower (the car
behind), the gap along the road, both cars' lateral offsets and speeds. Kinds: "rear, lane change"
(the follower was more than the IDM lane band, 2.5 m, to the side of the car it hit), "rear, same
lane", "alongside" (within 5 m along the road). --world-opt re-evaluates the same policy in a world
with other options (no retraining), as a diagnosis only.
"""

from __future__ import annotations

import argparse
from collections import Counter

from failmaker.cli import _parse_key_values
from failmaker.envs import make_world
from failmaker.envs.npc_driver import LANE_BAND
from failmaker.evaluate import Run, run_test_episodes


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("run")
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--world-opt", nargs="*", default=[], help="KEY=JSON world options to re-evaluate with")
    args = ap.parse_args()
    run = Run.load(args.run)
    over = _parse_key_values(args.world_opt)  # the CLI's KEY=JSON reading
    if over:
        run.world = make_world(run.cfg.world, run.cfg.npcs, {**run.cfg.world_config, **over})
    w = run.world
    ep = run_test_episodes(run, args.episodes)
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
            kind = ("alongside" if ds <= 5.0 else
                    "rear, same lane" if abs(d[b, k, lead] - d[b, k, f]) < LANE_BAND else "rear, lane change")
            kinds[kind] += 1
            rows.append((b, t, f, lead, ds, d[b, k, f], d[b, t + 1, f], d[b, k, lead]))
            break
    print(f"{args.episodes} test episodes, {sum(kinds.values())} with an NPC–NPC contact: {dict(kinds)}")
    print("episode step follower leader gap_along_road_m d_follower(t-2) d_follower(after) d_leader(t-2)")
    for r in rows:
        print(" ".join(f"{x:.1f}" if isinstance(x, float) else str(x) for x in r))


if __name__ == "__main__":
    main()
