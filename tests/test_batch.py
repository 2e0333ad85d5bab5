"""Runs trained as one batch (training/batch.py) equal the same runs trained alone (issue 54)."""

import json
from functools import partial

import pytest
import torch

import failmaker.training.agent as agent_mod
from failmaker.errors import ConfigError
from failmaker.training.batch import train_batch
from failmaker.training.restarts import restart_config
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer

TINY = dict(
    episodes=96,
    parallel_episodes=32,
    batch_size=64,
    warmup=64,
    hidden=(16, 16),
    checkpoint_every=32,
    select_every=32,
    select_episodes=16,
)


def state(t):
    """What a run learned and logged: its networks (float64), curve, validations, buffer size,
    update count and the actions it saves."""
    nets = {
        f"{name}.{k}": v.double()
        for name in ("actors", "critics", "target_actors", "target_critics")
        for k, v in getattr(t.agent, name).state_dict().items()
    }
    acts = [h[1].tolist() for h in t.history]  # the NPC actions a resume replays
    return nets, t.curve, t.validations, len(t.buffer), t.updates, acts


def assert_same(a, b, atol):
    (na, *rest_a), (nb, *rest_b) = a, b
    assert rest_a == rest_b  # the same episodes, failures, contributor classes and validation scores
    for k in na:
        torch.testing.assert_close(na[k], nb[k], rtol=0, atol=atol, msg=k)


@pytest.fixture
def float64(monkeypatch):
    monkeypatch.setattr(agent_mod, "MADDPG", partial(agent_mod.MADDPG, dtype=torch.float64))


@pytest.mark.parametrize(
    "world, npcs, over",
    [
        ("particle", 2, {}),  # CI closed-loop (the particle default), PS-RBP, AdvRA
        ("driving", 1, {"actor_anchor": 0.1, "actor_delay": 64}),  # replay CI, the anchor, critics first
    ],
)
def test_three_restarts_in_one_batch_equal_each_trained_alone_float64(float64, world, npcs, over):
    cfg = make_config(world=world, npcs=npcs, method="failmaker", seed=4, **TINY, **over)
    configs = [restart_config(cfg, k) for k in range(3)]
    alone = []
    for c in configs:
        t = Trainer(c, None, progress=False)
        train_batch([t])
        alone.append(state(t))
    together = [Trainer(c, None, progress=False) for c in configs]
    train_batch(together)
    for a, t in zip(alone, together):
        assert_same(a, state(t), atol=1e-12)
    first, second = alone[0][0]["critics.weights.0"], alone[1][0]["critics.weights.0"]
    assert (first - second).abs().max() > 1e-3  # the restarts are different runs (their own streams)


@pytest.mark.parametrize("npcs", [1, 2])
def test_a_batch_of_seeds_at_fp32_is_bitwise_each_run_alone(npcs):
    configs = [make_config(npcs=npcs, method="p-adv-psrbp", seed=s, **TINY) for s in (0, 1)]
    alone = []
    for c in configs:
        t = Trainer(c, None, progress=False)
        t.train()
        alone.append(state(t))
    together = [Trainer(c, None, progress=False) for c in configs]
    train_batch(together)
    for a, t in zip(alone, together):
        assert_same(a, state(t), atol=0)


def test_a_batch_is_deterministic_and_delivers_each_runs_best_validated_policy(tmp_path):
    cfg = make_config(npcs=1, method="failmaker", seed=2, **TINY)
    runs = []
    for rep in ("a", "b"):
        ts = [Trainer(restart_config(cfg, k), tmp_path / rep / f"r{k}", progress=False) for k in range(3)]
        summaries = train_batch(ts)
        runs.append((ts, summaries))
    (ta, sa), (tb, sb) = runs
    assert [s["selected_score"] for s in sa] == [s["selected_score"] for s in sb]
    for x, y in zip(ta, tb):
        assert_same(state(x), state(y), atol=0)
        assert x.selected["score"] == max(s for _, s in x.validations)
        assert (x.out / "checkpoints" / "latest.pt").is_file()


def test_runs_of_other_options_do_not_batch():
    a = Trainer(make_config(npcs=1, method="failmaker", seed=0, **TINY), None, progress=False)
    b = Trainer(make_config(npcs=1, method="failmaker", seed=0, **{**TINY, "lr": 0.02}), None, progress=False)
    with pytest.raises(ConfigError, match="cannot train as one batch"):
        train_batch([a, b])


@pytest.mark.parametrize("npcs", [1, 2])
def test_the_confirmation_plays_several_policies_at_once_each_as_alone(monkeypatch, npcs):
    import failmaker.training.confirm as confirm
    from failmaker.envs.rollout import rollout

    cfg = make_config(npcs=npcs, method="failmaker", seed=1, confirm_episodes=40, **TINY)
    t = Trainer(cfg, None, progress=False)
    t.train()
    policies = [c["actors"] for c in t.candidates]
    assert len(policies) >= 3
    init = confirm.confirm_initial_states(t.world, cfg)
    monkeypatch.setattr(confirm, "CONFIRM_BATCH", 80)  # two policies a rollout: chunks, and a last one alone
    together = confirm.play_policies(t, init, policies)
    alone = []
    for actors in policies:
        t.agent.actors.load_state_dict(actors)
        ep = rollout(t.world, t.player, init, lambda obs, s: t.agent.act(obs))
        alone.append(round(t.score_episodes(ep), 4))
    assert together == alone


def test_a_grid_packs_a_method_s_seeds_in_one_job_and_each_cell_is_what_it_is_alone(tmp_path):
    from failmaker.grid.jobs import Cell, job_graph, run_cells, run_grid, training_compute

    over = {**TINY, "warm_start": "n1", "restarts": 2}
    cell = lambda n, s: Cell("failmaker", n, s)
    _, jobs, deps, _ = job_graph("particle", ["failmaker"], [1, 2], [0, 1], over, workers=1)
    n1, n2 = ("cells", (cell(1, 0), cell(1, 1))), ("cells", (cell(2, 0), cell(2, 1)))
    assert jobs.index(n1) < jobs.index(n2) and n1 in deps[n2] and n2 not in deps[n2]
    assert not any(j[0] == "cell" for j in jobs)  # every cell trains in its pack
    _, apart, _, _ = job_graph("particle", ["failmaker"], [1, 2], [0, 1], over, workers=2)
    assert not any(j[0] == "cells" for j in apart)  # processes on a CPU: a job per cell, as before
    packed = run_grid("particle", ["failmaker"], [1, 2], [0, 1], tmp_path / "p", 1, over, 16, progress=False)
    for c in (cell(1, 0), cell(1, 1), cell(2, 0), cell(2, 1)):  # (each N = 1 cell before the N = 2 one it starts)
        alone = run_cells("particle", (c,), str(tmp_path / "a"), over, 16)[c]
        differ = {k for k in alone if alone[k] != packed[c].get(k)}
        assert differ <= {"run"} and alone["run"].endswith(packed[c]["run"][len(str(tmp_path / "p")) :])
        final = lambda root: torch.load(root / c.folder("particle") / "checkpoints" / "final.pt", weights_only=True)[
            "maddpg"
        ]["actors"]
        mine, theirs = final(tmp_path / "a"), final(tmp_path / "p")
        assert all(torch.equal(mine[k], theirs[k]) for k in mine)
    # the training compute counts a pack once: its batch's wall time
    total, trained = training_compute("particle", ["failmaker"], [1, 2], [0, 1], tmp_path / "p", over, 1)
    summary = lambda c: json.loads((tmp_path / "p" / c.folder("particle") / "train_summary.json").read_text())
    wall = lambda c: summary(c)["wall_time_s"]
    assert jobs == [n1, n2] and trained == 2
    assert total == pytest.approx(max(wall(c) for c in n1[1]) + max(wall(c) for c in n2[1]))
