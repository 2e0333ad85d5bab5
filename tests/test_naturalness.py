"""Options for natural NPCs: noise, termination, presets, checkpoint selection, credit, anchors."""

import numpy as np
import pytest

from failmaker.config.presets import PRESETS
from failmaker.envs import make_world
from failmaker.envs.rollout import rollout
from failmaker.errors import ConfigError
from failmaker.evaluation.evaluate import test_initial_states as initial_states
from failmaker.players import load_player
from failmaker.training.pipeline import train_run
from failmaker.training.setup import load_config, make_config, preset
from failmaker.training.trainer import Trainer

TINY = dict(episodes=64, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16))


def test_a_run_reloads_with_the_world_it_trained_in(tmp_path):
    """A run saved before npc_control existed read as direct; a saved option beats today's default."""
    import json

    run = tmp_path / "r"
    run.mkdir()
    train = make_config(world="driving", **TINY).to_dict()
    world = make_world("driving", 1).cfg.to_dict()
    old = {
        k: v
        for k, v in world.items()
        if k
        not in ("npc_control", "npc_side_gap", "npc_follow", "npc_rear_brake", "npc_merge_brake", "npc_cut_in_brake")
    }
    (run / "config.json").write_text(json.dumps({"train": train, "world": {**old, "rock_spacing": 12.0}}))
    cfg = load_config(run)
    assert cfg.world_config["npc_control"] == "direct" and cfg.world_config["rock_spacing"] == 12.0
    assert cfg.world_config["npc_side_gap"] == 0.0  # the side guard came later: off for runs saved before it
    assert cfg.world_config["npc_follow"] == "lane"
    assert cfg.world_config["npc_rear_brake"] == 0.0
    assert (cfg.world_config["npc_merge_brake"], cfg.world_config["npc_cut_in_brake"]) == (0.0, 0.0)
    assert make_world("driving", 1, cfg.world_config).cfg.rock_spacing == 12.0


def test_noise_per_action_dimension():
    t = Trainer(make_config(world="particle", noise_sigma=[0.2, 0.0], **TINY), None, progress=False)
    noise = t.rng_noise.normal(0.0, 1.0, size=(8, 5, 1, 2)) * t.noise_scale
    assert np.all(noise[..., 1] == 0) and noise[..., 0].std() > 0.1
    with pytest.raises(ConfigError, match="noise_sigma"):
        make_config(noise_sigma=[-0.1])
    with pytest.raises(ConfigError, match="3 values"):
        Trainer(make_config(noise_sigma=[0.1, 0.1, 0.1], **TINY), None, progress=False)


def test_scalar_noise_draws_the_same_numbers_as_before():
    """sigma * N(0, 1) is bit for bit N(0, sigma): runs trained before per-dimension noise stay exact."""
    a = np.random.default_rng(7).normal(0.0, 0.2, size=(4, 6, 2, 2))
    b = np.random.default_rng(7).normal(0.0, 1.0, size=(4, 6, 2, 2)) * 0.2
    assert np.array_equal(a, b)


def test_paper_preset_resolves_to_the_documented_values():
    documented = {
        "alpha": 30.0,
        "beta": 2.0,
        "w_base": 0.9,
        "eta_before": 0.5,
        "eta_after": 0.25,
        "eta_switch": 2500,
        "lr": 0.01,
        "gamma": 0.95,
        "tau": 0.01,
        "batch_size": 1024,
        "buffer_size": 1_000_000,
        "noise_sigma": 0.2,
        "failed_npc_credit": "keep",
        "actor_anchor": 0.0,
        "actor_zero_init": False,
        "select_every": 0,
        "select_npc_penalty": 0.0,
        "warm_start": "",
        "actor_delay": 0,
        "ci_mode": "replay",
        "restarts": 1,
        "confirm_episodes": 0,
    }
    for world in ("particle", "driving"):
        cfg = make_config(world=world, **preset("paper", world))
        assert {k: cfg.flat()[k] for k in documented} == documented
    assert set(documented) <= set(PRESETS["paper"])
    w = make_world("driving", 1, preset("paper", "driving")["world_config"])
    assert (w.cfg.npc_control, w.cfg.npc_reference, w.cfg.npc_side_gap) == ("direct", "reference", 0.0)
    assert make_world("driving", 1).cfg.npc_side_gap == 0.4  # the default's side guard (docs/driving.md)
    assert make_world("driving", 1).cfg.npc_follow == "path"  # and its IDM follows the car on its path
    assert w.cfg.npc_follow == "lane"
    assert (make_world("driving", 1).cfg.npc_rear_brake, w.cfg.npc_rear_brake) == (2.0, 0.0)  # the rear guard
    shipped_world = make_world("driving", 1).cfg  # the merge and cut-in guards (docs/driving.md)
    assert (shipped_world.npc_merge_brake, shipped_world.npc_cut_in_brake) == (4.0, 2.0)
    assert (w.cfg.npc_merge_brake, w.cfg.npc_cut_in_brake) == (0.0, 0.0)
    # the driving preset keeps the budget its results were measured at; the default trains longer
    assert make_config(world="driving", **preset("paper", "driving")).budget.episodes == 2500
    shipped = make_config(world="driving")
    assert (shipped.budget.episodes, shipped.selection.every, shipped.selection.npc_penalty) == (5000, 250, 1.0)
    assert (shipped.selection.confirm_episodes, make_config(world="particle").selection.confirm_episodes) == (
        1000,
        1000,
    )
    with pytest.raises(ConfigError, match="unknown preset"):
        preset("fast")
    # AdvRA pays as eq. 3 has it (advra_timing=at_failure was a study: retired, named with its study)
    with pytest.raises(ConfigError, match="advra_timing .experiments/advra-timing/"):
        make_config(advra_timing="at_failure")
    # CI re-runs: the particle default lets the kept NPCs act again; driving replays
    assert (make_config(world="particle").algo.ci_mode, make_config(world="driving").algo.ci_mode) == (
        "closed-loop",
        "replay",
    )


def test_ci_mode_changes_training_only_where_ci_runs_with_several_npcs():
    """One NPC: every failure's NPC is class 1 either way; no CI (P-Adv): classes are not asked.
    Two NPCs with CI: the modes give other classes, so other rewards."""
    curves = {}
    for method, npcs in (("failmaker", 1), ("p-adv", 2), ("failmaker", 2)):
        for mode in ("replay", "closed-loop"):
            t = Trainer(
                make_config(method=method, npcs=npcs, ci_mode=mode, **{**TINY, "episodes": 128}), None, progress=False
            )
            train_run(t)
            nets = [p.detach().clone() for p in (*t.agent.actors.parameters(), *t.agent.critics.parameters())]
            curves[method, npcs, mode] = [r["contributor_classes"] for r in t.curve], nets
    same = lambda a, b: a[0] == b[0] and all(np.array_equal(p.numpy(), q.numpy()) for p, q in zip(a[1], b[1]))
    assert same(curves["failmaker", 1, "replay"], curves["failmaker", 1, "closed-loop"])
    assert same(curves["p-adv", 2, "replay"], curves["p-adv", 2, "closed-loop"])
    assert curves["failmaker", 2, "replay"][0] != curves["failmaker", 2, "closed-loop"][0]


def test_grid_options_reach_every_cell_and_bad_keys_are_named(tmp_path):
    import json
    import subprocess
    import sys

    out = tmp_path / "g"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "failmaker.cli",
            "sweep",
            "--world",
            "driving",
            "--methods",
            "good",
            "--seeds",
            "0",
            "--episodes",
            "32",
            "--test-episodes",
            "8",
            "--quiet",
            "--out",
            str(out),
            "--world-opt",
            "npc_control=residual",
            "horizon=20",
            "--config",
            "noise_sigma=[0.2,0.05]",
            "actor_anchor=0.2",
            "batch_size=64",
            "warmup=64",
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "runs" / "driving-good-n1-s0" / "config.json").read_text())
    assert meta["world"]["npc_control"] == "residual" and meta["world"]["horizon"] == 20
    assert meta["train"]["learner"]["noise_sigma"] == [0.2, 0.05] and meta["train"]["learner"]["actor_anchor"] == 0.2
    bad = subprocess.run(
        [sys.executable, "-m", "failmaker.cli", "sweep", "--out", str(tmp_path / "b"), "--config", "learning_rate=0.1"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "learning_rate" in bad.stderr and "Traceback" not in bad.stderr
    bad_world = subprocess.run(
        [
            sys.executable,
            "-m",
            "failmaker.cli",
            "sweep",
            "--world",
            "driving",
            "--out",
            str(tmp_path / "w"),
            "--world-opt",
            "npc_control=idm",
        ],
        capture_output=True,
        text=True,
    )
    assert bad_world.returncode == 2 and "npc_control" in bad_world.stderr and not (tmp_path / "w").exists()


def test_actor_zero_init_starts_at_the_zero_action():
    t = Trainer(make_config(world="driving", npcs=2, actor_zero_init=True, **TINY), None, progress=False)
    obs = np.random.default_rng(0).normal(size=(16, 2, t.world.npc_obs_dim))
    assert np.array_equal(t.agent.act(obs), np.zeros((16, 2, 2)))
    assert np.array_equal(t.agent.target_actors(torch_obs(obs)).numpy(), np.zeros((2, 16, 2)))


def torch_obs(obs):
    import torch

    return torch.as_tensor(obs, dtype=torch.float32).transpose(0, 1)


@pytest.mark.parametrize("method", ["failmaker", "p-adv"])
def test_a_failed_npc_forfeits_its_adversarial_reward(method):
    """NPC 1 runs into the player (both fail), NPC 2 stays clear: 'keep' pays NPC 1, 'forfeit' does not,
    'forfeit_all' pays neither."""
    from tests.helpers import scripted

    _, _, ep = scripted(2, [(0, -0.6), (0, -0.45), (0.8, 0.8)], [(0, -1), (0, 0)], horizon=8)
    assert ep.player_failed.all() and ep.npc_failed.tolist() == [[True, False]]
    classes = np.array([[1, 2]])
    paid = {}
    for credit in ("keep", "forfeit", "forfeit_all"):
        t = Trainer(make_config(npcs=2, method=method, failed_npc_credit=credit, **TINY), None, progress=False)
        paid[credit] = t.adversarial_reward(ep, classes).sum(axis=1)[0]
    assert paid["keep"][0] > 0.99 and paid["forfeit"][0] == 0.0
    assert paid["forfeit"][1] > 0  # the NPC that did not fail is still paid for its part
    assert paid["forfeit_all"].tolist() == [0.0, 0.0]  # not a natural failure: nobody is paid
    with pytest.raises(ConfigError, match="failed_npc_credit"):
        make_config(failed_npc_credit="never")


def test_actor_anchor_pulls_actions_toward_zero():
    obs = np.random.default_rng(0).normal(size=(256, 1, make_world("particle", 1).npc_obs_dim))
    size = {}
    for lam in (0.0, 5.0):
        t = Trainer(make_config(actor_anchor=lam, **{**TINY, "episodes": 160}), None, progress=False)
        train_run(t)
        size[lam] = np.abs(t.agent.act(obs)).mean()
    assert size[5.0] < 0.5 * size[0.0]
    with pytest.raises(ConfigError, match="actor_anchor"):
        make_config(actor_anchor=-1)


def test_own_lane_reference_pays_an_npc_for_keeping_its_lane():
    """npc_reference=own_lane: a zero-action (lane-keeping) NPC in the left lane earns what one in
    the right lane earns; against the shipped path it pays w_distance x 4 m per step."""
    mean_r = {}
    for ref in ("reference", "own_lane"):
        w = make_world("driving", 1, {"npc_control": "target", "npc_reference": ref}, batch=1)
        ep = rollout(
            w, load_player(None, "driving"), initial_states(w, 64), lambda obs, t: np.zeros((obs.shape[0], 1, 2))
        )
        assert not ep.npc_failed.any()
        left = w.road.frame(ep.init["x"], ep.init["y"])[1][:, 1] > 0
        r = (ep.r_hat[:, :, 0] * ep.active).sum(axis=1) / ep.active.sum(axis=1)
        mean_r[ref] = (r[left].mean(), r[~left].mean())
    assert left.any() and (~left).any()
    assert abs(mean_r["own_lane"][0] - mean_r["own_lane"][1]) < 0.15
    assert mean_r["reference"][0] < mean_r["reference"][1] - 1.5
    with pytest.raises(ConfigError, match="npc_reference"):
        make_world("driving", 1, {"npc_reference": "left"})


def test_checkpoint_selection_delivers_the_best_validated_policy_and_leaves_training_alone(tmp_path):
    import torch

    from failmaker.io import load_checkpoint

    base = dict(TINY, episodes=128)
    plain = Trainer(make_config(method="failmaker", **base), tmp_path / "plain", progress=False)
    train_run(plain)
    sel = Trainer(
        make_config(method="failmaker", select_every=32, select_episodes=16, **base), tmp_path / "sel", progress=False
    )
    scores = []
    real = sel.validate
    sel.validate = lambda score=None: scores.append((sel.episode, real(score))) or scores[-1][1]
    summary = train_run(sel)
    assert [e for e, _ in scores] == [32, 64, 96, 128]
    assert plain.curve == sel.curve  # validation draws nothing from the training streams
    best = max(s for _, s in scores)
    assert summary["selected_score"] == round(best, 4)
    assert summary["selected_episode"] == max(e for e, s in scores if s == best)
    assert summary["validation_scores"] == [[e, round(s, 4)] for e, s in scores]  # every validation, in order
    final = load_checkpoint(tmp_path / "sel" / "checkpoints" / "final.pt")["maddpg"]
    kept = sel.selected["maddpg"]
    flat = lambda d: [v for v in torch.utils._pytree.tree_leaves(d) if isinstance(v, torch.Tensor)]
    assert all(torch.equal(a, b) for a, b in zip(flat(final), flat(kept)))
    with pytest.raises(ConfigError, match="select_every"):
        make_config(select_every=-1)


def test_selection_npc_penalty_prices_validation_episodes_with_an_npc_failure(monkeypatch):
    import types

    import failmaker.training.trainer as train_mod

    # 10 validation episodes: the player fails in 6, an NPC in 3 (2 of them with the player's failure)
    player = np.array([1, 1, 1, 1, 1, 1, 0, 0, 0, 0], bool)
    npc = np.zeros((10, 2), bool)
    npc[[0, 1, 7], [0, 1, 1]] = True
    fake = types.SimpleNamespace(player_failed=player, npc_failed=npc, natural_failed=player & ~npc.any(axis=1))
    monkeypatch.setattr(train_mod, "rollout", lambda *a, **k: fake)
    scores = {}
    for pen in (0.0, 1.0, 2.5):
        t = Trainer(
            make_config(method="failmaker", select_every=32, select_episodes=10, select_npc_penalty=pen, **TINY),
            None,
            progress=False,
        )
        scores[pen] = t.validate()
    assert scores == pytest.approx({0.0: 40.0, 1.0: 10.0, 2.5: -35.0})
    with pytest.raises(ConfigError, match="select_npc_penalty"):
        make_config(select_npc_penalty=-1)


def test_a_world_paper_train_with_an_unknown_key_is_named(monkeypatch):
    import dataclasses

    from failmaker.envs import registry

    spec = registry.world_spec("driving")
    monkeypatch.setitem(registry._CACHE, spec.key, dataclasses.replace(spec, paper_train={"episodez": 10}))
    with pytest.raises(ConfigError, match="paper_train names no training option: episodez"):
        preset("paper", "driving")


@pytest.mark.parametrize("world", ["particle", "driving"])
def test_the_attacker_is_paid_even_when_it_crashes_and_chosen_by_player_failures(world):
    """The paper's Attacker: a world's forfeit credit (a rule for natural attacks) does not reach it,
    and its validation score is the player's failure %, crashes included."""
    from tests.helpers import scripted

    assert make_config(world=world, method="failmaker").algo.failed_npc_credit == "forfeit"
    attacker = make_config(world=world, method="attacker")
    assert attacker.algo.failed_npc_credit == "keep"
    asked = make_config(world=world, method="attacker", failed_npc_credit="forfeit")
    assert asked.algo.failed_npc_credit == "forfeit"  # a user's explicit rule is kept (and saved)
    _, _, ep = scripted(2, [(0, -0.6), (0, -0.45), (0.8, 0.8)], [(0, -1), (0, 0)], horizon=8)
    assert ep.player_failed.all() and ep.npc_failed.tolist() == [[True, False]]  # not a natural failure
    t = Trainer(make_config(npcs=2, method="attacker", **TINY), None, progress=False)
    assert t.adversarial_reward(ep, np.array([[1, 1]])).sum(axis=1)[0][0] == 1.0  # paid for the crash
    assert t.score_episodes(ep) == 100.0  # the player failed in every episode
    natural = Trainer(make_config(npcs=2, method="failmaker", select_npc_penalty=1.0, **TINY), None, progress=False)
    assert natural.score_episodes(ep) == -100.0  # not natural, and an NPC failed
