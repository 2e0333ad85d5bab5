"""Warm starts: a run's NPC actors begin as a finished run's with fewer NPCs."""

import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

from failmaker.config import TrainConfig
from failmaker.errors import ConfigError
from failmaker.train import Trainer
from tests.helpers import crash_at

TINY = dict(episodes=64, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16), checkpoint_every=32)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A finished particle N = 1 run (the warm start's source), seeds 0 and 1."""
    root = tmp_path_factory.mktemp("src")
    for seed in (0, 1):
        Trainer(TrainConfig(method="failmaker", npcs=1, seed=seed, **TINY), root / f"n1-s{seed}", progress=False).train()
    return root


def test_every_npc_starts_as_the_source_npc_with_the_others_unseen(source):
    from failmaker.evaluate import Run
    from failmaker.warm_start import source_actors, source_path

    cfg = TrainConfig(method="failmaker", npcs=3, seed=1, warm_start=str(source / "n1-s{seed}"), **TINY)
    t = Trainer(cfg, None, progress=False)
    t.agent.warm_start_actors(*source_actors(cfg, t.world))
    src = Run.load(source / "n1-s1")  # {seed} is this run's seed
    assert source_path(TrainConfig(method="good", seed=4, warm_start="x/{method}-s{seed}")).as_posix() == "x/good-s4"
    obs = np.random.default_rng(0).normal(size=(7, 3, t.world.npc_obs_dim))  # whatever the other NPCs do
    own = obs[:, :, :src.world.npc_obs_dim].reshape(21, 1, -1)
    # equal up to float rounding (the zero-weight inputs change the matmul's summation order)
    assert np.allclose(t.agent.act(obs), src.agent.act(own).reshape(7, 3, -1), atol=1e-6)
    other = Run.load(source / "n1-s0")
    assert not np.allclose(t.agent.act(obs), other.agent.act(own).reshape(7, 3, -1), atol=1e-3)
    for net in (t.agent.actors, t.agent.target_actors):  # the targets start there too
        assert all(torch.equal(a, b) for a, b in zip(net.parameters(), t.agent.actors.parameters()))


def test_the_started_policy_is_validated_and_can_be_delivered(source, tmp_path):
    cfg = TrainConfig(method="failmaker", npcs=2, warm_start=str(source / "n1-s0"), select_every=32, select_episodes=8,
                      **TINY)
    summary = Trainer(cfg, tmp_path / "n2", progress=False).train()
    assert [e for e, _ in summary["validation_scores"]] == [0, 32, 64]


def test_actor_delay_trains_the_critics_only():
    def after_one_round(delay):
        t = Trainer(TrainConfig(method="failmaker", npcs=1, actor_delay=delay, **TINY), None, progress=False)
        actors = [p.clone() for p in t.agent.actors.parameters()]
        critics = [p.clone() for p in t.agent.critics.parameters()]
        t.run_round(32)
        assert t.updates > 0
        same = lambda before, net: all(torch.equal(a, b) for a, b in zip(before, net.parameters()))
        return same(actors, t.agent.actors), same(critics, t.agent.critics)

    assert after_one_round(10**6) == (True, False)  # critics learn, actors wait
    assert after_one_round(0) == (False, False)


@pytest.mark.parametrize("change,match", [
    (dict(npcs=1, warm_start_npcs=2), "no more than this run's 1"),
    (dict(hidden=(8, 8)), "actors are"),
    (dict(world_config={"npc_max_speed": 2.0}), "world options differ"),
    (dict(warm_start="/nonexistent/run"), "not a run folder"),
    (dict(warm_start="runs/{npcs}"), "only {seed} and {method}"),
])
def test_a_bad_source_is_named_and_writes_nothing(source, tmp_path, change, match):
    change = dict(change)
    if change.pop("warm_start_npcs", None):
        Trainer(TrainConfig(method="failmaker", npcs=2, **TINY), tmp_path / "n2src", progress=False).train()
        change["warm_start"] = str(tmp_path / "n2src")
    cfg = TrainConfig(**{**dict(method="failmaker", npcs=2, warm_start=str(source / "n1-s0"), **TINY), **change})
    with pytest.raises(ConfigError, match=match):
        Trainer(cfg, tmp_path / "out", progress=False).train()
    assert not (tmp_path / "out").exists()


def test_a_warm_started_run_resumes_exactly_without_its_source(source, tmp_path):
    shutil.copytree(source / "n1-s0", tmp_path / "src")
    cfg = TrainConfig(method="failmaker", npcs=2, warm_start=str(tmp_path / "src"), select_every=32, select_episodes=8,
                      **{**TINY, "episodes": 96})
    full = Trainer(cfg, tmp_path / "full", progress=False)
    full.train()
    broken = Trainer(cfg, tmp_path / "broken", progress=False)
    crash_at(broken, 64)
    with pytest.raises(KeyboardInterrupt):
        broken.train()
    shutil.rmtree(tmp_path / "src")  # the checkpoint holds the started actors: the source is no longer needed
    resumed = Trainer.resume(tmp_path / "broken", progress=False)
    resumed.train()
    assert resumed.curve == full.curve and resumed.validations == full.validations
    assert all(torch.equal(a, b) for a, b in zip(resumed.agent.actors.parameters(), full.agent.actors.parameters()))


def test_the_cli_names_a_bad_warm_start_and_exits_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "failmaker.cli", "train", "--world", "particle", "--npcs", "2",
                        "--episodes", "32", "--warm-start", str(tmp_path / "none"), "--out", str(tmp_path / "run")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "not a run folder" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "run").exists()


def test_actor_anchor_holds_a_warm_start_near_the_started_policy(source):
    from failmaker.algo.maddpg import MADDPG


    def drift(anchor):
        cfg = TrainConfig(method="failmaker", npcs=2, warm_start=str(source / "n1-s0"), actor_anchor=anchor, select_every=0,
                          **{**TINY, "episodes": 96})
        t = Trainer(cfg, None, progress=False)
        t.train()
        sd = t.agent.state_dict()
        assert "anchor_actors" in sd  # kept in checkpoints: a resumed run pulls toward the same policy
        again = MADDPG(2, t.world.npc_obs_dim, t.world.state_dim, t.world.action_dim, t.agent.cfg)
        again.load_state_dict(sd)
        o = np.random.default_rng(1).normal(size=(50, 2, t.world.npc_obs_dim))
        start = again.anchor_actors
        with torch.no_grad():
            a0 = again._policy(start, torch.as_tensor(o, dtype=torch.float32).transpose(0, 1)).transpose(0, 1).numpy()
        return np.abs(t.agent.act(o) - a0).mean()

    assert drift(100.0) < 0.5 * drift(0.0)
