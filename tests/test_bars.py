"""tools/bars.py judges each seed against a bar, names how a source's config differs from
today's defaults, and reports a seed nobody measured as missed."""

import json
from pathlib import Path

from failmaker.training.setup import make_config
from tests.helpers import load_script

bars = load_script("tools/bars.py")


def _eval(seed: int, player: float, npc: float, natural: float, ci=(0.0, 100.0)) -> dict:
    return {
        "seed": seed,
        "player_failure_pct": player,
        "npc_failure_pct": [npc],
        "natural_failure_pct": natural,
        "ci95": {"natural_failure_pct": list(ci)},
    }


def _table(
    tmp_path: Path, name: str, cells: dict, world: str = "particle", world_config: dict | None = None, **train
) -> str:
    """A table of N = 1 cells at today's training defaults; world_config: its N = 1 world options (None: not
    recorded)."""
    cfg = {k: v for k, v in make_config(world=world, npcs=1).flat().items() if k not in ("method", "seed", "npcs")}
    table = {
        "meta": {
            "date": "2026-12-20T00:00:00",
            "train_config": {**cfg, **train},
            "world_config": {} if world_config is None else {"N=1": world_config},
        },
        "table": {"N=1": {m: {"per_seed": evals} for m, evals in cells.items()}},
    }
    (tmp_path / name).write_text(json.dumps(table))
    return name


def test_a_bar_holds_only_on_every_seed_and_names_the_seed_that_misses(tmp_path, monkeypatch):
    monkeypatch.setattr(bars, "ROOT", tmp_path)
    src = _table(tmp_path, "t.json", {"failmaker": [_eval(0, 90, 1, 89), _eval(1, 77.0, 1, 76), _eval(2, 95, 4, 91)]})
    bar = bars.Bar("b", "particle", 1, "failmaker", (src,), player_min=78, npc_max=3.5)
    text = bars.report((bar,))
    assert "**not met**" in text
    assert "seed 0: player 90.0, worst NPC 1.0, natural 89.0 — met" in text
    assert "seed 1:" in text and "MISSED: player 77.0 < 78" in text
    assert "MISSED: worst NPC 4.0 > 3.5" in text
    assert "today's defaults" in text
    fixed = _table(tmp_path, "u.json", {"failmaker": [_eval(s, 90, 1, 89) for s in (0, 1, 2)]})
    assert "**met on every seed**" in bars.report((bars.Bar("b", "particle", 1, "failmaker", (fixed,), player_min=78),))
    one = bars.report((bars.Bar("b", "particle", 1, "failmaker", (fixed,), player_min=78, seeds=(0,)),))
    assert "**met on the 1 seed measured** (fewer than 3)" in one and "every seed" not in one


def test_a_missing_seed_misses_and_a_stale_source_says_how(tmp_path, monkeypatch):
    monkeypatch.setattr(bars, "ROOT", tmp_path)
    src = _table(tmp_path, "t.json", {"failmaker": [_eval(0, 90, 1, 89), _eval(1, 90, 1, 89)]}, alpha=10.0)
    text = bars.report((bars.Bar("b", "particle", 1, "failmaker", (src,), player_min=78),))
    assert "**not met**" in text and "seed 2: not measured — MISSED" in text
    assert "not today's defaults: alpha 10.0 → 30.0" in text
    assert "not measured (no such file)" in bars.report((bars.Bar("b", "particle", 1, "failmaker", ("none.json",)),))


def test_most_natural_compares_every_rival_seed_by_seed(tmp_path, monkeypatch):
    monkeypatch.setattr(bars, "ROOT", tmp_path)
    src = _table(
        tmp_path,
        "t.json",
        {
            "failmaker": [
                _eval(0, 99, 0, 99.0, (98.0, 99.5)),
                _eval(1, 99, 0, 99.0, (98.0, 99.5)),
                _eval(2, 99, 0, 99, (98, 99.5)),
            ],
            "p-adv": [
                _eval(0, 100, 0, 100.0, (99.6, 100.0)),
                _eval(1, 98, 0, 98.0),
                _eval(2, 99, 0, 99.3, (98.6, 99.7)),
            ],
            "good": [_eval(s, 0, 0, 100.0) for s in (0, 1, 2)],  # no adversarial reward: not a rival
        },
    )
    text = bars.report((bars.Bar("b", "particle", 1, "failmaker", (src,), most_natural=True),))
    # Newcombe: -1 - sqrt(1.0^2 + 0^2) = -2, -1 + sqrt(0.5^2 + 0.4^2) = -0.36
    assert (
        "seed 0: natural 99.0; best rival P-Adv 100.0 (of 1 measured) — MISSED: behind by 1.0 "
        "(difference 95 % interval -2.00 to -0.36: excludes 0)"
    ) in text
    assert "seed 1: natural 99.0; best rival P-Adv 98.0 (of 1 measured) — met" in text
    # -0.3 - sqrt(1.0^2 + 0.4^2) = -1.38, -0.3 + sqrt(0.5^2 + 0.7^2) = 0.56: the intervals overlap, and so
    assert "seed 2:" in text and "behind by 0.3 (difference 95 % interval -1.38 to 0.56: includes 0)" in text
    assert "**not met**" in text


def test_the_difference_interval_is_newcombes():
    """Newcombe (1998), Table II, method 10: 56/70 - 48/80 gives 0.0524 to 0.3339, 9/10 - 3/10 0.1705
    to 0.8090; and two overlapping intervals whose difference's interval excludes 0."""
    from failmaker.evaluation.metrics import difference_ci, wilson

    assert difference_ci(80.0, wilson(56, 70), 60.0, wilson(48, 80)) == [5.24, 33.39]
    assert difference_ci(90.0, wilson(9, 10), 30.0, wilson(3, 10)) == [17.05, 80.9]
    a, b = wilson(989, 1000), wilson(998, 1000)
    assert a[1] > b[0] and difference_ci(98.9, a, 99.8, b)[1] < 0


def test_the_committed_bars_file_is_the_scripts_output():
    """results/bars.md is made, never typed: regenerate it (tools/bars.py -o results/bars.md)
    when a result or a default changes."""
    committed = (Path(__file__).parent.parent / "results" / "bars.md").read_text()
    assert committed == bars.report() + "\n"


def test_the_machine_a_source_ran_on_is_stated_not_held_against_it(tmp_path, monkeypatch):
    """precision auto resolves per CPU (bf16 with AMX, else fp32): bars.md must read the same on both."""
    monkeypatch.setattr(bars, "ROOT", tmp_path)
    src = _table(tmp_path, "t.json", {"failmaker": [_eval(s, 90, 1, 89) for s in (0, 1, 2)]}, precision="bf16")
    text = bars.report((bars.Bar("b", "particle", 1, "failmaker", (src,), player_min=78),))
    assert "today's defaults (bf16 on cpu)" in text and "not today's" not in text
    stale = _table(
        tmp_path, "u.json", {"failmaker": [_eval(s, 90, 1, 89) for s in (0, 1, 2)]}, precision="fp32", gamma=0.9
    )
    text = bars.report((bars.Bar("b", "particle", 1, "failmaker", (stale,), player_min=78),))
    assert "not today's defaults: gamma 0.9 → 0.95 (fp32 on cpu)" in text


def test_a_candidate_is_judged_on_its_own_tables_and_says_how_it_differs(tmp_path, monkeypatch):
    """--candidate: the world's bars without a player of their own, against the given tables alone."""
    monkeypatch.setattr(bars, "ROOT", tmp_path)
    world = bars.make_world("driving", 1, {}).cfg.to_dict()
    src = _table(
        tmp_path,
        "c.json",
        {"failmaker": [_eval(s, 99, 0, 99) for s in (0, 1, 2)], "good": [_eval(s, 20, 0, 0) for s in (0, 1, 2)]},
        world="driving",
        world_config={**world, "npc_merge_brake": world["npc_merge_brake"] + 4.0},
    )
    chosen = bars.candidate_bars([src])
    assert chosen and all(b.world == "driving" and not b.config and b.sources == ("c.json",) for b in chosen)
    text = bars.report(chosen, of="a candidate")
    n1 = text.split("## driving N=1 FailMaker: player")[1].split("## ")[0]
    assert (
        "**met on every seed**" in n1
        and f"world.npc_merge_brake {world['npc_merge_brake'] + 4.0} → {world['npc_merge_brake']}" in n1
    )
    good = text.split("## driving N=1 Good Agent")[1].split("## ")[0]
    assert "**not met**" in good and "MISSED: player 20.0 > 10" in good
    assert "seed 0: not measured — MISSED" in text.split("## driving N=2 FailMaker: player")[1]
    assert "IDMVehicle" not in text and "particle" not in text
