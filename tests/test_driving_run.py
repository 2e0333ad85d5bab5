"""A tiny driving run end to end: train, evaluate (records with headings), replay, render."""

import subprocess
import sys

import numpy as np
import pytest

from failmaker.evaluation.evaluate import evaluate
from failmaker.evaluation.scenarios import load_scenario, replay, scenario_files
from failmaker.training.pipeline import train
from failmaker.training.setup import make_config

TINY = dict(world="driving", episodes=64, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16))


@pytest.fixture(scope="module")
def driving_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("dr") / "run"
    # the default merge and cut-in guards keep an untrained attacker from foiling the player at all
    # (0 of 200 episodes); this test needs failures to record and replay, so its NPCs drive without them
    unguarded = {"npc_merge_brake": 0.0, "npc_cut_in_brake": 0.0}
    train(
        make_config(
            method="attacker",
            npcs=2,
            warm_start="",
            restarts=1,
            failed_npc_credit="forfeit",  # (the run this test was written on; the Attacker's own default is keep)
            world_config=unguarded,
            **TINY,
        ),
        out,
        progress=False,
    )  # one cold run
    m = evaluate(out, 60)
    return out, m


def test_driving_run_evaluates_with_failure_types_and_exact_replays(driving_run):
    out, m = driving_run
    kinds = m["failure_kinds"]["player"]
    assert set(kinds) == {"rock", "offroad", "late", "npc", "npc_drove_in", "player_drove_in"}
    assert abs(kinds["npc_drove_in"] + kinds["player_drove_in"] - kinds["npc"]) < 0.02  # the split adds up
    files = scenario_files(out)
    assert len(files) == round(m["player_failure_pct"] * m["episodes"] / 100)
    assert files, "an untrained attacker should foil the player at least once in 60 episodes"
    for f in files[:5]:
        rec = load_scenario(f)
        assert rec["world"]["name"] == "driving" and len(rec["states"]["heading"]) == rec["steps"] + 1
        res = replay(rec)
        assert res.same and res.positions_equal


def test_render_driving_episode_gif_and_mp4(driving_run, tmp_path):
    import imageio.v3 as iio

    out, _ = driving_run
    gif = tmp_path / "ep.gif"
    res = subprocess.run(
        [sys.executable, "-m", "failmaker.cli", "render", str(out), "--episode", "2", "-o", str(gif)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    frames = iio.imread(gif)
    assert frames.ndim == 4 and frames.shape[0] >= 2
    assert frames.reshape(-1, 3).std(axis=0).max() > 10  # not one colour
    blue = (frames[..., 2] > 150) & (frames[..., 0] < 80)  # the player's car is drawn blue
    red = (frames[..., 0] > 180) & (frames[..., 1] < 80) & (frames[..., 2] < 80)  # NPCs red
    assert blue[0].sum() > 20 and red[0].sum() > 20
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).sum() > 0
    mp4 = tmp_path / "ep.mp4"
    res = subprocess.run(
        [sys.executable, "-m", "failmaker.cli", "render", str(out), "--episode", "2", "-o", str(mp4)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert mp4.stat().st_size > 1000


def test_a_record_from_before_npc_control_existed_replays_as_direct(tmp_path):
    """Records written before the target/own-lane defaults lack those keys: they replay as the
    raw-action, one-reference world they were recorded in, not as today's defaults."""
    out = tmp_path / "run"
    train(
        make_config(
            method="attacker", npcs=1, world_config={"npc_control": "direct", "npc_reference": "reference"}, **TINY
        ),
        out,
        progress=False,
    )
    evaluate(out, 60)
    files = scenario_files(out)
    assert files
    rec = load_scenario(files[0])
    for key in ("npc_control", "npc_reference"):
        del rec["world"]["config"][key]
    res = replay(rec)
    assert res.same and res.positions_equal
