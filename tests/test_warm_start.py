"""Warm starts: a run's NPC actors begin as a finished run's with fewer NPCs."""

import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

from failmaker.errors import ConfigError
from failmaker.training.pipeline import train_run
from failmaker.training.setup import default_out, load_config, make_config
from failmaker.training.trainer import Trainer
from tests.helpers import full_and_crashed

TINY = dict(episodes=64, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16), checkpoint_every=32)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    """A finished particle N = 1 run (the warm start's source), seeds 0 and 1."""
    root = tmp_path_factory.mktemp("src")
    for seed in (0, 1):
        train_run(
            Trainer(make_config(method="failmaker", npcs=1, seed=seed, **TINY), root / f"n1-s{seed}", progress=False)
        )
    return root


def test_every_npc_starts_as_the_source_npc_with_the_others_unseen(source):
    from failmaker.evaluation.evaluate import Run
    from failmaker.training.warm_start import source_candidates, source_path

    cfg = make_config(method="failmaker", npcs=3, seed=1, warm_start=str(source / "n1-s{seed}"), **TINY)
    t = Trainer(cfg, None, progress=False)
    t.agent.warm_start_actors(*source_candidates(cfg, t.world, source_path(cfg))[0][1:])
    src = Run.load(source / "n1-s1")  # {seed} is this run's seed
    assert source_path(make_config(method="good", seed=4, warm_start="x/{method}-s{seed}")).as_posix() == "x/good-s4"
    obs = np.random.default_rng(0).normal(size=(7, 3, t.world.npc_obs_dim))  # whatever the other NPCs do
    own = obs[:, :, : src.world.npc_obs_dim].reshape(21, 1, -1)
    # equal up to float rounding (the zero-weight inputs change the matmul's summation order)
    assert np.allclose(t.agent.act(obs), src.agent.act(own).reshape(7, 3, -1), atol=1e-6)
    other = Run.load(source / "n1-s0")
    assert not np.allclose(t.agent.act(obs), other.agent.act(own).reshape(7, 3, -1), atol=1e-3)
    for net in (t.agent.actors, t.agent.target_actors):  # the targets start there too
        assert all(torch.equal(a, b) for a, b in zip(net.parameters(), t.agent.actors.parameters()))


def test_the_started_policy_is_validated_and_can_be_delivered(source, tmp_path):
    cfg = make_config(
        method="failmaker", npcs=2, warm_start=str(source / "n1-s0"), select_every=32, select_episodes=8, **TINY
    )
    summary = train_run(Trainer(cfg, tmp_path / "n2", progress=False))
    assert [e for e, _ in summary["validation_scores"]] == [0, 32, 64]


def test_actor_delay_trains_the_critics_only():
    def after_one_round(delay):
        t = Trainer(make_config(method="failmaker", npcs=1, actor_delay=delay, **TINY), None, progress=False)
        actors = [p.clone() for p in t.agent.actors.parameters()]
        critics = [p.clone() for p in t.agent.critics.parameters()]
        t.run_round(32)
        assert t.updates > 0
        same = lambda before, net: all(torch.equal(a, b) for a, b in zip(before, net.parameters()))
        return same(actors, t.agent.actors), same(critics, t.agent.critics)

    assert after_one_round(10**6) == (True, False)  # critics learn, actors wait
    assert after_one_round(0) == (False, False)


@pytest.mark.parametrize(
    "change,match",
    [
        (dict(npcs=1, warm_start_npcs=2), "no more than this run's 1"),
        (dict(hidden=(8, 8)), "actors are"),
        (dict(world_config={"npc_max_speed": 2.0}), "world options differ"),
        (dict(warm_start="/nonexistent/run"), "not a run folder"),
        (dict(warm_start="runs/{npcs}"), "only {seed} and {method}"),
    ],
)
def test_a_bad_source_is_named_and_writes_nothing(source, tmp_path, change, match):
    change = dict(change)
    if change.pop("warm_start_npcs", None):
        train_run(Trainer(make_config(method="failmaker", npcs=2, **TINY), tmp_path / "n2src", progress=False))
        change["warm_start"] = str(tmp_path / "n2src")
    cfg = make_config(**{**dict(method="failmaker", npcs=2, warm_start=str(source / "n1-s0"), **TINY), **change})
    with pytest.raises(ConfigError, match=match):
        train_run(Trainer(cfg, tmp_path / "out", progress=False))
    assert not (tmp_path / "out").exists()


def test_a_warm_started_run_resumes_exactly_without_its_source(source, tmp_path):
    shutil.copytree(source / "n1-s0", tmp_path / "src")
    cfg = make_config(
        method="failmaker",
        npcs=2,
        warm_start=str(tmp_path / "src"),
        select_every=32,
        select_episodes=8,
        confirm_episodes=0,
        **{**TINY, "episodes": 96},
    )
    full, broken = full_and_crashed(cfg, tmp_path, 64)
    shutil.rmtree(tmp_path / "src")  # the checkpoint holds the started actors: the source is no longer needed
    resumed = Trainer.resume(broken, progress=False)
    train_run(resumed)
    assert resumed.curve == full.curve and resumed.validations == full.validations
    assert [(c["episode"], c["score"]) for c in resumed.candidates] == [
        (c["episode"], c["score"]) for c in full.candidates
    ]
    assert all(torch.equal(a, b) for a, b in zip(resumed.agent.actors.parameters(), full.agent.actors.parameters()))


def test_a_confirming_warm_started_run_resumed_without_its_source_names_it_and_finishes_once_it_is_back(
    source, tmp_path
):
    shutil.copytree(source / "n1-s0", tmp_path / "src")
    cfg = make_config(
        method="failmaker",
        npcs=2,
        warm_start=str(tmp_path / "src"),
        select_every=32,
        select_episodes=8,
        confirm_episodes=16,
        **{**TINY, "episodes": 96},
    )
    full, broken = full_and_crashed(cfg, tmp_path, 64)
    shutil.move(tmp_path / "src", tmp_path / "away")  # the confirmation plays the source's kept policies too
    with pytest.raises(ConfigError, match="put the source back"):
        train_run(Trainer.resume(broken, progress=False))
    shutil.move(tmp_path / "away", tmp_path / "src")
    resumed = Trainer.resume(broken, progress=False)
    train_run(resumed)
    assert resumed.curve == full.curve
    assert all(torch.equal(a, b) for a, b in zip(resumed.agent.actors.parameters(), full.agent.actors.parameters()))


def test_the_cli_names_a_bad_warm_start_and_exits_2(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "failmaker.cli",
            "train",
            "--world",
            "particle",
            "--npcs",
            "2",
            "--episodes",
            "32",
            "--warm-start",
            str(tmp_path / "none"),
            "--out",
            str(tmp_path / "run"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "not a run folder" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "run").exists()


def test_actor_anchor_holds_a_warm_start_near_the_started_policy(source):
    from failmaker.algo.maddpg import MADDPG

    def drift(anchor):
        cfg = make_config(
            method="failmaker",
            npcs=2,
            warm_start=str(source / "n1-s0"),
            actor_anchor=anchor,
            select_every=0,
            **{**TINY, "episodes": 96},
        )
        t = Trainer(cfg, None, progress=False)
        train_run(t)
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


def test_n1_trains_the_one_npc_run_first_next_to_the_run_and_reuses_it(tmp_path):
    sel = dict(select_every=32, select_episodes=8)
    cfg = make_config(method="failmaker", npcs=2, warm_start="n1", **sel, **TINY)
    summary = train_run(Trainer(cfg, tmp_path / "exp" / "mine", progress=False))
    src = tmp_path / "exp" / "particle-failmaker-n1-s0"  # where `failmaker train --npcs 1` would write it
    train = lambda c: {k: v for k, v in c.to_dict().items() if k != "world_config"}  # (saved: every world option)
    assert train(load_config(src)) == train(make_config(method="failmaker", npcs=1, **sel, **TINY))
    assert summary["validation_scores"][0][0] == 0  # the started policy was validated: it was warm-started
    stamp = (src / "checkpoints" / "final.pt").stat().st_mtime_ns
    train_run(Trainer(cfg, tmp_path / "exp" / "again", progress=False))  # a second run reuses the source
    assert (src / "checkpoints" / "final.pt").stat().st_mtime_ns == stamp
    assert (tmp_path / "exp" / "again" / "curve.csv").read_text() == (
        tmp_path / "exp" / "mine" / "curve.csv"
    ).read_text()
    other = make_config(method="failmaker", npcs=2, warm_start="n1", alpha=5.0, **sel, **TINY)
    with pytest.raises(ConfigError, match="warm_start 'n1'.*another configuration .*alpha"):
        train_run(Trainer(other, tmp_path / "exp" / "other", progress=False))
    assert not (tmp_path / "exp" / "other" / "config.json").exists()
    assert (src / "checkpoints" / "final.pt").stat().st_mtime_ns == stamp  # nothing overwritten
    with pytest.raises(ConfigError, match="needs one"):
        train_run(Trainer(cfg, None, progress=False))


def test_driving_warm_starts_two_npcs_from_one_by_default_and_the_paper_preset_does_not():
    from failmaker.training.setup import preset
    from failmaker.training.warm_start import source_config

    d2, d1 = make_config(world="driving", npcs=2), make_config(world="driving", npcs=1)
    assert (d2.warm.source, d2.learner.actor_delay, d2.learner.actor_anchor, d2.warm.restarts) == ("n1", 1000, 0.1, 3)
    assert (d1.warm, d1.learner.actor_delay, d1.learner.actor_anchor) == (None, 0, 0.0)  # no warm-start knobs
    # one NPC: the best of three runs; N = 2 chooses among those three already (warm_restarts)
    assert (d1.selection.restarts, d2.selection.restarts) == (3, 1)
    assert source_config(d2).digest() == d1.digest()  # the source is the default one-NPC run
    assert (
        source_config(d2, 1).selection.restarts == 1 and make_config(world="driving", restart=1).selection.restarts == 1
    )
    assert make_config(world="driving", select_every=0).selection.restarts == 1  # nothing to choose on
    paper = make_config(world="driving", npcs=2, **preset("paper", "driving"))
    assert (paper.warm, paper.learner.actor_delay, paper.learner.actor_anchor) == (None, 0, 0.0)
    assert (
        paper.selection.restarts == 1
        and make_config(world="driving", npcs=1, **preset("paper", "driving")).selection.restarts == 1
    )
    assert make_config(world="particle").selection.restarts == 1
    assert make_config(world="driving", npcs=2, select_every=0).warm.restarts == 1  # nothing to choose on
    assert make_config(world="particle", npcs=3).warm is None  # particle policies do not transfer
    cold = make_config(world="driving", npcs=2, warm_start="")
    assert (cold.learner.actor_delay, cold.learner.actor_anchor) == (0, 0.0)
    mine = make_config(world="driving", npcs=2, actor_anchor=0.5)  # a user's value holds for the source too
    assert mine.learner.actor_anchor == 0.5 and source_config(mine).learner.actor_anchor == 0.5
    # forfeit_all with one NPC is forfeit: its N = 2 run warm-starts from the default one-NPC run
    fall = make_config(world="driving", npcs=2, failed_npc_credit="forfeit_all")
    assert source_config(fall).digest() == d1.digest() and fall.algo.failed_npc_credit == "forfeit_all"
    assert make_config(world="driving", npcs=1, failed_npc_credit="forfeit_all").digest() == d1.digest()
    keep = make_config(world="driving", npcs=2, failed_npc_credit="keep")
    assert source_config(keep).algo.failed_npc_credit == "keep"


def test_a_warm_start_begins_from_the_source_candidate_that_scores_best_here(tmp_path):
    """The source keeps its best validated actors; the new run plays several on its own validation
    episodes and starts from the best, the source's delivered policy first among equals."""
    from failmaker.config.options import WARM_CANDIDATES_KEPT

    sel = dict(select_every=32, select_episodes=8)
    src = Trainer(
        make_config(method="failmaker", npcs=1, **sel, **{**TINY, "episodes": 160}), tmp_path / "src", progress=False
    )
    train_run(src)
    kept = [c["episode"] for c in src.candidates]
    assert len(kept) == min(len(src.validations), WARM_CANDIDATES_KEPT)
    assert kept[0] == src.selected["episode"]  # best first: the delivered policy
    assert [c["score"] for c in src.candidates] == sorted((s for _, s in src.validations), reverse=True)[: len(kept)]
    one = train_run(
        Trainer(
            make_config(method="failmaker", npcs=2, warm_start=str(tmp_path / "src"), **sel, **TINY),
            tmp_path / "n2-one",
            progress=False,
        )
    )
    assert "warm_candidates" not in one  # one source, one candidate: its delivered policy
    assert one["validation_scores"][0][0] == 0  # episode 0 plays the policy it started from


@pytest.mark.parametrize(
    "change,match",
    [
        (dict(warm_restarts=2, select_every=0), "needs warm_start 'n1' and select_every"),
        (dict(warm_restarts=2, warm_start="runs/x"), "needs warm_start 'n1' and select_every"),
        (dict(warm_restarts=2, warm_start=""), "needs warm_start 'n1' and select_every"),  # no warm knobs without one
        (dict(warm_restarts=0), "warm_restarts"),
        (dict(warm_candidates=2), "experiments/warm-start-choices"),  # a retired study option names its study
    ],
)
def test_bad_warm_candidates_are_named(change, match):
    with pytest.raises(ConfigError, match=match):
        make_config(**{**dict(world="driving", npcs=2, select_every=250), **change})


def test_driving_without_validation_quietly_offers_the_delivered_policy_alone():
    assert make_config(world="driving", npcs=1, warm_restarts=2).warm is None  # a source: nothing to restart


def test_a_restart_is_another_run_of_the_same_configuration_and_seed():
    base = make_config(method="failmaker", seed=3)
    r1, r2 = make_config(method="failmaker", seed=3, restart=1), make_config(method="failmaker", seed=3, restart=2)
    assert base.stream_seed == 3 and len({base.stream_seed, r1.stream_seed, r2.stream_seed}) == 3
    assert r1.stream_seed == make_config(method="failmaker", seed=3, restart=1).stream_seed  # deterministic
    assert str(default_out(r1)).endswith("-n1-s3-r1") and str(default_out(base)).endswith("-n1-s3")


def test_a_source_with_fewer_npcs_than_the_run_but_more_than_one(source, tmp_path):
    """N = 3 from a two-NPC run: NPC j as the source's NPC j mod 2, the third NPC's features unseen."""
    from failmaker.evaluation.evaluate import Run
    from failmaker.training.warm_start import source_candidates

    src = tmp_path / "n2"
    train_run(Trainer(make_config(method="failmaker", npcs=2, **TINY), src, progress=False))
    cfg = make_config(method="failmaker", npcs=3, warm_start=str(src), **TINY)
    t = Trainer(cfg, None, progress=False)
    t.agent.warm_start_actors(*source_candidates(cfg, t.world, src)[0][1:])
    two = Run.load(src)
    obs = np.random.default_rng(0).normal(size=(5, 3, t.world.npc_obs_dim))
    seen = obs[:, :2, : two.world.npc_obs_dim]  # NPCs 1, 2 with their first other NPC
    assert np.allclose(t.agent.act(obs)[:, :2], two.agent.act(seen), atol=1e-6)
