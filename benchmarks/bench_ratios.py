"""Speed ratios, each pair measured in the same process one after the other.

    pip install -e ".[bench]"          # mpe2, PettingZoo's own MPE, for the first pair
    python benchmarks/bench_ratios.py  # about 2 minutes on 2 cores
    python benchmarks/bench_ratios.py --quick  # every pair at a tiny size (the test suite runs it)

1. particle env: FailMaker's batched world (B = 1024, player + 3 NPCs, observations, the
   player's rule and the step) vs a PettingZoo MPE single-env loop on a 4-agent scene
   (mpe2 simple_spread, N = 4, continuous actions): agent-scene steps/s of each.
2. MADDPG update, N = 3 (and 8), batch 1024: the stacked update vs a plain per-agent loop
   (failmaker.algo.reference, the openai/maddpg structure): ms each.
3. CI re-simulation, N = 3, K = 2: one batched rollout per CI level over a round of failed
   episodes vs one re-run at a time: ms each.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import time
from itertools import combinations

import numpy as np
import torch

from failmaker.algo.credit import identify_contributors
from failmaker.algo.reference import ReferenceMADDPG
from failmaker.envs import make_world
from failmaker.envs.rollout import Episodes, replay_policy, rollout
from failmaker.players import load_player
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer

SECONDS = 2.0  # per side of a pair; --quick makes it tiny


def timed(fn, seconds: float | None = None) -> float:
    """Calls of fn per second over about `seconds`."""
    seconds = SECONDS if seconds is None else seconds
    fn()
    n, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        n += 1
    return n / (time.perf_counter() - start)


def env_pair(B: int = 1024) -> tuple[float, float]:
    world = make_world("particle", 3)
    player = load_player(None)
    init = world.sample_initial_states(np.random.default_rng(0), B)
    world.reset(init)
    a = np.random.default_rng(1).uniform(-1, 1, size=(B, 3, 2))

    def ours():
        world.npc_obs()
        world.step(player.act_batch(world.player_obs()), a)

    ours_sps = timed(ours) * B
    from mpe2 import simple_spread_v3

    env = simple_spread_v3.parallel_env(N=4, continuous_actions=True, max_cycles=25)
    env.reset(seed=0)
    acts = {ag: env.action_space(ag).sample() for ag in env.possible_agents}

    def theirs():
        if not env.agents:
            env.reset()
        env.step({ag: acts[ag] for ag in env.agents})

    return ours_sps, timed(theirs)


def update_pair(npcs: int = 3, reps: int = 40, batch_size: int = 1024) -> tuple[float, float]:
    t = Trainer(make_config(npcs=npcs, episodes=10**6, batch_size=batch_size, precision="fp32"), None, progress=False)
    while len(t.buffer) < 4 * batch_size:
        t.run_round(32)
    batch = t.sample()
    ref = ReferenceMADDPG(t.agent)
    tb = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in batch.items()}

    def med(fn):
        fn()
        xs = []
        for _ in range(reps):
            s = time.perf_counter()
            fn()
            xs.append(time.perf_counter() - s)
        return 1e3 * float(np.median(xs))

    return med(lambda: t.agent.update(batch)), med(lambda: ref.update(tb))


def ci_pair(m: int = 32) -> tuple[float, float]:
    """CI over m failed episodes of an untrained N = 3 run (replay mode, K = 2)."""
    world = make_world("particle", 3)
    player = load_player(None)
    rng = np.random.default_rng(0)
    eps = []
    while sum(e.player_fail_step.shape[0] for e in eps) < m:
        init = world.sample_initial_states(rng, 256)
        acts = rng.uniform(-1, 1, size=(256, world.cfg.horizon, 3, 2))
        ep = rollout(world, player, init, replay_policy(acts))
        eps.append(ep.select(np.nonzero(ep.player_failed)[0]))
    ep = Episodes.concat(eps).select(np.arange(m))

    def batched():
        identify_contributors(world, player, ep, K=2)

    def one_at_a_time():
        # the same re-runs, each its own rollout of one copy
        lengths = ep.length
        for f in range(m):
            one = ep.select(np.array([f]))
            found = set()
            for k in (1, 2):
                free = [i for i in range(3) if i not in found]
                for sub in combinations(free, k):
                    present = np.zeros((1, 4), dtype=bool)
                    present[0, 0] = True
                    present[0, [i + 1 for i in sub]] = True
                    r = rollout(
                        world, player, one.init, replay_policy(one.act), present=present, horizon=lengths[f : f + 1]
                    )
                    if r.player_failed[0]:
                        found.update(sub)

    return 1e3 / timed(batched), 1e3 / timed(one_at_a_time)


def main() -> None:
    global SECONDS
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="tiny sizes: checks that every pair still runs")
    q = ap.parse_args().quick
    if q:
        SECONDS = 0.05
    B, reps, bs, m = (64, 2, 64, 4) if q else (1024, 40, 1024, 32)
    torch.set_num_threads(1)
    print(
        f"# {dt.datetime.now().isoformat(timespec='seconds')}  {platform.machine()}, {os.cpu_count()} cores, "
        f"torch {torch.__version__}, 1 torch thread, fp32{'  (--quick: tiny sizes, figures meaningless)' if q else ''}"
    )
    try:
        ours, theirs = env_pair(B)
        print(
            f"particle env, 4 agents: FailMaker batched B={B} {ours:,.0f} steps/s | PettingZoo MPE (mpe2 "
            f"simple_spread N=4) single env {theirs:,.0f} steps/s | ratio {ours / theirs:,.0f}x"
        )
    except ImportError:
        print("particle env pair skipped: pip install -e '.[bench]' for mpe2")
    for n in (3, 8):
        stacked, loop = update_pair(n, reps, bs)
        print(
            f"MADDPG update N={n} batch {bs}: stacked {stacked:.2f} ms | per-agent loop {loop:.2f} ms | "
            f"ratio {loop / stacked:.2f}x"
        )
    batched, single = ci_pair(m)
    print(
        f"CI re-simulation N=3 K=2, {m} failed episodes: batched {batched:.1f} ms | one re-run at a time "
        f"{single:.1f} ms | ratio {single / batched:.1f}x"
    )


if __name__ == "__main__":
    main()
