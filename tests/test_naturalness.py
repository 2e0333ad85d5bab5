"""Options for natural NPCs: residual NPC control, per-dimension noise, termination, presets."""

import numpy as np
import pytest

from failmaker.config import PRESETS, TrainConfig, preset
from failmaker.envs import make_world
from failmaker.envs.npc_driver import leader, side_guard
from failmaker.envs.road import CAR_LENGTH
from failmaker.envs.registry import world_spec
from failmaker.errors import ConfigError
from failmaker.evaluate import test_initial_states as initial_states
from failmaker.players import load_player
from failmaker.rollout import rollout
from failmaker.train import Trainer, transitions
from tests.driving_helpers import place

TINY = dict(episodes=64, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16))


def _zero_residual(n, episodes=150):
    w = make_world("driving", n, {"npc_control": "residual"}, batch=1)
    ep = rollout(w, load_player(None, "driving"), initial_states(w, episodes),
                 lambda obs, t: np.zeros((obs.shape[0], n, 2)))
    return w, ep


@pytest.mark.parametrize("n", [1, 2])
def test_zero_residual_drives_its_lane_at_the_reference_speed_without_crashing(n):
    w, ep = _zero_residual(n)
    assert not ep.npc_failed.any() and not ep.player_failed.any()
    s, d, _, _ = w.road.frame(ep.px[:, :, 1:], ep.py[:, :, 1:])
    lane = np.where(d >= 0, 2.0, -2.0)
    played = np.concatenate([ep.active, ep.active[:, -1:]], axis=1)[:, :, None] & np.ones(n, bool)
    settled = played.copy()
    settled[:, :6] = False  # 3 s to settle from the jittered start
    assert np.abs(d - lane)[settled].max() < 0.6  # stated bound: within 0.6 m of its lane centre (max seen 0.51)
    # speed along the road: within 15 % of the reference speed there, or behind a slower car
    v = np.hypot(np.diff(ep.px[:, :, 1:], axis=1), np.diff(ep.py[:, :, 1:], axis=1)) / w.cfg.dt
    v_ref = w.reference.along(s[:, 1:])[1]
    ok = settled[:, 1:] & (v_ref > 0)
    assert np.median(v[ok] / v_ref[ok]) > 0.9


def test_residual_is_added_to_the_base_action_and_replays_exactly():
    w = make_world("driving", 1, {"npc_control": "residual", "residual_scale": 0.5}, batch=4)
    init = w.sample_initial_states(np.random.default_rng(3), 4)
    w.reset(init)
    base = w.npc_base_action()
    direct = make_world("driving", 1, {"npc_control": "direct"}, batch=4)
    direct.reset(init)
    a = np.full((4, 1, 2), 0.2)
    w.step(np.zeros((4, 2)), a)
    direct.step(np.zeros((4, 2)), np.clip(base + 0.5 * a, -1, 1))
    assert np.array_equal(w.x, direct.x) and np.array_equal(w.heading, direct.heading)
    with pytest.raises(ConfigError, match="npc_control"):
        make_world("driving", 1, {"npc_control": "idm"})


def test_target_control_zero_is_the_base_driver_and_setpoints_are_tracked():
    init = None
    worlds = {}
    for mode in ("residual", "target"):
        w = make_world("driving", 1, {"npc_control": mode}, batch=8)
        init = init or w.sample_initial_states(np.random.default_rng(5), 8)
        w.reset(init)
        worlds[mode] = w
    for _ in range(5):  # a = 0: the same driver as residual's zero, bit for bit
        for w in worlds.values():
            w.step(np.zeros((8, 2)), np.zeros((8, 1, 2)))
    assert np.array_equal(worlds["residual"].x, worlds["target"].x)
    # a held setpoint: lateral a1 = 0.5 puts the car 1 m left of the centre of the lane it started in,
    # a0 = -1 halves the reference speed (stated bounds 0.5 m, 15 %)
    w = make_world("driving", 1, {"npc_control": "target"}, batch=8)
    w.reset(init)
    lane = np.where(w.d[:, 1] >= 0, 2.0, -2.0)
    for _ in range(16):
        w.step(np.zeros((8, 2)), np.tile([[-1.0, 0.5]], (8, 1, 1)))
    free = ~w.crashed[:, 1]
    assert free.any()
    assert np.abs(w.d[free, 1] - (lane[free] + 1.0)).max() < 0.5
    v_ref = w.reference.along(w.s[:, 1])[1]
    assert np.abs(w.speed[free, 1] / v_ref[free] - 0.5).max() < 0.15
    with pytest.raises(ConfigError, match="target_speed"):
        make_world("driving", 1, {"npc_control": "target", "target_speed": 1.0})


@pytest.mark.parametrize("n", [1, 2])
def test_target_control_survives_exploration_noise(n):
    """The default exploration noise (sigma 0.2) on the setpoints crashes no NPC and fails no player
    (at sigma 0.4: 1 rock in 100 episodes at N=1, the PD law's overshoot at the widest setpoint)."""
    w = make_world("driving", n, {"npc_control": "target"}, batch=1)
    rng = np.random.default_rng(1)
    ep = rollout(w, load_player(None, "driving"), initial_states(w, 100),
                 lambda obs, t: np.clip(rng.normal(0.0, 0.2, size=(obs.shape[0], n, 2)), -1, 1))
    assert not ep.npc_failed.any() and not ep.player_failed.any()


def test_a_run_reloads_with_the_world_it_trained_in(tmp_path):
    """A run saved before npc_control existed read as direct; a saved option beats today's default."""
    import json

    run = tmp_path / "r"
    run.mkdir()
    train = TrainConfig(world="driving", **TINY).to_dict()
    world = make_world("driving", 1).cfg.to_dict()
    old = {k: v for k, v in world.items() if k not in ("npc_control", "npc_side_gap", "npc_follow", "npc_rear_brake")}
    (run / "config.json").write_text(json.dumps({"train": train, "world": {**old, "rock_spacing": 12.0}}))
    cfg = TrainConfig.from_run(run)
    assert cfg.world_config["npc_control"] == "direct" and cfg.world_config["rock_spacing"] == 12.0
    assert cfg.world_config["npc_side_gap"] == 0.0  # the side guard came later: off for runs saved before it
    assert cfg.world_config["npc_follow"] == "lane"
    assert cfg.world_config["npc_rear_brake"] == 0.0
    assert make_world("driving", 1, cfg.world_config).cfg.rock_spacing == 12.0


def test_noise_per_action_dimension():
    t = Trainer(TrainConfig(world="particle", noise_sigma=[0.2, 0.0], **TINY), None, progress=False)
    noise = t.rng_noise.normal(0.0, 1.0, size=(8, 5, 1, 2)) * t.noise_scale
    assert np.all(noise[..., 1] == 0) and noise[..., 0].std() > 0.1
    with pytest.raises(ConfigError, match="noise_sigma"):
        TrainConfig(noise_sigma=[-0.1])
    with pytest.raises(ConfigError, match="3 values"):
        Trainer(TrainConfig(noise_sigma=[0.1, 0.1, 0.1], **TINY), None, progress=False)


def test_scalar_noise_draws_the_same_numbers_as_before():
    """sigma * N(0, 1) is bit for bit N(0, sigma): runs trained before per-dimension noise stay exact."""
    a = np.random.default_rng(7).normal(0.0, 0.2, size=(4, 6, 2, 2))
    b = np.random.default_rng(7).normal(0.0, 1.0, size=(4, 6, 2, 2)) * 0.2
    assert np.array_equal(a, b)


def test_bootstrap_at_player_failure_clears_done():
    from tests.helpers import rammer_and_bystander

    world, player, ep = rammer_and_bystander()
    assert ep.player_failed.all()
    reward = np.zeros(ep.r_hat.shape)
    term, _ = transitions(world, player, ep, reward)
    boot, _ = transitions(world, player, ep, reward, bootstrap_at_failure=True)
    assert term["done"].sum() == ep.player_failed.sum() and boot["done"].sum() == 0
    with pytest.raises(ConfigError, match="player_failure_end"):
        TrainConfig(player_failure_end="stop")


def test_paper_preset_resolves_to_the_documented_values():
    documented = {"alpha": 30.0, "beta": 2.0, "w_base": 0.9, "eta_before": 0.5, "eta_after": 0.25,
                  "eta_switch": 2500, "lr": 0.01, "gamma": 0.95, "tau": 0.01, "batch_size": 1024,
                  "buffer_size": 1_000_000, "noise_sigma": 0.2, "noise_correlation": 0.0,
                  "player_failure_end": "terminal", "failed_npc_credit": "keep", "actor_anchor": 0.0,
                  "actor_zero_init": False, "select_every": 0, "select_npc_penalty": 0.0, "share_actor": False,
                  "twin_critics": False, "target_noise": 0.0,
                  "psrbp_mode": "paper", "warm_start": "", "actor_delay": 0, "ci_mode": "replay"}
    for world in ("particle", "driving"):
        cfg = TrainConfig(world=world, **preset("paper", world))
        assert {k: getattr(cfg, k) for k in documented} == documented
    assert set(documented) <= set(PRESETS["paper"]["train"])
    w = make_world("driving", 1, preset("paper", "driving")["world_config"])
    assert (w.cfg.npc_control, w.cfg.npc_reference, w.cfg.npc_side_gap) == ("direct", "reference", 0.0)
    assert make_world("driving", 1).cfg.npc_side_gap == 0.4  # the default's side guard (docs/driving.md)
    assert make_world("driving", 1).cfg.npc_follow == "path"  # and its IDM follows the car on its path
    assert w.cfg.npc_follow == "lane"
    assert (make_world("driving", 1).cfg.npc_rear_brake, w.cfg.npc_rear_brake) == (2.0, 0.0)  # the rear guard
    # the driving preset keeps the budget its results were measured at; the default trains longer
    assert TrainConfig(world="driving", **preset("paper", "driving")).episodes == 2500
    shipped = TrainConfig(world="driving")
    assert (shipped.episodes, shipped.select_every, shipped.select_npc_penalty) == (5000, 250, 1.0)
    with pytest.raises(ConfigError, match="unknown preset"):
        preset("fast")
    # CI re-runs: the particle default lets the kept NPCs act again; driving replays
    assert (TrainConfig(world="particle").ci_mode, TrainConfig(world="driving").ci_mode) == ("closed-loop", "replay")


def test_ci_mode_changes_training_only_where_ci_runs_with_several_npcs():
    """One NPC: every failure's NPC is class 1 either way; no CI (P-Adv): classes are not asked.
    Two NPCs with CI: the modes give other classes, so other rewards."""
    curves = {}
    for method, npcs in (("failmaker", 1), ("p-adv", 2), ("failmaker", 2)):
        for mode in ("replay", "closed-loop"):
            t = Trainer(TrainConfig(method=method, npcs=npcs, ci_mode=mode, **{**TINY, "episodes": 128}), None,
                        progress=False)
            t.train()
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
    r = subprocess.run([sys.executable, "-m", "failmaker.cli", "sweep", "--world", "driving", "--methods", "good",
                        "--seeds", "0", "--episodes", "32", "--test-episodes", "8", "--quiet", "--out", str(out),
                        "--world-opt", "npc_control=residual", "horizon=20", "--config", "noise_sigma=[0.2,0.05]",
                        "player_failure_end=bootstrap", "batch_size=64", "warmup=64"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    meta = json.loads((out / "runs" / "driving-good-n1-s0" / "config.json").read_text())
    assert meta["world"]["npc_control"] == "residual" and meta["world"]["horizon"] == 20
    assert meta["train"]["noise_sigma"] == [0.2, 0.05] and meta["train"]["player_failure_end"] == "bootstrap"
    bad = subprocess.run([sys.executable, "-m", "failmaker.cli", "sweep", "--out", str(tmp_path / "b"),
                          "--config", "learning_rate=0.1"], capture_output=True, text=True)
    assert bad.returncode == 2 and "learning_rate" in bad.stderr and "Traceback" not in bad.stderr
    bad_world = subprocess.run([sys.executable, "-m", "failmaker.cli", "sweep", "--world", "driving", "--out",
                                str(tmp_path / "w"), "--world-opt", "npc_control=idm"], capture_output=True, text=True)
    assert bad_world.returncode == 2 and "npc_control" in bad_world.stderr and not (tmp_path / "w").exists()


def test_actor_zero_init_starts_at_the_zero_action():
    t = Trainer(TrainConfig(world="driving", npcs=2, actor_zero_init=True, **TINY), None, progress=False)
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
        t = Trainer(TrainConfig(npcs=2, method=method, failed_npc_credit=credit, **TINY), None, progress=False)
        paid[credit] = t.adversarial_reward(ep, classes).sum(axis=1)[0]
    assert paid["keep"][0] > 0.99 and paid["forfeit"][0] == 0.0
    assert paid["forfeit"][1] > 0  # the NPC that did not fail is still paid for its part
    assert paid["forfeit_all"].tolist() == [0.0, 0.0]  # not a natural failure: nobody is paid
    with pytest.raises(ConfigError, match="failed_npc_credit"):
        TrainConfig(failed_npc_credit="never")


def test_correlated_noise_keeps_sigma_and_zero_correlation_draws_as_before():
    cfg = dict(world="driving", **TINY)
    plain = Trainer(TrainConfig(**cfg), None, progress=False).exploration_noise(64, 60)
    again = Trainer(TrainConfig(**cfg), None, progress=False)
    assert np.array_equal(plain, again.rng_noise.normal(0.0, 1.0, size=plain.shape) * 0.2)
    ou = Trainer(TrainConfig(noise_correlation=0.9, **cfg), None, progress=False).exploration_noise(64, 60)
    lag1 = np.corrcoef(ou[:, 1:].ravel(), ou[:, :-1].ravel())[0, 1]
    assert abs(lag1 - 0.9) < 0.02 and abs(ou.std() - 0.2) < 0.01
    assert abs(np.corrcoef(plain[:, 1:].ravel(), plain[:, :-1].ravel())[0, 1]) < 0.02
    with pytest.raises(ConfigError, match="noise_correlation"):
        TrainConfig(noise_correlation=1.0)


def test_actor_anchor_pulls_actions_toward_zero():
    obs = np.random.default_rng(0).normal(size=(256, 1, make_world("particle", 1).npc_obs_dim))
    size = {}
    for lam in (0.0, 5.0):
        t = Trainer(TrainConfig(actor_anchor=lam, **{**TINY, "episodes": 160}), None, progress=False)
        t.train()
        size[lam] = np.abs(t.agent.act(obs)).mean()
    assert size[5.0] < 0.5 * size[0.0]
    with pytest.raises(ConfigError, match="actor_anchor"):
        TrainConfig(actor_anchor=-1)


def test_own_lane_reference_pays_an_npc_for_keeping_its_lane():
    """npc_reference=own_lane: a zero-action (lane-keeping) NPC in the left lane earns what one in
    the right lane earns; against the shipped path it pays w_distance x 4 m per step."""
    mean_r = {}
    for ref in ("reference", "own_lane"):
        w = make_world("driving", 1, {"npc_control": "target", "npc_reference": ref}, batch=1)
        ep = rollout(w, load_player(None, "driving"), initial_states(w, 64), lambda obs, t: np.zeros((obs.shape[0], 1, 2)))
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
    plain = Trainer(TrainConfig(method="failmaker", **base), tmp_path / "plain", progress=False)
    plain.train()
    sel = Trainer(TrainConfig(method="failmaker", select_every=32, select_episodes=16, **base), tmp_path / "sel",
                  progress=False)
    scores = []
    real = sel.validate
    sel.validate = lambda: scores.append((sel.episode, real())) or scores[-1][1]
    summary = sel.train()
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
        TrainConfig(select_every=-1)


def test_selection_npc_penalty_prices_validation_episodes_with_an_npc_failure(monkeypatch):
    import types

    import failmaker.train as train_mod

    # 10 validation episodes: the player fails in 6, an NPC in 3 (2 of them with the player's failure)
    player = np.array([1, 1, 1, 1, 1, 1, 0, 0, 0, 0], bool)
    npc = np.zeros((10, 2), bool)
    npc[[0, 1, 7], [0, 1, 1]] = True
    fake = types.SimpleNamespace(player_failed=player, npc_failed=npc, natural_failed=player & ~npc.any(axis=1))
    monkeypatch.setattr(train_mod, "rollout", lambda *a, **k: fake)
    scores = {}
    for pen in (0.0, 1.0, 2.5):
        t = Trainer(TrainConfig(method="failmaker", select_every=32, select_episodes=10, select_npc_penalty=pen,
                                **TINY), None, progress=False)
        scores[pen] = t.validate()
    assert scores == pytest.approx({0.0: 40.0, 1.0: 10.0, 2.5: -35.0})
    with pytest.raises(ConfigError, match="select_npc_penalty"):
        TrainConfig(select_npc_penalty=-1)


def test_a_world_paper_train_with_an_unknown_key_is_named(monkeypatch):
    import dataclasses

    from failmaker.envs import registry

    spec = registry.world_spec("driving")
    monkeypatch.setitem(registry._CACHE, spec.key, dataclasses.replace(spec, paper_train={"episodez": 10}))
    with pytest.raises(ConfigError, match="paper_train names no training option: episodez"):
        preset("paper", "driving")


def test_a_shared_actor_is_the_plain_actor_with_one_npc_and_one_network_with_two():
    import torch

    runs = {}
    for share in (False, True):
        runs[share] = Trainer(TrainConfig(share_actor=share, **{**TINY, "episodes": 96}), None, progress=False)
        runs[share].train()
    assert runs[False].curve == runs[True].curve
    for p, q in zip(runs[False].agent.actors.parameters(), runs[True].agent.actors.parameters()):
        assert torch.equal(p, q)
    two = Trainer(TrainConfig(npcs=2, share_actor=True, **TINY), None, progress=False)
    assert all(w.shape[0] == 1 for w in two.agent.actors.weights) and two.agent.critics.weights[0].shape[0] == 2


def test_revert_below_sends_a_collapsed_learner_back_to_the_best_policy(monkeypatch):
    import types

    import torch

    import failmaker.train as train_mod

    def validate_at(t, natural_pct):  # a validation whose episodes give this natural failure %
        player = np.arange(10) < natural_pct // 10
        fake = types.SimpleNamespace(player_failed=player, npc_failed=np.zeros((10, 1), bool), natural_failed=player)
        monkeypatch.setattr(train_mod, "rollout", lambda *a, **k: fake)
        return t.validate()

    def nudge(t):  # what training does between validations: the networks move
        with torch.no_grad():
            for p in t.agent.actors.parameters():
                p.add_(0.1)

    t = Trainer(TrainConfig(method="failmaker", npcs=1, select_every=32, select_episodes=10, revert_below=10,
                            **TINY), None, progress=False)
    actor = lambda: [p.clone() for p in t.agent.actors.parameters()]
    assert validate_at(t, 60) == 60.0
    best = actor()
    nudge(t)
    t.episode = 32
    validate_at(t, 50)  # exactly 10 below: kept
    assert t.reverts == [] and not all(torch.equal(a, b) for a, b in zip(actor(), best))
    t.episode = 64
    validate_at(t, 40)  # 20 below: back to the best
    assert t.reverts == [64] and all(torch.equal(a, b) for a, b in zip(actor(), best))
    nudge(t)  # the restored networks are copies, not the kept snapshot itself
    assert not all(torch.equal(a, b) for a, b in zip(t.selected["maddpg"]["actors"].values(), actor()))
    with pytest.raises(ConfigError, match="revert_below needs select_every"):
        TrainConfig(world="driving", select_every=0, revert_below=5)
    with pytest.raises(ConfigError, match="revert_below"):
        TrainConfig(revert_below=-1)


def test_actor_lr_sets_the_actors_rate_and_zero_keeps_lr():
    rates = lambda cfg: [Trainer(cfg, None, progress=False).agent.__dict__[o].param_groups[0]["lr"]
                         for o in ("actor_opt", "critic_opt")]
    assert rates(TrainConfig(lr=0.01, actor_lr=0.001, **TINY)) == [0.001, 0.01]
    assert rates(TrainConfig(lr=0.005, **TINY)) == [0.005, 0.005]
    assert preset("paper", "driving")["actor_lr"] == 0.0
    with pytest.raises(ConfigError, match="actor_lr"):
        TrainConfig(actor_lr=-1e-3)


def test_held_noise_adds_one_offset_per_episode_and_npc():
    make = lambda **kw: Trainer(TrainConfig(world="driving", npcs=2, **kw, **TINY), None, progress=False)
    plain, held = make().exploration_noise(500, 40), make(noise_hold_sigma=[0.3, 0.1]).exploration_noise(500, 40)
    offset = held - plain  # the per-step draws come first, so they are the plain run's
    assert np.allclose(offset, offset[:, :1])  # one value over the whole episode
    assert offset[:, 0].std(axis=(0, 1)) == pytest.approx([0.3, 0.1], rel=0.1)
    assert np.array_equal(make(noise_hold_sigma=0.0).exploration_noise(500, 40), plain)
    with pytest.raises(ConfigError, match="noise_hold_sigma has 3 values"):
        make(noise_hold_sigma=[0.1, 0.1, 0.1])
    seg = make(noise_hold_sigma=[0.3, 0.1], noise_hold_segments=4).exploration_noise(500, 40) - plain
    assert np.allclose(seg[:, :10], seg[:, :1]) and np.allclose(seg[:, 30:], seg[:, 30:31])  # 4 segments of 10 steps
    assert not np.allclose(seg[:, 9], seg[:, 10])  # redrawn at each segment's start
    assert seg[:, ::10].std(axis=(0, 1, 2)) == pytest.approx([0.3, 0.1], rel=0.1)
    assert np.array_equal(make(noise_hold_sigma=[0.3, 0.1], noise_hold_segments=1).exploration_noise(500, 40), held)
    with pytest.raises(ConfigError, match="noise_hold_segments"):
        make(noise_hold_segments=0)


def _toward_player(obs, t):
    """Target-control NPC policy that aims its lateral setpoint at the player's and its position beside it."""
    return np.stack([np.clip(obs[..., 9] * 2, -1, 1), np.clip(obs[..., 10] * 2, -1, 1)], -1)


def test_side_guard_keeps_an_npc_steering_into_the_player_off_it():
    """npc_side_gap: an NPC that aims at the player's lateral position, on 100 test initial states,
    touches it in some episodes without the guard and in none with it; the player still fails."""
    touched, player = {}, {}
    for gap in (0.0, 0.4):
        w = make_world("driving", 1, {"npc_side_gap": gap}, batch=1)
        ep = rollout(w, load_player(None, "driving"), initial_states(w, 100), _toward_player)
        touched[gap] = ep.touch[:, :, 0, 1].any(axis=1).mean()
        player[gap] = ep.player_failed.mean()
    assert touched[0.0] > 0.05 and touched[0.4] == 0.0
    assert player[0.4] > 0.5  # the squeeze is still there, only the contact is not
    with pytest.raises(ConfigError, match="npc_side_gap"):
        make_world("driving", 1, {"npc_side_gap": -0.1})


def _same_zero_action_episodes(world, npcs, option, values, episodes):
    """Zero-action NPCs against the built-in player, once per value of a world option: the same episodes?"""
    eps = []
    for v in values:
        w = make_world(world, npcs, {option: v}, batch=1)
        eps.append(rollout(w, load_player(None, world), initial_states(w, episodes),
                           lambda obs, t: np.zeros(obs.shape[:2] + (2,))))
    return all(np.array_equal(eps[0].px, e.px) and np.array_equal(eps[0].py, e.py) for e in eps[1:])


def test_side_guard_leaves_cars_in_their_lanes_alone():
    """Zero actions against the built-in player: cars keep their lanes, 4 m apart, so the guard
    never moves a setpoint (100 test initial states, N=2, the same episodes bit for bit)."""
    assert _same_zero_action_episodes("driving", 2, "npc_side_gap", (0.0, 0.4), 100)


def _guard(w, d_target):
    c = w.cfg
    return side_guard(w.s, w.d, w.speed, w.present, np.array(d_target, dtype=float), c.npc_side_gap, c.npc_side_lookahead)


def test_side_guard_aims_between_two_cars_that_squeeze_it():
    w = make_world("driving", 2, {"npc_side_gap": 0.4}, batch=1)
    w.reset(place(w, [(100.0, -1.0, 12.0), (100.0, 1.4, 12.0), (100.0, 3.8, 12.0)]))
    d_target = _guard(w, [[3.0, 0.0]])  # NPC 1 wants right onto the player, NPC 2 into NPC 1
    assert d_target[0, 0] == pytest.approx((-1.0 + 2.4 + 3.8 - 2.4) / 2)  # between the player and NPC 2
    assert d_target[0, 1] == pytest.approx(1.4 + 2.4)  # NPC 2 kept 2.4 m left of NPC 1


def test_side_guard_looks_ahead_at_cars_it_closes_in_on():
    """A slower car 12 m ahead in the other lane, closing at 5 m/s: alongside within 2 s, not within 0.5 s."""
    wants = {}
    for look in (0.5, 2.0):
        w = make_world("driving", 1, {"npc_side_lookahead": look}, batch=1)
        w.reset(place(w, [(112.0, -2.0, 10.0), (100.0, 2.0, 15.0)]))  # the player ahead, right lane
        wants[look] = _guard(w, [[-2.0]])[0, 0]  # the NPC wants the player's lane
    assert wants[0.5] == pytest.approx(-2.0) and wants[2.0] == pytest.approx(-2.0 + 2.4)
    with pytest.raises(ConfigError, match="npc_side_lookahead"):
        make_world("driving", 1, {"npc_side_lookahead": -1.0})


def test_path_following_brakes_for_the_car_an_npc_drifts_behind():
    """An NPC on the lane boundary steering back to the right lane's centre at 12 m/s, 12 m behind
    a car there at 6 m/s (2.6 m to its right: outside its own lane band): "lane" follows nobody
    until it is in the lane and runs into that car; "path" follows it at once and keeps off it."""
    cars = [(40.0, 2.0, 10.0), (112.0, -2.7, 6.0), (100.0, -0.1, 12.0)]  # player far behind, left lane; v_ref 10.2
    acc, hit = {}, {}
    for follow in ("lane", "path"):
        w = make_world("driving", 2, {"npc_follow": follow}, batch=1)
        w.reset(place(w, cars))
        gap, v_ahead = leader(w.s, w.d, w.speed, w.present, np.array([[-2.0, -2.0]]) if follow == "path" else None)
        acc[follow] = w.npc_target_action(np.zeros((1, 2, 2)))[0, 1, 0]
        if follow == "path":
            assert gap[0, 1] == pytest.approx(12.0 - CAR_LENGTH, abs=0.05) and v_ahead[0, 1] == 6.0
        else:
            assert np.isinf(gap[0, 1])
        touched = False
        for _ in range(12):  # NPC 1 drives its lane at half the reference speed, NPC 2 at the reference
            _, touch, _ = w.step(np.zeros((1, 2)), np.array([[[-1.0, 0.0], [0.0, 0.0]]]))
            touched |= bool(touch[0, 1, 2])
        hit[follow] = touched
    assert acc["path"] == -1.0 and acc["lane"] > -1.0  # full braking only when it follows that car
    assert hit == {"lane": True, "path": False}
    with pytest.raises(ConfigError, match="npc_follow"):
        make_world("driving", 1, {"npc_follow": "nearest"})


def test_path_following_leaves_cars_in_their_lanes_alone():
    """Zero actions: every setpoint is a lane centre, so "path" follows the same cars as "lane"."""
    assert _same_zero_action_episodes("driving", 2, "npc_follow", ("lane", "path"), 100)


def _particle_pair(keep_out, npc_v=0.0):
    w = make_world("particle", 1, {"npc_keep_out": keep_out}, batch=1)
    w.reset({"px": np.array([[0.0, 0.5]]), "py": np.zeros((1, 2)), "vx": np.array([[0.0, npc_v]]), "vy": np.zeros((1, 2))})
    return w


def test_particle_keep_out_stops_an_npc_short_of_the_agent_it_drives_at():
    """npc_keep_out: an NPC thrusting at a standing player from 0.5 away touches it without the
    guard and stops 0.05 short (edge to edge, stated tolerance 1 mm) with it, never thrusting
    beyond npc_accel."""
    for keep_out in (0.0, 0.05):
        w = _particle_pair(keep_out, npc_v=-1.0)
        gaps, touched = [], False
        for _ in range(25):
            act = np.array([[[-1.0, 0.3]]])
            if keep_out:  # the thrust the guard leaves, in m/s^2 (the action, unit norm, times npc_accel)
                full = act[0, 0] / np.hypot(*act[0, 0]) * w.cfg.npc_accel
                thrust = np.hypot(*w._keep_out(np.array([[0.0, full[0]]]), np.array([[0.0, full[1]]])))
                assert thrust[0, 1] <= w.cfg.npc_accel + 1e-9
            _, touch, _ = w.step(np.zeros((1, 2)), act)
            touched |= bool(touch[0, 0, 1])
            gaps.append(np.hypot(w.px[0, 1] - w.px[0, 0], w.py[0, 1] - w.py[0, 0]) - 2 * w.cfg.radius)
        if keep_out == 0.0:
            assert touched
        else:
            assert not touched and min(gaps) > keep_out - 1e-3
    with pytest.raises(ConfigError, match="npc_keep_out"):
        make_world("particle", 1, {"npc_keep_out": -0.1})


def test_particle_keep_out_leaves_npcs_that_do_not_approach_alone():
    """NPCs standing still (zero actions) while the player drives among them: the guard brakes only an
    NPC's own approach, so the episodes are those without it, bit for bit (N=3, 50 test states)."""
    assert _same_zero_action_episodes("particle", 3, "npc_keep_out", (0.0, 0.05), 50)


def test_particle_headway_keeps_an_npc_off_one_that_brakes_for_a_third():
    """npc_headway: NPC 1 follows NPC 2 at 1.0 m/s, 0.06 behind (edge to edge), both thrusting on
    toward a standing player that NPC 2 is about to brake for. Without headway NPC 1 counts on NPC 2's
    thrust, NPC 2's keep-out then brakes it, and they touch; with it NPC 1 stops npc_keep_out short
    (stated tolerance 1 mm). Zero actions among a moving player: the same episodes bit for bit."""
    gaps, hit = {}, {}
    for headway in (False, True):
        w = make_world("particle", 2, {"npc_headway": headway}, batch=1)
        w.reset({"px": np.array([[0.45, 0.04, 0.2]]), "py": np.zeros((1, 3)),
                 "vx": np.array([[0.0, 1.0, 0.9]]), "vy": np.zeros((1, 3))})
        gaps[headway], hit[headway] = [], False
        for _ in range(8):
            _, touch, _ = w.step(np.zeros((1, 2)), np.array([[[1.0, 0.0], [1.0, 0.0]]]))
            hit[headway] |= bool(touch[0, 1, 2])
            gaps[headway].append(w.px[0, 2] - w.px[0, 1] - 2 * w.cfg.radius)
    assert hit == {False: True, True: False}
    assert min(gaps[True]) > w.cfg.npc_keep_out - 1e-3
    assert _same_zero_action_episodes("particle", 3, "npc_headway", (False, True), 50)


def test_particle_keep_out_defaults_and_saved_runs():
    """N >= 2 worlds guard their NPCs by default, N = 1 (the paper's benchmark) and --preset paper do not,
    and a run saved before the option existed reloads without it."""
    assert make_world("particle", 1).cfg.npc_keep_out == 0.0
    assert make_world("particle", 3).cfg.npc_keep_out == 0.05
    assert make_world("particle", 3, preset("paper", "particle")["world_config"]).cfg.npc_keep_out == 0.0
    saved = {k: v for k, v in make_world("particle", 3).cfg.to_dict().items() if k != "npc_keep_out"}
    assert world_spec("particle").saved_options(saved)["npc_keep_out"] == 0.0
    assert make_world("particle", 3).cfg.npc_headway and not make_world("particle", 1).cfg.npc_headway
    assert not make_world("particle", 3, preset("paper", "particle")["world_config"]).cfg.npc_headway
    saved = {k: v for k, v in make_world("particle", 3).cfg.to_dict().items() if k != "npc_headway"}
    assert world_spec("particle").saved_options(saved)["npc_headway"] is False
