import json
import subprocess
import sys

import pytest
import torch

from failmaker.errors import ConfigError
from failmaker.grid.jobs import Cell, job_folder, job_graph
from failmaker.grid.sweep import sweep
from failmaker.training.pipeline import train_run
from failmaker.training.restarts import delivered_run, restart_config
from failmaker.training.setup import load_config, make_config
from failmaker.training.trainer import Trainer
from failmaker.training.warm_start import source_config

TINY = dict(
    episodes=96,
    parallel_episodes=32,
    batch_size=64,
    warmup=64,
    hidden=(8,),
    checkpoint_every=32,
    select_every=32,
    select_episodes=8,
)


def actors(run):
    return torch.load(run / "checkpoints" / "final.pt", weights_only=True)["maddpg"]["actors"]


def same(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.parametrize(
    "kw, msg",
    [
        (dict(restarts=2, select_every=0), "restarts 2 needs select_every"),
        (dict(restarts=2, select_every=32, restart=1), "a restart is one run"),
        (dict(restarts=0), "restarts"),
    ],
)
def test_restarts_that_cannot_be_chosen_among_are_refused(kw, msg):
    with pytest.raises(ConfigError, match=msg):
        make_config(**kw)


def test_a_run_with_restarts_delivers_the_best_of_them_on_the_shared_validation_episodes(tmp_path):
    out = tmp_path / "run"
    trainer = Trainer(make_config(method="failmaker", seed=0, restarts=3, **TINY), out, progress=False)
    summary = train_run(trainer)
    names = [n for n, _ in summary["restarts"]]
    assert names == ["run", "run-r1", "run-r2"]
    for k in (1, 2):
        cfg = load_config(tmp_path / f"run-r{k}")
        assert (cfg.restart, cfg.selection.restarts, cfg.seed) == (k, 1, 0)
    curves = {(tmp_path / n / "curve.csv").read_text() for n in names}
    assert len(curves) == 3  # independent runs
    # the validation episodes are shared: each restart scores here what it scored in its own run
    for name, score in summary["restarts"][1:]:
        own = json.loads((tmp_path / name / "train_summary.json").read_text())
        assert score == pytest.approx(own["selected_score"])
    scores = [s for _, s in summary["restarts"]]
    k = summary["selected_restart"]
    assert summary["selected_score"] == max(scores) and k == scores.index(max(scores))  # ties: the lower restart
    if k:
        assert same(actors(out), actors(tmp_path / f"run-r{k}"))
    assert delivered_run(out) == (tmp_path / f"run-r{k}" if k else out)


def test_the_delivered_policy_is_the_best_scoring_restart_s(tmp_path, monkeypatch):
    # a score that tells the policies apart (the tiny runs' validation often ties)
    monkeypatch.setattr(
        Trainer, "score_episodes", lambda self, ep: float(sum(p.detach().sum() for p in self.agent.actors.parameters()))
    )
    out = tmp_path / "run"
    summary = train_run(
        Trainer(make_config(method="failmaker", seed=3, restarts=3, confirm_episodes=0, **TINY), out, progress=False)
    )
    scores = [s for _, s in summary["restarts"]]
    k = scores.index(max(scores))
    assert summary["selected_restart"] == k != 0 and len(set(scores)) == 3  # (seed 3: a restart wins)
    assert same(actors(out), actors(tmp_path / f"run-r{k}"))
    assert delivered_run(out) == tmp_path / f"run-r{k}"  # whose curve.csv the figures draw
    assert not same(
        actors(out), torch.load(out / "checkpoints" / "latest.pt", weights_only=True)["selected"]["maddpg"]["actors"]
    )


def test_a_grid_trains_restarts_as_their_own_jobs_and_a_source_s_restarts_once():
    """(2 workers on a CPU: restarts are jobs of their own, in processes.)"""
    over = {**TINY, "warm_start": "n1", "warm_restarts": 3, "restarts": 2}
    c2, s1 = Cell("failmaker", 2, 0), Cell("failmaker", 1, 0)
    cells, jobs, deps, sources = job_graph("particle", ["failmaker"], [2], [0], over, workers=2)
    assert set(jobs) == {("source", s1, 0), ("source", s1, 1), ("source", s1, 2), ("restart", c2, 1), ("cell", c2)}
    assert deps[("source", s1, 0)] == [("source", s1, 1)]  # the source delivers the best of its 2 restarts
    assert deps[("restart", c2, 1)] == [("source", s1, 0), ("source", s1, 1), ("source", s1, 2)]
    assert deps[("cell", c2)] == [*deps[("restart", c2, 1)], ("restart", c2, 1)]
    assert all(d in jobs for ds in deps.values() for d in ds)
    # with the N = 1 cell in the grid its restart 1 is the source's restart 1: one job, not two
    cells, jobs, deps, sources = job_graph("particle", ["failmaker"], [1, 2], [0], over, workers=2)
    assert set(jobs) == {("cell", s1), ("restart", s1, 1), ("source", s1, 2), ("restart", c2, 1), ("cell", c2)}
    assert deps[("cell", s1)] == [("restart", s1, 1)]
    assert source_config(make_config(npcs=2, **over)).selection.restarts == 2
    assert source_config(make_config(npcs=2, **over), 1).selection.restarts == 1
    # the source's restart k (what warm_restarts plays) is the same run as restart k of the source
    src = make_config(npcs=2, **over)
    assert restart_config(source_config(src), 1).to_dict() == source_config(src, 1).to_dict()


def test_each_job_of_a_grid_names_the_folder_it_trains():
    over = {**TINY, "warm_start": "n1", "warm_restarts": 3, "restarts": 2}
    _, jobs, _, sources = job_graph("particle", ["failmaker"], [2], [0], over, workers=2)
    names = {
        j: job_folder("particle", j[0], sources.get(j, j[1]), j[2] if j[0] != "cell" else 0, "R", over).name
        for j in jobs
    }
    c2, s1 = Cell("failmaker", 2, 0), Cell("failmaker", 1, 0)
    assert names == {
        ("source", s1, 0): "particle-failmaker-n1-s0",
        ("source", s1, 1): "particle-failmaker-n1-s0-r1",
        ("source", s1, 2): "particle-failmaker-n1-s0-r2",
        ("restart", c2, 1): "particle-failmaker-n2-s0-r1",
        ("cell", c2): "particle-failmaker-n2-s0",
    }


def test_runs_shorter_than_select_every_choose_among_their_last_policies(tmp_path):
    cfg = make_config(method="failmaker", seed=0, restarts=2, **{**TINY, "episodes": 32, "select_every": 64})
    summary = train_run(Trainer(cfg, tmp_path / "run", progress=False))
    assert [n for n, _ in summary["restarts"]] == ["run", "run-r1"] and summary["selected_restart"] in (0, 1)
    assert summary["selected_score"] == max(s for _, s in summary["restarts"])


def test_a_cell_s_restarts_train_side_by_side():
    over = {**TINY, "restarts": 3}
    c = Cell("failmaker", 1, 0)
    cells, jobs, deps, sources = job_graph("particle", ["failmaker"], [1], [0], over, workers=2)
    assert deps[("restart", c, 1)] == deps[("restart", c, 2)] == []
    assert deps[("cell", c)] == [("restart", c, 1), ("restart", c, 2)]


def test_a_grid_trains_restarts_that_pack_in_their_run_s_job():
    """One worker: a cell's and a source's restarts are no jobs of their own (the run's job batches them)."""
    over = {**TINY, "warm_start": "n1", "warm_restarts": 3, "restarts": 2}
    c2, s1 = Cell("failmaker", 2, 0), Cell("failmaker", 1, 0)
    _, jobs, deps, _ = job_graph("particle", ["failmaker"], [2], [0], over, workers=1)
    assert set(jobs) == {("source", s1, 0), ("source", s1, 2), ("cell", c2)}  # restart 2: warm_restarts, not restarts
    assert deps[("cell", c2)] == [("source", s1, 0), ("source", s1, 2)] and not deps.get(("source", s1, 0))
    _, jobs, deps, _ = job_graph("particle", ["failmaker"], [1, 2], [0], over, workers=1)
    assert set(jobs) == {("cell", s1), ("source", s1, 2), ("cell", c2)}
    assert deps[("cell", c2)] == [("cell", s1), ("source", s1, 2)]


def test_a_source_with_restarts_offers_its_own_policy_where_warm_restarts_reads_the_others(tmp_path, monkeypatch):
    from failmaker.envs import make_world
    from failmaker.training.warm_start import source_candidates

    monkeypatch.setattr(
        Trainer,
        "score_episodes",  # as above: seed 3, a restart wins
        lambda self, ep: float(sum(p.detach().sum() for p in self.agent.actors.parameters())),
    )
    src = tmp_path / "src"
    summary = train_run(
        Trainer(make_config(method="failmaker", seed=3, restarts=3, confirm_episodes=0, **TINY), src, progress=False)
    )
    assert summary["selected_restart"] != 0
    ck = torch.load(src / "checkpoints" / "final.pt", weights_only=True)
    own = ck["candidates"][0]  # this run's own best validated actors
    best = max(summary["validation_scores"], key=lambda v: (v[1], v[0]))
    assert own["episode"] == best[0]
    cfg, world = make_config(method="failmaker", npcs=2, seed=3, warm_start=str(src), **TINY), make_world("particle", 2)
    # a path warm start reads this folder alone: it gets the delivered policy (the winning restart's)
    label, weights, _ = source_candidates(cfg, world, src)[0]
    assert label == f"src@{ck['selected']['episode']}"
    assert torch.equal(weights[0], ck["maddpg"]["actors"]["weights.0"])
    # warm_restarts (warm_start 'n1') reads the restarts from their own folders: this one offers its own
    cfg.warm.restarts = 3
    label, weights, _ = source_candidates(cfg, world, src)[0]
    assert label == f"src@{own['episode']}"
    assert torch.equal(weights[0], own["actors"]["weights.0"])
    assert not torch.equal(own["actors"]["weights.0"], ck["maddpg"]["actors"]["weights.0"])


def test_a_sweep_with_restarts(tmp_path):
    res = sweep(
        "particle",
        ["failmaker"],
        [1],
        [0, 1],
        tmp_path / "g",
        workers=2,
        overrides={**TINY, "restarts": 2},
        progress=False,
        test_episodes=10,
    )
    runs = tmp_path / "g" / "runs"
    assert sorted(p.name for p in runs.iterdir()) == [
        "particle-failmaker-n1-s0",
        "particle-failmaker-n1-s0-r1",
        "particle-failmaker-n1-s1",
        "particle-failmaker-n1-s1-r1",
    ]
    assert len(res["table"]["N=1"]["failmaker"]["per_seed"]) == 2  # the restarts are trained, not tabulated
    for s in (0, 1):
        summary = json.loads((runs / f"particle-failmaker-n1-s{s}" / "train_summary.json").read_text())
        assert [n for n, _ in summary["restarts"]] == [f"particle-failmaker-n1-s{s}", f"particle-failmaker-n1-s{s}-r1"]
    # the table's training compute counts the restarts too (it once summed the cells' own runs only)
    walls = [json.loads((d / "train_summary.json").read_text())["wall_time_s"] for d in runs.iterdir()]
    assert res["meta"]["train_runs"] == 4
    assert res["meta"]["train_time_s_total"] == pytest.approx(sum(walls), abs=0.06)
    assert "summed over the 4 jobs trained" in (tmp_path / "g" / "table1.md").read_text()


def test_train_cli_says_which_restart_it_delivered(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "failmaker.cli",
            "train",
            "--episodes",
            "64",
            "--hidden",
            "8",
            "--batch-size",
            "64",
            "--warmup",
            "64",
            "--select-every",
            "32",
            "--select-episodes",
            "8",
            "--restarts",
            "2",
            "--out",
            str(tmp_path / "run"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "delivered the policy of run" in r.stdout and "of 0..1" in r.stdout
    assert (tmp_path / "run-r1" / "checkpoints" / "final.pt").is_file()


def test_restarts_trained_in_background_processes_are_the_same_runs(tmp_path):
    cfg = make_config(method="failmaker", seed=1, restarts=3, **TINY)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # results depend on the thread count: the workers take the caller's
    try:
        serial = train_run(Trainer(cfg, tmp_path / "a" / "run", progress=False))
        side = train_run(Trainer(cfg, tmp_path / "b" / "run", progress=False), workers=3)
    finally:
        torch.set_num_threads(threads)
    assert [s for _, s in serial["restarts"]] == [s for _, s in side["restarts"]]
    assert serial["selected_restart"] == side["selected_restart"]
    for name in ("run", "run-r1", "run-r2"):
        assert same(actors(tmp_path / "a" / name), actors(tmp_path / "b" / name))
        assert (tmp_path / "a" / name / "curve.csv").read_text() == (tmp_path / "b" / name / "curve.csv").read_text()


def test_a_restart_folder_of_another_config_is_refused_before_anything_trains(tmp_path):
    train_run(Trainer(make_config(method="p-adv", seed=0, **TINY), tmp_path / "run-r1", progress=False))
    with pytest.raises(ConfigError, match="another configuration"):
        train_run(
            Trainer(make_config(method="failmaker", seed=0, restarts=2, **TINY), tmp_path / "run", progress=False),
            workers=2,
        )
    assert not (tmp_path / "run").exists()


def test_a_resumed_run_trains_the_restarts_it_lost(tmp_path):
    import shutil

    from tests.helpers import crashed_run

    crashed_run(make_config(method="failmaker", seed=0, restarts=2, **TINY), tmp_path / "run", 64)

    shutil.rmtree(tmp_path / "run-r1")  # as if its background process had died with the run
    summary = train_run(Trainer.resume(tmp_path / "run", progress=False))
    assert (tmp_path / "run-r1" / "checkpoints" / "final.pt").exists()
    assert [n for n, _ in summary["restarts"]] == ["run", "run-r1"]


@pytest.mark.parametrize("seed", [1, 3])  # (with the score below seed 3 delivers a restart, seed 1 itself)
def test_a_finished_one_run_folder_is_adopted_as_restart_0_as_if_trained_with_restarts(tmp_path, monkeypatch, seed):
    from failmaker.evaluation.evaluate import eval_path, evaluate
    from failmaker.training.pipeline import finish_run

    monkeypatch.setattr(
        Trainer, "score_episodes", lambda self, ep: float(sum(p.detach().sum() for p in self.agent.actors.parameters()))
    )
    want = make_config(method="failmaker", seed=seed, restarts=3, **TINY)
    direct = train_run(Trainer(want, tmp_path / "a" / "run", progress=False))
    one = tmp_path / "b" / "run"
    train_run(Trainer(make_config(method="failmaker", seed=seed, restarts=1, **TINY), one, progress=False))
    evaluate(one, 8)
    curve = (one / "curve.csv").read_text()
    with pytest.raises(ConfigError, match="another configuration"):  # another knob than restarts: refused
        finish_run(make_config(method="failmaker", seed=seed, restarts=3, **{**TINY, "lr": 0.02}), one, False)
    finish_run(want, one, progress=False)
    summary = json.loads((one / "train_summary.json").read_text())
    assert summary["restarts"] == direct["restarts"] and summary["selected_restart"] == direct["selected_restart"]
    assert load_config(one).selection.restarts == 3 and (one / "curve.csv").read_text() == curve
    for name in ("run", "run-r1", "run-r2"):
        assert same(actors(tmp_path / "a" / name), actors(tmp_path / "b" / name))
    moved = direct["selected_restart"] != 0  # the own policy's evaluation describes it no more
    assert eval_path(one, 8).exists() != moved and (one / "before-restarts" / "eval").exists() == moved
    assert (seed == 3) == moved
    resumed = Trainer.resume(one, progress=False)  # latest.pt agrees with config.json
    assert resumed.episode == TINY["episodes"]
    finish_run(want, one, progress=False)  # now a finished run of want: kept as it is
    assert json.loads((one / "train_summary.json").read_text()) == summary


def test_a_grid_adopts_a_one_run_cell_and_tests_what_it_delivers(tmp_path, monkeypatch):
    from failmaker.grid.jobs import run_cells

    monkeypatch.setattr(
        Trainer,
        "score_episodes",  # seed 3: a restart wins
        lambda self, ep: float(sum(p.detach().sum() for p in self.agent.actors.parameters())),
    )
    c = Cell("failmaker", 1, 3)
    first = run_cells("particle", (c,), str(tmp_path), {**TINY, "restarts": 1}, 8)[c]
    again = run_cells("particle", (c,), str(tmp_path), {**TINY, "restarts": 2}, 8)[c]
    run = tmp_path / "particle-failmaker-n1-s3"
    assert not again.get("reused") and load_config(run).selection.restarts == 2
    assert json.loads((run / "train_summary.json").read_text())["selected_restart"] == 1
    assert first.pop("delivered")["policy"].startswith("particle-failmaker-n1-s3@")  # (the grid's, not saved)
    assert json.loads((run / "before-restarts" / "eval" / "episodes8-seed2019.json").read_text()) == first
    assert same(actors(run), actors(tmp_path / "particle-failmaker-n1-s3-r1"))
