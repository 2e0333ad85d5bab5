"""confirm_episodes: the delivered policy is the best of the run's candidates on episodes of their own."""

import json

import numpy as np
import pytest
import torch

from failmaker.envs.rollout import rollout
from failmaker.errors import ConfigError
from failmaker.training.confirm import CONFIRM_STREAM, confirm_initial_states
from failmaker.training.pipeline import finish_run, run_state, train_run
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer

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


def final(run):
    return torch.load(run / "checkpoints" / "final.pt", weights_only=True)


def same(a, b):
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def summary(run):
    return json.loads((run / "train_summary.json").read_text())


@pytest.mark.parametrize(
    "kw, msg",
    [
        (dict(confirm_episodes=100, select_every=0), "confirm_episodes 100 needs select_every"),
        (dict(confirm_episodes=-1, select_every=32), "confirm_episodes"),
    ],
)
def test_a_confirmation_without_validated_policies_is_refused(kw, msg):
    with pytest.raises(ConfigError, match=msg):
        make_config(**kw)


def test_a_world_default_without_validation_quietly_confirms_nothing():
    assert make_config(world="driving", select_every=0).selection.confirm_episodes == 0
    assert make_config(world="driving").selection.confirm_episodes == 1000


def test_the_run_delivers_the_candidate_that_scores_best_on_the_confirmation_episodes(tmp_path):
    cfg = make_config(method="failmaker", seed=0, restarts=2, confirm_episodes=40, **TINY)
    t = Trainer(cfg, tmp_path / "run", progress=False)
    s = train_run(t)
    scores = s["confirm_scores"]
    names = {n.split("@")[0] for n, _, _ in scores}
    assert names == {"run", "run-r1"}  # the run's and its restart's kept policies
    assert len(scores) == len({n for n, _, _ in scores})  # each once
    best = max(c for _, _, c in scores)
    first_best = next(n for n, _, c in scores if c == best)
    assert s["confirm_score"] == best and s["confirmed"] == first_best  # ties: the validation pick (listed first)
    # played again here, the delivered actors score what the summary says on those episodes
    init = t.world.sample_initial_states(np.random.default_rng([cfg.seed, CONFIRM_STREAM]), 40)
    assert all(np.array_equal(v, confirm_initial_states(t.world, cfg)[k]) for k, v in init.items())
    from failmaker.evaluation.evaluate import Run

    run = Run.load(tmp_path / "run")
    ep = rollout(run.world, run.player, init, lambda obs, _: run.agent.act(obs))
    assert t.score_episodes(ep) == pytest.approx(best)
    # what the validation alone delivered is kept for warm starts
    ck = final(tmp_path / "run")
    assert (
        scores[0][0] == f"{('run-r' + str(ck['validated']['restart'])) if ck['validated']['restart'] else 'run'}"
        f"@{ck['validated']['episode']}"
    )


def test_a_confirmation_never_delivers_a_candidate_that_scores_lower_than_the_validation_pick(tmp_path):
    s = train_run(
        Trainer(make_config(method="p-adv", seed=2, confirm_episodes=40, **TINY), tmp_path / "run", progress=False)
    )
    pick = s["confirm_scores"][0]
    assert s["confirm_score"] >= pick[2]
    if s["confirmed"] == pick[0]:
        assert all(c <= pick[2] for _, _, c in s["confirm_scores"])
    else:
        assert s["confirm_score"] > pick[2]


@pytest.mark.parametrize("restarts", [1, 2])
def test_a_finished_run_takes_on_a_confirmation_without_training_again_and_as_if_trained_with_it(tmp_path, restarts):
    plain = make_config(method="failmaker", seed=1, restarts=restarts, confirm_episodes=0, **TINY)
    confirmed = make_config(method="failmaker", seed=1, restarts=restarts, confirm_episodes=40, **TINY)
    train_run(Trainer(plain, tmp_path / "a", progress=False))
    (tmp_path / "a" / "eval").mkdir()
    (tmp_path / "a" / "eval" / "old.json").write_text("{}")
    curve = (tmp_path / "a" / "curve.csv").read_text()
    assert run_state(confirmed, tmp_path / "a") == "adopt"
    finish_run(confirmed, tmp_path / "a", progress=False)
    assert run_state(confirmed, tmp_path / "a") == "finished"
    assert (tmp_path / "a" / "curve.csv").read_text() == curve  # nothing trained again
    train_run(Trainer(confirmed, tmp_path / "b", progress=False))
    assert same(final(tmp_path / "a")["maddpg"]["actors"], final(tmp_path / "b")["maddpg"]["actors"])
    sa, sb = summary(tmp_path / "a"), summary(tmp_path / "b")
    rename = lambda rows: [[n.replace("a", "x", 1), v, c] for n, v, c in rows]
    assert rename(sa["confirm_scores"]) == [[n.replace("b", "x", 1), v, c] for n, v, c in sb["confirm_scores"]]
    moved = (tmp_path / "a" / "before-confirm" / "eval" / "old.json").exists()
    assert moved == (sa["confirmed"] != sa["confirm_scores"][0][0])  # the old delivery's evaluations, kept aside
    # and back: asked for no confirmation, the run delivers its validation pick again
    finish_run(plain, tmp_path / "a", progress=False)
    assert "confirmed" not in summary(tmp_path / "a")
    assert "validated" not in final(tmp_path / "a")
    assert same(final(tmp_path / "a")["maddpg"]["actors"], final(tmp_path / "a")["selected"]["maddpg"]["actors"])
    train_run(Trainer(plain, tmp_path / "c", progress=False))  # (one run: the adoption loaded no policy, 2026-12-21)
    assert same(final(tmp_path / "a")["maddpg"]["actors"], final(tmp_path / "c")["maddpg"]["actors"])


def test_a_warm_start_from_a_confirmed_source_starts_from_what_its_validation_delivered(tmp_path):
    from failmaker.envs import make_world
    from failmaker.training.warm_start import source_candidates

    train_run(
        Trainer(
            make_config(method="failmaker", npcs=1, seed=0, confirm_episodes=40, **TINY),
            tmp_path / "src",
            progress=False,
        )
    )
    ck = final(tmp_path / "src")
    cfg = make_config(method="failmaker", npcs=2, seed=0, warm_start=str(tmp_path / "src"), **TINY)
    ((label, weights, _),) = source_candidates(cfg, make_world("particle", 2), tmp_path / "src")
    assert label == f"src@{ck['validated']['episode']}"
    assert torch.equal(weights[0], ck["validated"]["actors"]["weights.0"])


def test_a_warm_started_run_also_confirms_its_sources_policies(tmp_path):
    cfg = make_config(method="failmaker", npcs=2, seed=0, warm_start="n1", confirm_episodes=40, **TINY)
    s = train_run(Trainer(cfg, tmp_path / "particle-failmaker-n2-s0", progress=False))
    warm = [n for n, _, _ in s["confirm_scores"] if n.endswith("(warm start)")]
    src = final(tmp_path / "particle-failmaker-n1-s0")["candidates"]
    assert warm == [f"particle-failmaker-n1-s0@{c['episode']} (warm start)" for c in src]


def test_a_run_without_a_folder_confirms_its_own_policies():
    from failmaker.training.pipeline import train

    t = train(make_config(method="failmaker", seed=3, confirm_episodes=20, **TINY), None, progress=False)
    assert "confirm_score" in t.selected and t.validated["episode"] in [c["episode"] for c in t.candidates]


def test_the_confirmation_shows_a_bar_of_its_candidates(tmp_path, capsys):
    cfg = make_config(method="failmaker", seed=0, confirm_episodes=40, **TINY)
    s = train_run(Trainer(cfg, tmp_path / "run", progress=True))
    err = capsys.readouterr().err
    assert "confirm on 40 ep" in err
    assert f"{len(s['confirm_scores'])}/{len(s['confirm_scores'])}" in err  # one step a candidate, all played
