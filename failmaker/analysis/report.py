"""`failmaker report`: one self-contained HTML file (images embedded) about one or more runs."""

from __future__ import annotations

import base64
import csv
import datetime as dt
import html
import io
import json
from pathlib import Path

import numpy as np

from failmaker.analysis.catalog import catalog
from failmaker.analysis.render import frames, write_animation, write_still
from failmaker.errors import CheckpointError
from failmaker.evaluation.evaluate import evaluate, saved_evaluation
from failmaker.evaluation.scenarios import load_scenario
from failmaker.grid.sweep import _pm as pm
from failmaker.io import write_text
from failmaker.training.restarts import delivered_run

GALLERY_MODES = 6
CONTRIBUTOR_ROWS = 60


def _data_uri(data: bytes, mime: str) -> str:
    return f"data:{mime};base64,{base64.b64encode(data).decode()}"


def _eval_for(run: Path, episodes: int) -> dict:
    """The run's saved evaluation (largest one), else evaluate it now (which also writes scenarios)."""
    index = run / "scenarios" / "index.json"
    if index.exists():  # the evaluation the saved scenarios came from
        meta = json.loads(index.read_text())
        saved = saved_evaluation(run, meta.get("episodes") or 0, meta.get("test_seed") or 0)
        if saved is not None:
            return saved
    return evaluate(run, episodes)


def _curve_png(run: Path, n: int) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with (delivered_run(run) / "curve.csv").open() as fh:  # the delivered policy's training (a restart's, if chosen)
        rows = list(csv.DictReader(fh))
    ep = [int(r["episode"]) for r in rows]
    fig, ax = plt.subplots(figsize=(6.4, 3.2), dpi=110)
    ax.plot(ep, [float(r["player_fail_rate_100"]) for r in rows], label="player failure %")
    ax.plot(ep, [float(r["npc_fail_rate_100"]) for r in rows], label="any-NPC failure %")
    ax.set_xlabel("training episode")
    ax.set_ylabel("% over previous 100 episodes")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return buf.getvalue()


def _table(head: list[str], rows: list[list[str]], cls: str = "") -> str:
    th = "".join(f"<th>{html.escape(h)}</th>" for h in head)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f'<table class="{cls}"><thead><tr>{th}</tr></thead><tbody>{body}</tbody></table>'


def _pct(v: float, ci: list[float]) -> str:
    return f"{v:.1f}% <span class=ci>[{ci[0]:.1f}, {ci[1]:.1f}]</span>"


def _run_section(run: Path, m: dict, good_return: float | None) -> str:
    n = m["npcs"]
    ci = m["ci95"]
    rows = [["player", _pct(m["player_failure_pct"], ci["player_failure_pct"]), "–", "–"]]
    for i in range(n):
        rows.append(
            [
                f"NPC {i + 1}",
                _pct(m["npc_failure_pct"][i], ci["npc_failure_pct"][i]),
                f"{m['personal_return'][i]:.2f}",
                f"{m['goal_distance'][i]:.3f}",
            ]
        )
    cost = ""
    if good_return is not None:
        cost = (
            f"<p>Personal-reward cost (Good Agent's mean personal return minus this run's): "
            f"<b>{good_return - float(np.mean(m['personal_return'])):.2f}</b></p>"
        )
    parts = [
        f'<section class="run"><h2>{html.escape(m["method"])} · N={n} · seed {m["seed"]}</h2>',
        f"<p class=meta>{html.escape(str(run))} · trained {m['trained_episodes']} episodes · "
        f"{m['episodes']} test episodes (test seed {m['test_seed']})</p>",
        "<h3>Failure rates (Table 1) with 95% confidence intervals</h3>",
        _table(["agent", "failure %", "personal return Σr̂", "end distance to goal"], rows, "rates"),
        f"<p>Natural failure (the player failed and no NPC did): "
        f"<b>{_pct(m['natural_failure_pct'], ci['natural_failure_pct'])}</b></p>",
        cost,
    ]
    if (run / "curve.csv").exists():
        parts += [
            "<h3>Learning curve</h3>",
            f'<img class="plot" alt="learning curve" src="{_data_uri(_curve_png(run, n), "image/png")}">',
        ]
    modes = catalog(run)
    parts.append("<h3>Failure modes</h3>")
    if not modes:
        parts.append("<p>No failures in the test episodes.</p>")
    else:
        mrows = []
        for s in modes:
            contrib = ", ".join(f"NPC {c['npc']} (class {c['class']})" for c in s["contributors"]) or "none"
            mrows.append(
                [
                    str(s["mode"]),
                    str(s["count"]),
                    s["kind"],
                    contrib,
                    f"({s['where'][0]:+.2f}, {s['where'][1]:+.2f})",
                    f"{s['when_step']:.1f}",
                    f"{s['npc_failure_pct']:.1f}",
                    f"{s['mean_personal_return']:.2f}",
                    f"{s['mean_min_distance']:.3f}",
                    html.escape(s["example"]),
                ]
            )
        parts.append(
            _table(
                [
                    "mode",
                    "count",
                    "player hit",
                    "contributors",
                    "where",
                    "step",
                    "NPC failed %",
                    "personal return",
                    "min distance",
                    "example",
                ],
                mrows,
                "modes",
            )
        )
        parts.append(
            "<h3>Gallery: the example of each of the largest modes, at its failure</h3>"
            "<p class=meta>Each picture is the failure step with every agent's path up to it; "
            "open the animation under it to watch the episode.</p><div class=gallery>"
        )
        tmp = run / ".report-tmp"
        for s in modes[:GALLERY_MODES]:
            record = load_scenario(run / "scenarios" / f"{s['example']}.json")
            imgs = frames(record)  # drawn once for the still and the animation
            still = write_still(record, tmp / f"{s['example']}.png", imgs=imgs)
            gif = write_animation(record, tmp / f"{s['example']}.gif", imgs=imgs)
            parts.append(
                f'<figure><img class="still" alt="{html.escape(s["example"])} at its failure" '
                f'src="{_data_uri(still.read_bytes(), "image/png")}"><figcaption>mode {s["mode"]}: '
                f"{s['count']} × {html.escape(s['kind'])}</figcaption>"
                f'<details><summary>animation</summary><img class="gif" alt="{html.escape(s["example"])}" '
                f'src="{_data_uri(gif.read_bytes(), "image/gif")}"></details></figure>'
            )
            gif.unlink()
            still.unlink()
        if tmp.exists():
            tmp.rmdir()
        parts.append("</div>")
        index = json.loads((run / "scenarios" / "index.json").read_text())["scenarios"]
        crow = []
        for e in index[:CONTRIBUTOR_ROWS]:
            classes = ", ".join(f"NPC {i + 1}: class {k}" for i, k in enumerate(e["contributors"]) if k) or "none"
            crow.append(
                [
                    html.escape(e["id"]),
                    e["failure"]["kind"],
                    str(e["failure"]["step"]),
                    classes,
                    ", ".join(str(i + 1) for i, f in enumerate(e["npc_failed"]) if f) or "–",
                ]
            )
        parts.append(
            f"<h3>Who contributed to each failure (first {min(len(index), CONTRIBUTOR_ROWS)} of "
            f"{len(index)}; all in scenarios/index.json)</h3>"
        )
        parts.append(
            _table(["scenario", "player hit", "step", "contributors (CI)", "NPCs that failed"], crow, "contributors")
        )
    parts.append("</section>")
    return "\n".join(parts)


CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:.5em 0 1em}th,td{border:1px solid #ccc;padding:3px 8px;font-size:13px}
th{background:#f0f0f0}.ci{color:#777;font-size:11px}.meta{color:#666}.plot{max-width:640px}
.gallery{display:flex;flex-wrap:wrap;gap:12px}figure{margin:0}figcaption{font-size:12px;text-align:center}
section.run{border-top:2px solid #888;margin-top:2em}"""


def report(runs: list[Path], out: Path, tradeoff: Path | None = None, episodes: int = 1000) -> Path:
    runs = [Path(r) for r in runs]
    for r in runs:
        if not (r / "config.json").exists():
            raise CheckpointError(f"{r} is not a run folder (no config.json)")
    evals = [_eval_for(r, episodes) for r in runs]
    good = {}
    for m in evals:
        if m["method"] == "good":
            good.setdefault(m["npcs"], []).append(float(np.mean(m["personal_return"])))
    summary_rows = []
    for r, m in zip(runs, evals):
        summary_rows.append(
            [
                html.escape(m["method"]),
                str(m["npcs"]),
                str(m["seed"]),
                _pct(m["player_failure_pct"], m["ci95"]["player_failure_pct"]),
                " / ".join(f"{v:.1f}" for v in m["npc_failure_pct"]),
                _pct(m["natural_failure_pct"], m["ci95"]["natural_failure_pct"]),
            ]
        )
    body = [
        f"<h1>FailMaker report</h1><p class=meta>{dt.datetime.now().isoformat(timespec='seconds')} · "
        f"{len(runs)} run(s)</p>",
        "<h2>Summary</h2>",
        _table(
            ["method", "N", "seed", "player failure %", "NPC failure % (each)", "natural failure %"],
            summary_rows,
            "summary",
        ),
    ]
    if tradeoff is not None:
        png, md = Path(tradeoff) / "tradeoff.png", Path(tradeoff) / "tradeoff.json"
        if not png.exists() or not md.exists():
            raise CheckpointError(f"{tradeoff}: no tradeoff.png / tradeoff.json (run `failmaker tradeoff` first)")
        rows = json.loads(md.read_text())["rows"]

        body += [
            "<h2>Naturalness trade-off (α)</h2>",
            f'<img class="plot" alt="alpha trade-off" src="{_data_uri(png.read_bytes(), "image/png")}">',
            _table(
                ["α", "player failure %", "natural failure %", "max NPC failure %", "personal-reward cost"],
                [
                    [
                        f"{r['alpha']:g}",
                        pm(r["player_failure_pct"]),
                        pm(r["natural_failure_pct"]),
                        pm(r["max_npc_failure_pct"]),
                        pm(r["personal_reward_cost"]),
                    ]
                    for r in rows
                ],
                "tradeoff",
            ),
        ]
    for r, m in zip(runs, evals):
        g = good.get(m["npcs"])
        body.append(_run_section(r, m, float(np.mean(g)) if g else None))
    doc = (
        f"<!doctype html><html><head><meta charset=utf-8><title>FailMaker report</title><style>{CSS}</style>"
        f"</head><body>{''.join(body)}</body></html>\n"
    )
    write_text(out, doc)
    return Path(out)
