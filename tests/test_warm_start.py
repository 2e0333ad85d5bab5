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
from tests.helpers import full_and_crashed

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
    from failmaker.warm_start import source_candidates, source_path

    cfg = TrainConfig(method="failmaker", npcs=3, seed=1, warm_start=str(source / "n1-s{seed}"), **TINY)
    t = Trainer(cfg, None, progress=False)
    t.agent.warm_start_actors(*source_candidates(cfg, t.world, source_path(cfg))[0][1:])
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
                      confirm_episodes=0, **{**TINY, "episodes": 96})
    full, broken = full_and_crashed(cfg, tmp_path, 64)
    shutil.rmtree(tmp_path / "src")  # the checkpoint holds the started actors: the source is no longer needed
    resumed = Trainer.resume(broken, progress=False)
    resumed.train()
    assert resumed.curve == full.curve and resumed.validations == full.validations
    assert [(c["episode"], c["score"]) for c in resumed.candidates] == [(c["episode"], c["score"]) for c in full.candidates]
    assert all(torch.equal(a, b) for a, b in zip(resumed.agent.actors.parameters(), full.agent.actors.parameters()))


def test_a_confirming_warm_started_run_resumed_without_its_source_names_it_and_finishes_once_it_is_back(source,
                                                                                                         tmp_path):
    shutil.copytree(source / "n1-s0", tmp_path / "src")
    cfg = TrainConfig(method="failmaker", npcs=2, warm_start=str(tmp_path / "src"), select_every=32, select_episodes=8,
                      confirm_episodes=16, **{**TINY, "episodes": 96})
    full, broken = full_and_crashed(cfg, tmp_path, 64)
    shutil.move(tmp_path / "src", tmp_path / "away")  # the confirmation plays the source's kept policies too
    with pytest.raises(ConfigError, match="put the source back"):
        Trainer.resume(broken, progress=False).train()
    shutil.move(tmp_path / "away", tmp_path / "src")
    resumed = Trainer.resume(broken, progress=False)
    resumed.train()
    assert resumed.curve == full.curve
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


def test_n1_trains_the_one_npc_run_first_next_to_the_run_and_reuses_it(tmp_path):
    sel = dict(select_every=32, select_episodes=8)
    cfg = TrainConfig(method="failmaker", npcs=2, warm_start="n1", **sel, **TINY)
    summary = Trainer(cfg, tmp_path / "exp" / "mine", progress=False).train()
    src = tmp_path / "exp" / "particle-failmaker-n1-s0"  # where `failmaker train --npcs 1` would write it
    train = lambda c: {k: v for k, v in c.to_dict().items() if k != "world_config"}  # (saved: every world option)
    assert train(TrainConfig.from_run(src)) == train(TrainConfig(method="failmaker", npcs=1, **sel, **TINY))
    assert summary["validation_scores"][0][0] == 0  # the started policy was validated: it was warm-started
    stamp = (src / "checkpoints" / "final.pt").stat().st_mtime_ns
    Trainer(cfg, tmp_path / "exp" / "again", progress=False).train()  # a second run reuses the source
    assert (src / "checkpoints" / "final.pt").stat().st_mtime_ns == stamp
    assert (tmp_path / "exp" / "again" / "curve.csv").read_text() == (tmp_path / "exp" / "mine" / "curve.csv").read_text()
    other = TrainConfig(method="failmaker", npcs=2, warm_start="n1", alpha=5.0, **sel, **TINY)
    with pytest.raises(ConfigError, match="warm_start 'n1'.*another configuration .*alpha"):
        Trainer(other, tmp_path / "exp" / "other", progress=False).train()
    assert not (tmp_path / "exp" / "other" / "config.json").exists()
    assert (src / "checkpoints" / "final.pt").stat().st_mtime_ns == stamp  # nothing overwritten
    with pytest.raises(ConfigError, match="needs one"):
        Trainer(cfg, None, progress=False).train()


def test_driving_warm_starts_two_npcs_from_one_by_default_and_the_paper_preset_does_not():
    from failmaker.presets import preset
    from failmaker.warm_start import source_config

    d2, d1 = TrainConfig(world="driving", npcs=2), TrainConfig(world="driving", npcs=1)
    assert (d2.warm_start, d2.actor_delay, d2.actor_anchor, d2.warm_candidates, d2.warm_restarts) == ("n1", 1000, 0.1, 1, 3)
    assert (d1.warm_start, d1.actor_delay, d1.actor_anchor, d1.warm_candidates, d1.warm_restarts) == ("", 0, 0.0, 1, 1)
    assert not d2.warm_subsets and TrainConfig(world="driving", npcs=3, warm_subsets=True).warm_subsets
    assert not TrainConfig(world="driving", npcs=1, warm_subsets=True).warm_subsets  # a cold run: nothing to warm
    # one NPC: the best of three runs; N = 2 chooses among those three already (warm_restarts)
    assert (d1.restarts, d2.restarts) == (3, 1)
    assert source_config(d2).digest() == d1.digest()  # the source is the default one-NPC run
    assert source_config(d2, 1).restarts == 1 and TrainConfig(world="driving", restart=1).restarts == 1
    assert TrainConfig(world="driving", select_every=0).restarts == 1  # nothing to choose on
    paper = TrainConfig(world="driving", npcs=2, **preset("paper", "driving"))
    assert (paper.warm_start, paper.actor_delay, paper.actor_anchor, paper.warm_candidates, paper.warm_restarts) == (
        "", 0, 0.0, 1, 1)
    assert paper.restarts == 1 and TrainConfig(world="driving", npcs=1, **preset("paper", "driving")).restarts == 1
    assert not paper.warm_subsets and not TrainConfig(world="particle", npcs=3).warm_subsets
    assert not TrainConfig(world="driving", npcs=3, select_every=0).warm_subsets  # nothing to choose on
    assert TrainConfig(world="particle").restarts == 1
    assert TrainConfig(world="driving", npcs=2, select_every=0).warm_restarts == 1  # nothing to choose on
    assert TrainConfig(world="particle", npcs=3).warm_start == ""  # particle policies do not transfer
    cold = TrainConfig(world="driving", npcs=2, warm_start="")
    assert (cold.actor_delay, cold.actor_anchor) == (0, 0.0)
    mine = TrainConfig(world="driving", npcs=2, actor_anchor=0.5)  # a user's value holds for the source too
    assert mine.actor_anchor == 0.5 and source_config(mine).actor_anchor == 0.5
    # forfeit_all with one NPC is forfeit: its N = 2 run warm-starts from the default one-NPC run
    fall = TrainConfig(world="driving", npcs=2, failed_npc_credit="forfeit_all")
    assert source_config(fall).digest() == d1.digest() and fall.failed_npc_credit == "forfeit_all"
    assert TrainConfig(world="driving", npcs=1, failed_npc_credit="forfeit_all").digest() == d1.digest()
    keep = TrainConfig(world="driving", npcs=2, failed_npc_credit="keep")
    assert source_config(keep).failed_npc_credit == "keep"


def test_a_warm_start_begins_from_the_source_candidate_that_scores_best_here(tmp_path):
    """The source keeps its best validated actors; the new run plays several on its own validation
    episodes and starts from the best, the source's delivered policy first among equals."""
    from failmaker.config import WARM_CANDIDATES_KEPT

    sel = dict(select_every=32, select_episodes=8)
    src = Trainer(TrainConfig(method="failmaker", npcs=1, **sel, **{**TINY, "episodes": 160}), tmp_path / "src",
                  progress=False)
    src.train()
    kept = [c["episode"] for c in src.candidates]
    assert len(kept) == min(len(src.validations), WARM_CANDIDATES_KEPT)
    assert kept[0] == src.selected["episode"]  # best first: the delivered policy
    assert [c["score"] for c in src.candidates] == sorted((s for _, s in src.validations), reverse=True)[:len(kept)]
    cfg = TrainConfig(method="failmaker", npcs=2, warm_start=str(tmp_path / "src"), warm_candidates=3, **sel, **TINY)
    t = Trainer(cfg, tmp_path / "n2", progress=False)
    summary = t.train()
    tried = summary["warm_candidates"]
    assert [e for e, _ in tried] == [f"src@{e}" for e in kept[:3]]  # the delivered one, then the next best
    best = max(s for _, s in tried)
    assert summary["warm_started_from"] == next(e for e, s in tried if s == best)
    assert summary["validation_scores"][0] == [0, best]  # episode 0 plays the policy it started from
    one = Trainer(TrainConfig(method="failmaker", npcs=2, warm_start=str(tmp_path / "src"), **sel, **TINY),
                  tmp_path / "n2-one", progress=False).train()
    assert "warm_candidates" not in one and one["validation_scores"][0] == [0, tried[0][1]]


@pytest.mark.parametrize("change,match", [
    (dict(warm_candidates=9), "at most that many"),
    (dict(warm_candidates=2, select_every=0), "needs warm_start and select_every"),
    (dict(warm_candidates=2, warm_start=""), "needs warm_start and select_every"),
    (dict(warm_candidates=0), "warm_candidates"),
    (dict(warm_restarts=2, select_every=0), "needs warm_start 'n1' and select_every"),
    (dict(warm_restarts=2, warm_start="runs/x"), "needs warm_start 'n1' and select_every"),
    (dict(warm_subsets=True, select_every=0), "warm_subsets needs select_every"),
])
def test_bad_warm_candidates_are_named(change, match):
    with pytest.raises(ConfigError, match=match):
        TrainConfig(**{**dict(world="driving", npcs=2, select_every=250), **change})


def test_driving_without_validation_quietly_offers_the_delivered_policy_alone():
    assert TrainConfig(world="driving", npcs=2, select_every=0).warm_candidates == 1
    assert TrainConfig(world="driving", npcs=1, warm_restarts=2).warm_restarts == 1  # a source: nothing to restart


def test_a_restart_is_another_run_of_the_same_configuration_and_seed():
    base = TrainConfig(method="failmaker", seed=3)
    r1, r2 = TrainConfig(method="failmaker", seed=3, restart=1), TrainConfig(method="failmaker", seed=3, restart=2)
    assert base.stream_seed == 3 and len({base.stream_seed, r1.stream_seed, r2.stream_seed}) == 3
    assert r1.stream_seed == TrainConfig(method="failmaker", seed=3, restart=1).stream_seed  # deterministic
    assert r1.default_out().endswith("-n1-s3-r1") and base.default_out().endswith("-n1-s3")


def test_warm_npcs_starts_only_the_first_npcs_from_the_source(source):
    from failmaker.warm_start import source_candidates, source_path, start_warm

    def actors(**kw):
        cfg = TrainConfig(method="failmaker", npcs=3, seed=1, warm_start=str(source / "n1-s{seed}"), **kw, **TINY)
        t = Trainer(cfg, None, progress=False)
        cold = [p.detach().clone() for p in t.agent.actors.parameters()]
        start_warm(t, source_candidates(cfg, t.world, source_path(cfg)))
        return cold, list(t.agent.actors.parameters())

    cold, one = actors(warm_npcs=1)
    _, every = actors()
    for c, o, e in zip(cold, one, every):
        assert torch.equal(o[0], e[0])  # NPC 1 as the source
        assert torch.equal(o[1:], c[1:]) and not torch.equal(e[1:], c[1:])  # the others as a cold run
    from failmaker.warm_start import source_config
    mine = TrainConfig(world="driving", npcs=2, warm_npcs=1, warm_candidates=2)
    assert source_config(mine).digest() == TrainConfig(world="driving", npcs=1).digest()  # the same source


def test_warm_subsets_starts_the_npcs_kept_warm_that_score_best_and_the_others_cold(source):
    """Each candidate is tried with every NPC warm, then with one NPC fewer at a time while that
    scores better; the run starts from the best tried, the NPCs dropped at their cold start."""
    from failmaker.warm_start import source_candidates, source_path, start_warm

    def started(subsets, scores=None):
        cfg = TrainConfig(method="failmaker", npcs=3, seed=1, warm_start=str(source / "n1-s{seed}"), select_every=32,
                          select_episodes=8, warm_subsets=subsets, **TINY)
        t = Trainer(cfg, None, progress=False)
        cold = [p.detach().clone() for p in t.agent.actors.parameters()]
        if scores is not None:  # a validation score per set of NPCs warm (NPC j warm: its weights moved)
            def score():
                warm = tuple(j for j in range(3) if not torch.equal(t.agent.actors.weights[-1][j], cold[2][j]))
                return scores.get(warm, 0.0)
            t.validation_score = score
        start_warm(t, source_candidates(cfg, t.world, source_path(cfg)))
        return t, cold

    every, cold = started(False)
    assert [label for label, _ in every.warm_choice] == []  # one candidate, nothing else to try
    t, _ = started(True, {(0, 1, 2): 50.0, (0, 2): 60.0, (1, 2): 55.0, (2,): 70.0, (0,): 65.0, (0, 1): 80.0})
    labels = [label for label, _ in t.warm_choice]
    name = labels[0]
    assert name.startswith("n1-s1@") and labels[1:4] == [f"{name} (NPCs {s} warm)" for s in ("2 3", "1 3", "1 2")]
    assert [s for _, s in t.warm_choice][:4] == [50.0, 55.0, 60.0, 80.0]
    assert labels[4:] == [f"{name} (NPCs 2 warm)", f"{name} (NPCs 1 warm)"]  # from (0, 1): neither beats 80
    for c, w, e in zip(cold, t.agent.actors.parameters(), every.agent.actors.parameters()):
        assert torch.equal(w[:2], e[:2]) and torch.equal(w[2], c[2])  # NPCs 1, 2 as the source; NPC 3 cold
    for a, b in zip(t.agent.target_actors.parameters(), t.agent.actors.parameters()):
        assert torch.equal(a, b)
    assert t.agent.anchor_actors is not None and torch.equal(t.agent.anchor_actors.weights[-1][2], cold[2][2])
    flat, _ = started(True, {(0, 1, 2): 50.0, (1, 2): 50.0})  # no drop beats every NPC warm: all of them
    assert len(flat.warm_choice) == 4
    assert all(torch.equal(w, e) for w, e in zip(flat.agent.actors.parameters(), every.agent.actors.parameters()))


def test_a_source_with_fewer_npcs_than_the_run_but_more_than_one(source, tmp_path):
    """N = 3 from a two-NPC run: NPC j as the source's NPC j mod 2, the third NPC's features unseen."""
    from failmaker.evaluate import Run
    from failmaker.warm_start import source_candidates

    src = tmp_path / "n2"
    Trainer(TrainConfig(method="failmaker", npcs=2, **TINY), src, progress=False).train()
    cfg = TrainConfig(method="failmaker", npcs=3, warm_start=str(src), **TINY)
    t = Trainer(cfg, None, progress=False)
    t.agent.warm_start_actors(*source_candidates(cfg, t.world, src)[0][1:])
    two = Run.load(src)
    obs = np.random.default_rng(0).normal(size=(5, 3, t.world.npc_obs_dim))
    seen = obs[:, :2, :two.world.npc_obs_dim]  # NPCs 1, 2 with their first other NPC
    assert np.allclose(t.agent.act(obs)[:, :2], two.agent.act(seen), atol=1e-6)
