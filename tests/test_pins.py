"""The package must not change what the program does (issue 52): the pinned runs give the numbers
and checkpoint tensors main gave before the re-layout, and run folders written then still load,
evaluate, replay, regress and resume."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.pins.pinned import PINS, PINS_FILE, ROOT, run_pin

RUNS = Path(__file__).with_name("pins") / "runs"  # folders written by main at pins.json's commit
# what checkpoints no longer hold: the generator of TD3's target-policy smoothing (target_noise, a
# retired study option), which the pinned runs never drew from
GONE = ("/noise_gen",)


def _kept(digests: dict) -> dict:
    return {k: v for k, v in digests.items() if not k.endswith(GONE)}


@pytest.fixture(scope="module")
def pinned():
    return json.loads(PINS_FILE.read_text())["pins"]


@pytest.mark.slow
@pytest.mark.parametrize("name", list(PINS))
def test_pinned_run_is_identical(name, pinned, tmp_path):
    now = run_pin(name, tmp_path)
    want = pinned[name]
    assert now["evaluate"] == want["evaluate"]
    assert sorted(now["tensors"]) == sorted(want["tensors"])  # the same folders and checkpoints
    for ck, digests in want["tensors"].items():
        assert now["tensors"][ck] == _kept(digests), f"{name}: {ck} holds other tensors"


def _cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "failmaker.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True)


def _copy(name: str, tmp_path: Path) -> Path:
    run = tmp_path / name
    shutil.copytree(RUNS / name, run)
    return run


def _numbers(d: dict) -> dict:
    return {k: v for k, v in d.items() if k not in ("run", "scenarios")}


@pytest.mark.parametrize("name", ["today", "retired"])
def test_old_run_folder_evaluates_replays_and_regresses(name, tmp_path):
    run = _copy(name, tmp_path)
    shutil.rmtree(run / "eval")
    shutil.rmtree(run / "scenarios")
    res = _cli("evaluate", run, "--episodes", 100, "--json")
    assert res.returncode == 0, res.stderr
    want = json.loads((RUNS / f"{name}.evaluate.json").read_text())
    assert _numbers(json.loads(res.stdout)) == _numbers(want)
    scenarios = sorted(p for p in (run / "scenarios").glob("*.json") if p.name != "index.json")
    assert scenarios, "the pinned run's test episodes hold a failure"
    res = _cli("replay", scenarios[0])
    assert res.returncode == 0, res.stdout + res.stderr
    res = _cli("regress", run, "--player", "failmaker.players.particle:GoalSeeker")
    assert res.returncode in (0, 1) and "Traceback" not in res.stderr, res.stderr  # 1: the failure still fails


def test_finished_old_run_resumes_to_nothing_to_do(tmp_path):
    run = _copy("today", tmp_path)
    res = _cli("train", "--resume", run, "--quiet")
    assert res.returncode == 0, res.stderr
    assert "nothing to do" in res.stdout
