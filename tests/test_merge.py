"""`failmaker merge`: one Table 1 from several sweeps of the same configuration, refused where
the cells were not trained or tested alike."""

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from failmaker.cli.commands import app
from failmaker.envs import make_world
from failmaker.errors import ConfigError
from failmaker.grid.merge import merge, parse_source
from failmaker.training.setup import make_config


def _eval(method: str, n: int, seed: int, player: float) -> dict:
    return {
        "method": method,
        "npcs": n,
        "seed": seed,
        "test_seed": 2019,
        "player_failure_pct": player,
        "npc_failure_pct": [1.0] * n,
        "natural_failure_pct": player - 1.0,
        "personal_return": [-5.0] * n,
        "goal_distance": [0.1] * n,
        "failure_kinds": {"player": {"wall": player, "npc": 0.0}},
        "ci95": {"natural_failure_pct": [0.0, 100.0]},
    }


def _table(path: Path, cells: dict[tuple[str, int], list[tuple[int, float]]], episodes: int = 1000, **train) -> str:
    """A table1.json as sweep writes it; cells: (method, N) -> [(seed, player failure %)]."""
    npcs = sorted({n for _, n in cells})
    cfg = lambda n: {
        k: v
        for k, v in make_config(world="particle", npcs=n, **train).flat().items()
        if k not in ("method", "seed", "npcs")
    }
    meta = {
        "command": "failmaker sweep --world particle --quiet",
        "date": "2026-12-20T10:00:00",
        "test_episodes": episodes,
        "train_config": cfg(npcs[0]),
        "train_config_by_n": {f"N={n}": {k: v for k, v in cfg(n).items() if cfg(npcs[0])[k] != v} for n in npcs[1:]},
        "world_config": {f"N={n}": make_world("particle", n, {}).cfg.to_dict() for n in npcs},
    }
    table: dict = {}
    for (m, n), seeds in cells.items():
        table.setdefault(f"N={n}", {})[m] = {"per_seed": [_eval(m, n, s, p) for s, p in seeds]}
    path.write_text(json.dumps({"meta": meta, "table": table}))
    return str(path)


def test_two_sweeps_make_one_table_with_every_cell_and_their_sources(tmp_path):
    a = _table(tmp_path / "a.json", {("failmaker", 1): [(0, 90.0), (1, 80.0)], ("good", 3): [(0, 4.0)]})
    b = _table(tmp_path / "b.json", {("p-adv", 1): [(0, 70.0), (1, 60.0)], ("failmaker", 3): [(0, 95.0), (1, 97.0)]})
    made = merge([a, b], tmp_path / "out")
    t = made["table"]
    assert t["N=1"]["failmaker"]["player_failure_pct"]["mean"] == 85.0
    assert t["N=1"]["p-adv"]["player_failure_pct"]["min"] == 60.0
    assert t["N=3"]["failmaker"]["seeds"] == [0, 1] and t["N=3"]["good"]["seeds"] == [0]
    assert [s["cells"] for s in made["meta"]["merged_from"]] == [3, 4]
    assert made["meta"]["train_config_by_n"]["N=3"]["K"] == 2
    md = (tmp_path / "out" / "table1.md").read_text()
    assert "3 cells from" in md and "4 cells from" in md
    assert "good N=1 (seeds 0, 1)" in md and "good N=3 (seed 1)" in md  # what nobody measured is named
    assert "methods in none of the tables (no row): attacker, p-adv-advra, p-adv-advra-ci, p-adv-psrbp" in md
    saved = json.loads((tmp_path / "out" / "table1.json").read_text())
    assert saved["table"] == json.loads(json.dumps(t))


def test_cells_of_another_configuration_or_test_set_are_refused_and_nothing_is_written(tmp_path):
    a = _table(tmp_path / "a.json", {("failmaker", 1): [(0, 90.0)]})
    b = _table(tmp_path / "b.json", {("p-adv", 1): [(0, 70.0)]}, alpha=10.0)
    with pytest.raises(
        ConfigError, match=r"N=1: .*b.json was trained with another configuration .*alpha 30.0 against 10.0"
    ):
        merge([a, b], tmp_path / "out")
    c = _table(tmp_path / "c.json", {("p-adv", 1): [(0, 70.0)]}, episodes=200)
    with pytest.raises(ConfigError, match="tested on different episodes"):
        merge([a, c], tmp_path / "out")
    result = CliRunner().invoke(app, ["merge", a, b, "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and "alpha" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "out").exists()
    (tmp_path / "t").mkdir()
    inside = _table(tmp_path / "t" / "table1.json", {("p-adv", 1): [(1, 70.0)]})
    before = Path(inside).read_text()
    with pytest.raises(ConfigError, match="one of the tables being merged"):
        merge([a, inside], tmp_path / "t")
    assert Path(inside).read_text() == before


def test_a_file_can_give_only_some_npc_counts_and_overlaps_come_from_the_first(tmp_path):
    a = _table(tmp_path / "a.json", {("failmaker", 1): [(0, 90.0)]})
    b = _table(
        tmp_path / "b.json", {("failmaker", 1): [(0, 10.0), (1, 20.0)], ("failmaker", 3): [(0, 95.0)]}, alpha=10.0
    )
    made = merge([a, f"{b}:3"], tmp_path / "out")  # b's N=1 (another alpha) is left out
    assert made["table"]["N=1"]["failmaker"]["seeds"] == [0] and "N=3" in made["table"]
    assert parse_source("x/t.json:1,3") == (Path("x/t.json"), {1, 3}) and parse_source("t.json") == (
        Path("t.json"),
        None,
    )
    with pytest.raises(ConfigError, match="no cells at N=2"):
        merge([a, f"{b}:2"], tmp_path / "out")
    d = _table(tmp_path / "d.json", {("failmaker", 1): [(0, 50.0), (2, 40.0)]})
    made = merge([a, d], tmp_path / "out2")
    assert made["table"]["N=1"]["failmaker"]["per_seed"][0]["player_failure_pct"] == 90.0  # a's, the first given
    assert made["meta"]["overlaps"] and "failmaker N=1 seed 0" in made["meta"]["overlaps"][0]


def test_a_file_that_is_not_a_table_is_named(tmp_path):
    a = _table(tmp_path / "a.json", {("failmaker", 1): [(0, 90.0)]})
    bad = json.loads(Path(a).read_text())
    del bad["table"]["N=1"]["failmaker"]["per_seed"][0]["natural_failure_pct"]
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(ConfigError, match="bad.json: a N=1 failmaker evaluation lacks natural_failure_pct"):
        merge([a, str(tmp_path / "bad.json")], tmp_path / "out")
    (tmp_path / "junk.json").write_text("[1, 2]")
    result = CliRunner().invoke(app, ["merge", a, str(tmp_path / "junk.json"), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2 and "not a table1.json" in result.output and "Traceback" not in result.output
