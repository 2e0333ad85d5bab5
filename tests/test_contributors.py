"""What CI says of a run's test failures: how many need several NPCs (the grid tables report it)."""

from __future__ import annotations

from failmaker.evaluation.evaluate import evaluate
from failmaker.grid.sweep import _contributor_lines
from failmaker.training.pipeline import train
from failmaker.training.setup import make_config

TINY = dict(episodes=96, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16))


def test_contributor_shares_say_how_many_failures_no_single_npc_reproduces(tmp_path):
    out = tmp_path / "run"
    train(make_config(method="failmaker", npcs=2, **TINY), out, progress=False)
    m = evaluate(out, 40, save=False, contributors=True)
    c = m["contributors"]
    assert c["failures"] == round(m["player_failure_pct"] * 40 / 100)
    assert c["natural_failures"] == round(m["natural_failure_pct"] * 40 / 100)
    assert 0.0 <= c["needs_several_pct"] <= 100.0 and c["K"] == 2
    assert "contributors" not in evaluate(out, 40, save=False)  # only when asked (the grid asks)
    one = tmp_path / "one"
    train(make_config(method="failmaker", npcs=1, **TINY), one, progress=False)
    assert "contributors" not in evaluate(one, 20, save=False, contributors=True)  # N = 1: nothing to say


def test_the_table_lists_what_ci_says_of_each_n2_cell():
    c = {"K": 2, "failures": 50, "needs_several_pct": 40.0, "natural_failures": 10, "natural_needs_several_pct": 90.0}
    table = {
        "N=1": {"failmaker": {"per_seed": [{"seed": 0}]}},
        "N=2": {"failmaker": {"per_seed": [{"seed": 3, "contributors": c}]}},
    }
    lines = _contributor_lines(table, ["failmaker"], [1, 2])
    assert "| FailMaker-AdvRL | 2 | 3 | 50 | 40.0 | 10 | 90.0 |" in lines
    assert _contributor_lines({"N=1": table["N=1"]}, ["failmaker"], [1]) == []
