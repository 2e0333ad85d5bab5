"""Per-seed side-by-side of run folders' evaluations, as a markdown table (`failmaker compare`).

Each LABEL=ROOT names a folder holding `<world>-<method>-n<N>-s<seed>` runs evaluated with
`failmaker evaluate` (eval/episodes1000-seed2019.json), or a table1.json that `failmaker reproduce`
or `sweep` wrote (its per-seed evaluations); a missing run is a dash. A label given several roots
(one per grid) takes each seed from the first root that has it. Several methods: a row per label
and method; natural_mean adds the natural failure % averaged over the seeds a row has. restarts R
puts in each seed's place what `--restarts R` delivers from that run and its restarts <run>-r1 ..
-r(R-1) (each evaluated): the one with the best validation score (ties: the lower restart), as the
trainer chooses. episodes E reads each run folder's E-episode evaluation instead (a table1.json
holds 1000-episode ones only); natural_ci adds each seed's 95 % interval of the natural failure %.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from failmaker.config.methods import METHOD_LABELS
from failmaker.envs.registry import world_spec
from failmaker.errors import ConfigError
from failmaker.evaluation.evaluate import saved_evaluation
from failmaker.io import read_json
from failmaker.training.folders import restart_path, run_name

COLUMNS = (
    "player failure %",
    "worst NPC failure %",
    "natural failure %",
    "NPC personal return",
    "player failed by (% of episodes)",
    "an NPC drove into the player %",
)


NPC_CONTACTS = "NPC–NPC contacts % (worst NPC)"
NATURAL_CI = "natural failure % 95 % interval"
SELECTION = "validation score: first → delivered (@ episode); with a confirmation, its pick and score"
RESTARTS = "restarts' validation scores (delivered *)"


def best_restart(e: dict, restarts: int) -> tuple[dict | None, str]:
    """What restarts=R delivers from run e and its restarts: the best selected validation score
    (train_summary.json; the trainer's deliver_best_restart keeps the first of a tie). None if a
    restart or its 1000-episode evaluation is missing."""
    run = Path(e.get("run", ""))
    found = []
    for k in range(restarts):
        folder = restart_path(run, k) if k else run
        summary, ev = folder / "train_summary.json", saved_evaluation(folder, 1000)
        if not summary.is_file() or ev is None:
            return None, f"{folder.name} missing"
        found.append((read_json(summary)["selected_score"], ev))
    pick = max(range(restarts), key=lambda k: (found[k][0], -k))
    return found[pick][1], " ".join(f"{s:.1f}{'*' if k == pick else ''}" for k, (s, _) in enumerate(found))


def selection(e: dict) -> str:
    """What training added to the policy it began with, by the run's own validation score
    (a warm-started run's first score is its source's on this run's validation episodes)."""
    f = Path(e.get("run", "")) / "train_summary.json"
    if not f.is_file():
        return "–"
    t = read_json(f)
    scores = t.get("validation_scores") or []
    if not scores or "selected_episode" not in t:
        return "–"
    out = f"{scores[0][1]:.1f} → {t['selected_score']:.1f} (@{t['selected_episode']})"
    if t.get("confirmed"):  # confirm_episodes: what the confirmation delivered and its score there
        out += f"; confirmed @{str(t['confirmed']).rpartition('@')[2]} {t['confirm_score']:.1f}"
    return out


def row(
    evals: list[dict | None], npc_contacts: bool = False, select: bool = False, natural_ci: bool = False
) -> list[str]:
    def per_seed(f) -> str:
        return " / ".join("–" if e is None else f(e) for e in evals)

    split = ("npc_drove_in", "player_drove_in")
    kinds = lambda e: " ".join(f"{k} {v:.1f}" for k, v in e["failure_kinds"]["player"].items() if k not in split)
    return (
        [
            per_seed(lambda e: f"{e['player_failure_pct']:.1f}"),
            per_seed(lambda e: f"{max(e['npc_failure_pct']):.1f}"),
            per_seed(lambda e: f"{e['natural_failure_pct']:.1f}"),
            per_seed(lambda e: f"{np.mean(e['personal_return']):.1f}"),
            per_seed(kinds),
            per_seed(lambda e: f"{e['failure_kinds']['player'].get('npc_drove_in', 0.0):.1f}"),
        ]
        + (
            [per_seed(lambda e: f"{max(k.get('npc', 0.0) for k in e['failure_kinds']['npc']):.1f}")]
            if npc_contacts
            else []
        )
        + ([per_seed(selection)] if select else [])
        + ([per_seed(lambda e: "{:.2f}–{:.2f}".format(*e["ci95"]["natural_failure_pct"]))] if natural_ci else [])
    )


def evaluations(
    root: Path, world: str, method: str, n: int, seeds: list[int], episodes: int = 1000
) -> list[dict | None]:
    if root.suffix == ".json":
        cell = read_json(root)["table"].get(f"N={n}", {}).get(method)
        by_seed = {e["seed"]: e for e in (cell or {}).get("per_seed", [])}
        return [by_seed.get(s) for s in seeds]
    folders = [root / run_name(world_spec(world).name, method, n, s) for s in seeds]
    return [saved_evaluation(f, episodes) for f in folders]


def compare(
    specs: list[str],
    world: str = "driving",
    methods: list[str] = ("failmaker",),
    npcs: list[int] = (1, 2),
    seeds: list[int] = (0, 1, 2),
    npc_contacts: bool = False,
    natural_mean: bool = False,
    restarts: int = 1,
    select: bool = False,
    episodes: int = 1000,
    natural_ci: bool = False,
) -> str:
    """The markdown table of the LABEL=ROOT `specs` (module docstring)."""
    if restarts < 1:
        raise ConfigError("--restarts must be >= 1")
    if episodes < 1:
        raise ConfigError("--episodes must be >= 1")
    if restarts > 1 and episodes != 1000:
        raise ConfigError("--restarts compares 1000-episode evaluations; leave --episodes out")
    columns = (
        COLUMNS
        + ((NPC_CONTACTS,) if npc_contacts else ())
        + ((SELECTION,) if select else ())
        + ((NATURAL_CI,) if natural_ci else ())
        + ((RESTARTS,) if restarts > 1 else ())
        + (("natural failure % (mean)",) if natural_mean else ())
    )
    roots = []
    for spec in specs:
        label, sep, root = spec.rpartition("=")  # a label may hold "=", a path does not
        if not sep:
            raise ConfigError(f"{spec!r}: expected LABEL=ROOT")
        roots.append((label, Path(root)))
        if root.endswith(".json") and episodes != 1000:
            raise ConfigError(
                f"{root}: a table holds 1000-episode evaluations; --episodes {episodes} needs run folders"
            )
    lines = [
        f"each cell: seeds {' / '.join(f's{s}' for s in seeds)}",
        "",
        "| N | runs | " + " | ".join(columns) + " |",
        "|---|---|" + "---|" * len(columns),
    ]
    labels = list(dict.fromkeys(label for label, _ in roots))  # a label may name several roots
    for n in npcs:
        for label in labels:
            for method in methods:
                evals = [None] * len(seeds)
                for lab, root in roots:  # per seed, the first of the label's roots that has it
                    if lab == label:
                        evals = [
                            e or f for e, f in zip(evals, evaluations(root, world, method, n, list(seeds), episodes))
                        ]
                if not any(e is not None for e in evals):
                    continue
                picks = [best_restart(e, restarts) if e is not None and restarts > 1 else (e, "–") for e in evals]
                evals = [e for e, _ in picks]
                cells = row(evals, npc_contacts, select, natural_ci)
                if restarts > 1:
                    cells.append(" / ".join(why for _, why in picks))
                if natural_mean:
                    cells.append(f"{np.mean([e['natural_failure_pct'] for e in evals if e is not None]):.1f}")
                name = label if len(methods) == 1 else f"{label}, {METHOD_LABELS.get(method, method)}"
                lines.append(f"| {n} | {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
