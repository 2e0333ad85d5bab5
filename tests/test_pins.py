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

RUNS = Path(__file__).with_name("pins") / "saved"  # run folders written by main at pins.json's commit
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
    return subprocess.run(
        [sys.executable, "-m", "failmaker.cli", *map(str, args)], cwd=cwd, capture_output=True, text=True
    )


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


def test_a_run_with_a_retired_option_cannot_be_resumed_or_retrained(tmp_path):
    run = _copy("retired", tmp_path)  # trained by main with noise_correlation 0.5 and share_actor
    (run / "checkpoints" / "final.pt").unlink()  # as if it had been killed: resuming would train on
    before = sorted(p.name for p in run.rglob("*"))
    res = _cli("train", "--resume", run, "--quiet")
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
    for name, study in (
        ("noise_correlation", "experiments/exploration-noise"),
        ("share_actor", "experiments/shared-actor"),
    ):
        assert name in res.stderr and study in res.stderr
    assert sorted(p.name for p in run.rglob("*")) == before  # nothing written
    res = _cli("train", "--twin-critics", "--out", tmp_path / "new", "--quiet")
    assert res.returncode == 2 and "experiments/td3" in res.stderr and not (tmp_path / "new").exists()
    res = _cli("sweep", "--config", "revert_below=5", "--out", tmp_path / "grid", "--quiet")
    assert res.returncode == 2 and "experiments/revert-below" in res.stderr and not (tmp_path / "grid").exists()


def test_old_run_folder_config_maps_onto_the_option_groups():
    from failmaker.training.setup import load_config

    old = json.loads((RUNS / "today" / "config.json").read_text())["train"]
    assert "alpha" in old and "algo" not in old  # the flat form main wrote before the groups
    cfg = load_config(RUNS / "today")
    assert cfg.algo.alpha == old["alpha"] and cfg.selection.every == old["select_every"]
    assert cfg.learner.hidden == tuple(old["hidden"]) and cfg.warm is None and not cfg.retired
    retired = load_config(RUNS / "retired")
    assert retired.retired == {"noise_correlation": 0.5, "share_actor": True}


def test_saved_module_paths_of_moved_modules_still_load():
    from failmaker.envs.highway.scenes import IntersectionEnv
    from failmaker.envs.pettingzoo.world import EnvPlayer
    from failmaker.envs.registry import canonical, world_spec
    from failmaker.errors import WorldError
    from failmaker.players import load_player
    from failmaker.plugins import import_target

    old = "pettingzoo:failmaker.envs.highway_pz:IntersectionEnv"  # as a highway run's config.json saved it
    assert canonical(old) == canonical("highway-intersection")
    assert world_spec(old).cls.env_class is IntersectionEnv
    assert import_target("failmaker.envs.particle:ParticleWorld", "world", WorldError).__module__.endswith(".world")
    assert isinstance(load_player("failmaker.envs.pettingzoo_world:EnvPlayer").impl, EnvPlayer)
