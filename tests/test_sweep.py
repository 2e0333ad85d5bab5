import json
import subprocess
import sys

import pytest

from failmaker.grid.jobs import Cell
from failmaker.grid.sweep import sweep
from failmaker.training.pipeline import train_run
from failmaker.training.setup import load_config, make_config
from failmaker.training.trainer import Trainer
from tests.helpers import crash_at

TINY = dict(episodes=128, parallel_episodes=32, batch_size=64, warmup=64, hidden=(8,), checkpoint_every=32)


def test_sweep_resumes_a_broken_cell_and_skips_finished_ones(tmp_path):
    out = tmp_path / "grid"
    cell = Cell("failmaker", 1, 0)
    broken = Trainer(
        make_config(method="failmaker", seed=0, **TINY), out / "runs" / cell.folder("particle"), progress=False
    )
    crash_at(broken, 64)
    with pytest.raises(KeyboardInterrupt):
        train_run(broken)
    res = sweep(
        "particle", ["good", "failmaker"], [1], [0], out, workers=1, overrides=TINY, progress=False, test_episodes=20
    )
    clean = sweep(
        "particle",
        ["good", "failmaker"],
        [1],
        [0],
        tmp_path / "clean",
        workers=1,
        overrides=TINY,
        progress=False,
        test_episodes=20,
    )
    assert res["table"]["N=1"]["failmaker"]["per_seed"] == [
        {**r, "run": r["run"].replace(str(tmp_path / "clean"), str(out))}
        for r in clean["table"]["N=1"]["failmaker"]["per_seed"]
    ]
    again = sweep(
        "particle", ["good", "failmaker"], [1], [0], out, workers=1, overrides=TINY, progress=False, test_episodes=20
    )
    assert again["meta"]["cells_reused"] == 2 and res["meta"]["cells_reused"] == 0
    assert "2 of 2 cells were finished by an earlier invocation" in (out / "table1.md").read_text()
    # the timing of the invocation that did the work is kept
    assert again["meta"]["first_invocation"]["wall_time_s"] == res["meta"]["wall_time_s"]
    # a re-run with another configuration neither reuses nor overwrites the finished cells
    before = (out / "runs" / cell.folder("particle") / "config.json").read_text()
    with pytest.raises(Exception, match="another configuration .*alpha"):
        sweep(
            "particle",
            ["failmaker"],
            [1],
            [0],
            out,
            workers=1,
            overrides={**TINY, "alpha": 10.0},
            progress=False,
            test_episodes=20,
        )
    assert (out / "runs" / cell.folder("particle") / "config.json").read_text() == before
    assert f"{res['meta']['date']}, wall time" in (out / "table1.md").read_text()
    # finished cells copied into other run folders: reused, but not credited to that invocation
    import shutil

    shutil.copytree(out / "runs", tmp_path / "copied")
    moved = sweep(
        "particle",
        ["good", "failmaker"],
        [1],
        [0],
        out,
        runs_dir=tmp_path / "copied",
        workers=1,
        overrides=TINY,
        progress=False,
        test_episodes=20,
    )
    assert moved["meta"]["cells_reused"] == 2 and "first_invocation" not in moved["meta"]
    assert "invocation that trained them" not in (out / "table1.md").read_text()


def test_a_warm_started_grid_trains_each_one_npc_source_first(tmp_path):
    over = {**TINY, "warm_start": "n1"}
    res = sweep(
        "particle", ["good"], [2], [0, 1], tmp_path / "g", workers=2, overrides=over, progress=False, test_episodes=10
    )
    runs = tmp_path / "g" / "runs"
    assert list(res["table"]) == ["N=2"]  # the sources are trained, not tabulated
    for s in (0, 1):
        assert load_config(runs / f"particle-good-n1-s{s}").npcs == 1
        summary = json.loads((runs / f"particle-good-n2-s{s}" / "train_summary.json").read_text())
        assert summary["validation_scores"][0][0] == 0  # warm-started: the started policy was validated
    # with N = 1 in the grid, its cell is the source: nothing is trained twice
    both = sweep(
        "particle", ["good"], [1, 2], [0], tmp_path / "h", workers=1, overrides=over, progress=False, test_episodes=10
    )
    assert sorted(p.name for p in (tmp_path / "h" / "runs").iterdir()) == ["particle-good-n1-s0", "particle-good-n2-s0"]
    assert both["meta"]["train_config_by_n"]["N=2"] == {"K": 2, "warm_start": "n1"}
    assert (
        'training config N=2: as N=1 but `{"K": 2, "warm_start": "n1"}`' in (tmp_path / "h" / "table1.md").read_text()
    )


def test_warm_restarts_train_extra_one_npc_runs_and_the_best_candidate_of_all_starts(tmp_path):
    over = {**TINY, "warm_start": "n1", "warm_restarts": 2, "select_every": 64, "select_episodes": 8}
    sweep(
        "particle",
        ["failmaker"],
        [1, 2],
        [0],
        tmp_path / "g",
        workers=2,
        overrides=over,
        progress=False,
        test_episodes=10,
    )
    runs = tmp_path / "g" / "runs"
    assert sorted(p.name for p in runs.iterdir()) == [
        "particle-failmaker-n1-s0",
        "particle-failmaker-n1-s0-r1",
        "particle-failmaker-n2-s0",
    ]
    assert load_config(runs / "particle-failmaker-n1-s0-r1").restart == 1
    curve = lambda name: (runs / name / "curve.csv").read_text()
    assert curve("particle-failmaker-n1-s0") != curve("particle-failmaker-n1-s0-r1")  # an independent run
    summary = json.loads((runs / "particle-failmaker-n2-s0" / "train_summary.json").read_text())
    tried = [name.split("@")[0] for name, _ in summary["warm_candidates"]]
    assert tried == ["particle-failmaker-n1-s0", "particle-failmaker-n1-s0-r1"]
    assert summary["validation_scores"][0][1] == max(score for _, score in summary["warm_candidates"])


def test_a_grid_whose_n1_cells_cannot_be_the_sources_is_refused_before_training(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "failmaker.cli",
            "sweep",
            "--world",
            "driving",
            "--npcs",
            "1",
            "2",
            "--methods",
            "good",
            "--episodes",
            "32",
            "--out",
            str(tmp_path / "g"),
            "--quiet",
            "--config",
            "actor_anchor=0.1",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2 and "actor_anchor" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "g").exists()


def test_sweep_runs_a_grid_on_a_local_ray_instance(tmp_path):
    res = sweep(
        "particle",
        ["good", "p-adv"],
        [1],
        [0, 1],
        tmp_path / "g",
        workers=2,
        overrides=TINY,
        progress=False,
        test_episodes=20,
        ray_address="local",
    )
    assert res["meta"]["backend"] == "ray"
    assert sorted(res["table"]["N=1"]) == ["good", "p-adv"]
    assert all(len(e["per_seed"]) == 2 for e in res["table"]["N=1"].values())
    for m in ("good", "p-adv"):
        for s in (0, 1):
            assert (tmp_path / "g" / "runs" / f"particle-{m}-n1-s{s}" / "checkpoints" / "final.pt").exists()


def test_sweep_cli_with_several_values_per_option(tmp_path):
    out = tmp_path / "s"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "failmaker.cli",
            "sweep",
            "--npcs",
            "1",
            "2",
            "--methods",
            "good",
            "--seeds",
            "0",
            "1",
            "--episodes",
            "32",
            "--test-episodes",
            "10",
            "--workers",
            "2",
            "--out",
            str(out),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert res.returncode == 0, res.stderr
    table = json.loads((out / "table1.json").read_text())["table"]
    assert set(table) == {"N=1", "N=2"} and table["N=2"]["good"]["seeds"] == [0, 1]
    again = subprocess.run(
        [
            sys.executable,
            "-m",
            "failmaker.cli",
            "sweep",
            "--npcs",
            "1",
            "--methods",
            "good",
            "--seeds",
            "0",
            "1",
            "--episodes",
            "32",
            "--test-episodes",
            "10",
            "--workers",
            "1",
            "--out",
            str(tmp_path / "t"),
            "--runs",
            str(out / "runs"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )  # another grid's run folders: reused
    assert again.returncode == 0, again.stderr
    assert json.loads((tmp_path / "t" / "table1.json").read_text())["meta"]["cells_reused"] == 2
    assert not (tmp_path / "t" / "runs").exists()
    bad = subprocess.run(
        [sys.executable, "-m", "failmaker.cli", "sweep", "--methods", "nope", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "unknown method" in bad.stderr


def test_a_grid_on_another_test_seed_reuses_its_training_and_says_which_episodes(tmp_path):
    out = tmp_path / "grid"
    kw = dict(workers=1, overrides=TINY, progress=False, test_episodes=20)
    first = sweep("particle", ["good"], [1], [0], out, **kw)
    other = sweep("particle", ["good"], [1], [0], tmp_path / "other", runs_dir=out / "runs", test_seed=777, **kw)
    run = out / "runs" / "particle-good-n1-s0"
    assert (run / "eval" / "episodes20-seed2019.json").is_file() and (
        run / "eval" / "episodes20-seed777.json"
    ).is_file()
    assert first["meta"]["test_seed"] == 2019 and other["meta"]["test_seed"] == 777
    cell = lambda t: t["table"]["N=1"]["good"]["per_seed"][0]
    assert cell(first)["test_seed"] == 2019 and cell(other)["test_seed"] == 777
    assert other["meta"]["cells_reused"] == 0 and other["meta"]["train_runs"] == 1  # trained once, tested anew
    assert "test seed 777" in (tmp_path / "other" / "table1.md").read_text()


def test_a_table_says_which_warm_started_cells_deliver_the_lone_attack_unchanged(tmp_path):
    from failmaker.grid.jobs import delivered_policy
    from failmaker.grid.sweep import _delivered_lines

    runs = {
        "copy": {"confirmed": "src-s0@5000 (warm start)", "warm_started_from": "src-s0@5000"},
        "own": {"confirmed": "own@3000", "warm_started_from": "src-s1@4750"},
        "cold": {"selected_episode": 2500},
    }
    for name, summary in runs.items():
        (tmp_path / name).mkdir()
        (tmp_path / name / "train_summary.json").write_text(json.dumps(summary))
    d = {name: delivered_policy(tmp_path / name) for name in runs}
    assert d["copy"]["warm_copy"] and not d["own"]["warm_copy"]
    assert d["cold"] == {"policy": "cold@2500", "warm_started_from": None, "warm_copy": False}
    assert delivered_policy(tmp_path / "missing") is None  # an unfinished run says nothing
    entry = lambda *ds: {"per_seed": [{"seed": s, "delivered": x} for s, x in enumerate(ds)]}
    table = {"N=1": {"failmaker": entry(d["cold"])}, "N=2": {"failmaker": entry(d["copy"], d["own"], d["cold"])}}
    lines = _delivered_lines(table, ["failmaker"], [1, 2])  # the section markdown() ends a table with
    assert "## Warm-started cells: what each delivered" in lines
    rows = [line for line in lines if line.startswith("| FailMaker")]
    assert rows == [
        "| FailMaker-AdvRL | 2 | 0 | src-s0@5000 | src-s0@5000 (warm start) | yes |",
        "| FailMaker-AdvRL | 2 | 1 | src-s1@4750 | own@3000 | no |",
    ]  # the cold cell and N = 1 are not warm-started
    assert _delivered_lines({"N=2": {"failmaker": entry(d["cold"])}}, ["failmaker"], [2]) == []
