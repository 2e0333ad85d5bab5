import copy
import json
import re
import subprocess
import sys

import numpy as np
import pytest

from failmaker.evaluation.evaluate import evaluate
from failmaker.evaluation.scenarios import (
    DivergenceError,
    ScenarioError,
    load_scenario,
    replay,
    scenario_files,
    validate,
)
from failmaker.training.pipeline import train
from failmaker.training.setup import make_config

TINY = dict(episodes=96, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16))


@pytest.fixture(scope="module")
def run_with_scenarios(tmp_path_factory):
    out = tmp_path_factory.mktemp("sc") / "run"
    train(make_config(method="p-adv", npcs=2, **TINY), out, progress=False)
    m = evaluate(out, 200)
    return out, m


def test_evaluate_writes_one_valid_record_per_failure(run_with_scenarios):
    out, m = run_with_scenarios
    files = scenario_files(out)
    assert len(files) == round(m["player_failure_pct"] * 200 / 100) > 0
    index = json.loads((out / "scenarios" / "index.json").read_text())
    assert [s["file"] for s in index["scenarios"]] == [f.name for f in files]
    for f in files:
        r = load_scenario(f)
        assert r["failure"]["step"] == r["steps"] - 1  # the player's failure ended the episode
        assert len(r["contributors"]["classes"]) == 2
        assert r["source"]["episode_index"] == int(f.stem.split("ep")[-1])


def test_replay_is_exact_for_every_record(run_with_scenarios):
    out, _ = run_with_scenarios
    for f in scenario_files(out):
        res = replay(load_scenario(f))
        assert res.same and res.positions_equal


def test_replay_cli_exit_codes(run_with_scenarios, tmp_path):
    out, _ = run_with_scenarios
    f = scenario_files(out)[0]
    ok = subprocess.run([sys.executable, "-m", "failmaker.cli", "replay", str(f)], capture_output=True, text=True)
    assert ok.returncode == 0 and "trajectory identical" in ok.stdout
    r = json.loads(f.read_text())
    r["actions"]["npcs"] = [[[0.0, 0.0] for _ in a] for a in r["actions"]["npcs"]]  # idle NPCs: a different story
    changed = tmp_path / "changed.json"
    changed.write_text(json.dumps(r))
    res = subprocess.run(
        [sys.executable, "-m", "failmaker.cli", "replay", str(changed)], capture_output=True, text=True
    )
    assert res.returncode == 1


def test_a_replay_that_drifts_names_the_first_state_that_differs(run_with_scenarios, tmp_path):
    out, _ = run_with_scenarios
    r = json.loads(scenario_files(out)[0].read_text())
    assert len(r["states"]["digest"]) == r["steps"] + 1 and r["steps"] >= 3
    bad = copy.deepcopy(r)
    bad["states"]["digest"][2] = "0" * 16  # as if the world had reported something else after step 2
    with pytest.raises(
        DivergenceError, match=r"diverged from the record at state 2 \(t = 0.2 s\) \(positions still equal"
    ):
        replay(bad)
    drift = copy.deepcopy(r)
    drift["actions"]["npcs"][1] = [[a + 1e-9 for a in npc] for npc in drift["actions"]["npcs"][1]]
    with pytest.raises(DivergenceError, match="at state 2 .*positions differ too"):
        replay(drift)  # a 1e-9 nudge of the second actions: the states after it are not bit-identical
    f = tmp_path / "drift.json"
    f.write_text(json.dumps(drift))
    res = subprocess.run([sys.executable, "-m", "failmaker.cli", "replay", str(f)], capture_output=True, text=True)
    assert res.returncode == 1 and "divergence:" in res.stderr and "state 2" in res.stderr
    old = copy.deepcopy(r)
    del old["states"]["digest"]  # a record from before digests replays by its positions
    assert replay(validate(old)).positions_equal


@pytest.mark.parametrize(
    "mutate,field",
    [
        (lambda r: r.pop("failure"), "(top level)"),
        (lambda r: r["failure"].update(step=-3), "failure.step"),
        (lambda r: r["world"].update(name="moon"), "world.name"),
        (lambda r: r["actions"]["npcs"].pop(), "actions.npcs"),
        (lambda r: r.update(schema_version=7), "schema_version"),
        (lambda r: r["contributors"].update(classes=[1]), "contributors.classes"),
    ],
)
def test_bad_records_name_the_field(run_with_scenarios, mutate, field):
    out, _ = run_with_scenarios
    r = json.loads(scenario_files(out)[0].read_text())
    bad = copy.deepcopy(r)
    mutate(bad)
    with pytest.raises(ScenarioError, match=re.escape(f"field '{field}'")):
        validate(bad)


def test_not_json_and_missing_files(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{nope")
    with pytest.raises(ScenarioError, match="not valid JSON"):
        load_scenario(p)
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "missing.json")


def test_render_writes_a_gif_whose_frames_differ(run_with_scenarios, tmp_path):
    import imageio.v3 as iio

    out, _ = run_with_scenarios
    f = scenario_files(out)[0]
    gif = tmp_path / "failure.gif"
    res = subprocess.run(
        [sys.executable, "-m", "failmaker.cli", "render", str(f), "-o", str(gif)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    frames = iio.imread(gif)
    assert frames.ndim == 4 and frames.shape[0] >= 2
    assert frames.reshape(-1, 3).std(axis=0).max() > 10  # not one colour
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).sum() > 0  # the scene moves
    ep_gif = tmp_path / "ep.gif"
    res = subprocess.run(
        [sys.executable, "-m", "failmaker.cli", "render", str(out), "--episode", "3", "-o", str(ep_gif)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 0 and ep_gif.stat().st_size > 1000
    bad = subprocess.run(
        [sys.executable, "-m", "failmaker.cli", "render", str(f), "-o", str(tmp_path / "x.avi")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert bad.returncode == 2 and ".gif or .mp4" in bad.stderr


def test_closed_loop_regress_reattacks_with_the_trained_policies(run_with_scenarios):
    from failmaker.analysis.catalog import regress

    out, _ = run_with_scenarios
    same = regress(out, "failmaker.players.particle:GoalSeeker", closed_loop_run=out)
    assert len(same) == len(scenario_files(out))
    # deterministic policies from the same initial states: every failure happens again, identically
    assert all(v.outcome == "same failure" for v in same)
