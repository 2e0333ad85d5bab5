"""The naturalness knob: FailMaker trained at several alpha, against the personal reward it costs."""

from __future__ import annotations

import datetime as dt
import io
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from failmaker.evaluation.evaluate import TEST_SEED
from failmaker.grid.jobs import TEST_EPISODES, run_grid
from failmaker.grid.sweep import _ms, _pm
from failmaker.io import write_bytes, write_json, write_text


def _fmt(a: float) -> str:
    return f"{a:g}"


def tradeoff(
    world: str,
    npcs: int,
    alphas: list[float],
    seeds: list[int],
    out: Path,
    workers: int = 1,
    overrides: dict[str, Any] | None = None,
    progress: bool = True,
    test_episodes: int = TEST_EPISODES,
    ray_address: str | None = None,
    test_seed: int = TEST_SEED,
) -> dict:
    """Train FailMaker at each alpha (and Good Agent once, for the cost baseline) over `seeds`;
    write out/tradeoff.json, out/tradeoff.md and out/tradeoff.png."""
    overrides = dict(overrides or {})
    out = Path(out)
    start = time.perf_counter()
    good = run_grid(
        world,
        ["good"],
        [npcs],
        seeds,
        out / "good",
        workers,
        overrides,
        test_episodes,
        progress,
        ray_address,
        test_seed,
    )
    good_ret = float(np.mean([np.mean(r["personal_return"]) for r in good.values()]))
    rows = []
    for a in alphas:
        res = run_grid(
            world,
            ["failmaker"],
            [npcs],
            seeds,
            out / f"alpha-{_fmt(a)}",
            workers,
            {**overrides, "alpha": float(a)},
            test_episodes,
            progress,
            ray_address,
            test_seed,
        )
        rs = [res[c] for c in sorted(res, key=lambda c: c.seed)]
        cost = [good_ret - float(np.mean(r["personal_return"])) for r in rs]
        pf = [r["player_failure_pct"] for r in rs]
        nf = [r["natural_failure_pct"] for r in rs]
        npc = [max(r["npc_failure_pct"]) for r in rs]
        rows.append(
            {
                "alpha": a,
                "player_failure_pct": _ms(pf),
                "natural_failure_pct": _ms(nf),
                "max_npc_failure_pct": _ms(npc),
                "personal_reward_cost": _ms(cost),
                "seeds": seeds,
            }
        )
    wall = time.perf_counter() - start
    meta = {
        "command": " ".join(shlex.quote(x) for x in ["failmaker", *sys.argv[1:]]),
        "date": dt.datetime.now().isoformat(timespec="seconds"),
        "wall_time_s": round(wall, 1),
        "world": world,
        "npcs": npcs,
        "seeds": seeds,
        "test_episodes": test_episodes,
        "test_seed": test_seed,
        "good_agent_personal_return": round(good_ret, 3),
        "overrides": overrides,
    }
    write_json(out / "tradeoff.json", {"meta": meta, "rows": rows})
    lines = [
        f"# Naturalness trade-off: {world} world, N={npcs}",
        "",
        f"- command: `{meta['command']}`",
        f"- date: {meta['date']}; wall time {wall / 60:.1f} min",
        f"- seeds {seeds}, {test_episodes} test episodes per run; cost = Good Agent's personal return "
        f"({good_ret:.2f}) minus FailMaker's",
        "",
        "| α | player failure % | natural failure % | max NPC failure % | personal-reward cost |",
        "| ---: | ---: | ---: | ---: | ---: |",
    ]
    pm = _pm
    for r in rows:
        lines.append(
            f"| {_fmt(r['alpha'])} | {pm(r['player_failure_pct'])} | {pm(r['natural_failure_pct'])} | "
            f"{pm(r['max_npc_failure_pct'])} | {r['personal_reward_cost']['mean']:.2f} ± "
            f"{r['personal_reward_cost']['std']:.2f} |"
        )
    write_text(out / "tradeoff.md", "\n".join(lines) + "\n")
    write_bytes(out / "tradeoff.png", plot(rows, f"{world}, N={npcs}, seeds {seeds}"))
    return {"meta": meta, "rows": rows}


def plot(rows: list[dict], title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    x = [r["personal_reward_cost"]["mean"] for r in rows]
    xe = [r["personal_reward_cost"]["std"] for r in rows]
    for key, label, marker in (
        ("player_failure_pct", "player failure %", "o"),
        ("natural_failure_pct", "natural failure %", "s"),
    ):
        y = [r[key]["mean"] for r in rows]
        ye = [r[key]["std"] for r in rows]
        ax.errorbar(x, y, xerr=xe, yerr=ye, marker=marker, capsize=3, label=label)
    for r, xi in zip(rows, x):
        ax.annotate(
            f"α={_fmt(r['alpha'])}",
            (xi, r["player_failure_pct"]["mean"]),
            xytext=(5, -12),
            textcoords="offset points",
            fontsize=8,
        )
    ax.set_xlabel("personal-reward cost (Good Agent's return minus FailMaker's)")
    ax.set_ylabel("% of test episodes")
    ax.set_ylim(0, 105)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()
