import json

from failmaker.cli.options import expand_multi_values
from failmaker.grid.sweep import reproduce

TINY = dict(episodes=64, parallel_episodes=32, batch_size=64, warmup=64, hidden=(8,))


def test_reproduce_writes_table_json_and_figure(tmp_path):
    out, runs = tmp_path / "results", tmp_path / "runs"
    res = reproduce(
        "particle",
        seeds=[0, 1],
        npcs=[1],
        methods=["good", "failmaker"],
        out=out,
        runs_dir=runs,
        workers=1,
        overrides=TINY,
        progress=False,
        test_episodes=20,
    )
    md = (out / "table1.md").read_text()
    assert "| Good Agent |" in md and "| FailMaker-AdvRL |" in md and "command:" in md and "wall time" in md
    data = json.loads((out / "table1.json").read_text())
    fm = data["table"]["N=1"]["failmaker"]
    assert fm["seeds"] == [0, 1] and len(fm["per_seed"]) == 2
    vals = [r["player_failure_pct"] for r in fm["per_seed"]]
    assert abs(fm["player_failure_pct"]["mean"] - sum(vals) / 2) < 0.01
    assert "personal_reward_cost" in fm and data["table"]["N=1"]["good"]["personal_reward_cost"]["mean"] == 0.0
    png = (out / "figure3.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 5000
    # a second call finds every cell finished and only re-aggregates
    again = reproduce(
        "particle",
        seeds=[0, 1],
        npcs=[1],
        methods=["good", "failmaker"],
        out=out,
        runs_dir=runs,
        workers=1,
        overrides=TINY,
        progress=False,
        test_episodes=20,
    )
    assert again["table"]["N=1"]["failmaker"]["player_failure_pct"] == fm["player_failure_pct"]
    assert again["meta"]["wall_time_s"] < res["meta"]["wall_time_s"]


def test_list_options_take_several_values():
    argv = ["reproduce", "--seeds", "0", "1", "2", "--npcs", "1", "3", "--quiet"]
    assert expand_multi_values(argv) == [
        "reproduce",
        "--seeds",
        "0",
        "--seeds",
        "1",
        "--seeds",
        "2",
        "--npcs",
        "1",
        "--npcs",
        "3",
        "--quiet",
    ]
