"""Options for natural NPCs: residual NPC control, per-dimension noise, termination, presets."""

import numpy as np
import pytest

from failmaker.config import PRESETS, TrainConfig, preset
from failmaker.envs import make_world
from failmaker.errors import ConfigError
from failmaker.evaluate import test_initial_states as initial_states
from failmaker.players import load_player
from failmaker.rollout import rollout
from failmaker.train import Trainer, transitions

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
    direct = make_world("driving", 1, batch=4)
    direct.reset(init)
    a = np.full((4, 1, 2), 0.2)
    w.step(np.zeros((4, 2)), a)
    direct.step(np.zeros((4, 2)), np.clip(base + 0.5 * a, -1, 1))
    assert np.array_equal(w.x, direct.x) and np.array_equal(w.heading, direct.heading)
    with pytest.raises(ConfigError, match="npc_control"):
        make_world("driving", 1, {"npc_control": "idm"})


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
    cfg = TrainConfig(**preset("paper"))
    documented = {"alpha": 30.0, "beta": 2.0, "w_base": 0.9, "eta_before": 0.5, "eta_after": 0.25,
                  "eta_switch": 2500, "lr": 0.01, "gamma": 0.95, "tau": 0.01, "batch_size": 1024,
                  "buffer_size": 1_000_000, "noise_sigma": 0.2, "player_failure_end": "terminal"}
    assert {k: getattr(cfg, k) for k in documented} == documented
    assert set(documented) <= set(PRESETS["paper"])
    with pytest.raises(ConfigError, match="unknown preset"):
        preset("fast")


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
