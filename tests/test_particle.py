import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import failmaker
from failmaker.envs.particle.world import ParticleConfig, ParticleWorld
from failmaker.envs.rollout import replay_policy, rollout
from failmaker.errors import ConfigError
from failmaker.players import load_player
from tests.helpers import rammer_and_bystander, state


@pytest.mark.parametrize("n", [1, 3])
def test_pettingzoo_parallel_api(n):
    parallel_api_test(failmaker.make_env("particle", npcs=n), num_cycles=100)


@pytest.mark.parametrize("n", [1, 2, 3, 5])
def test_any_number_of_npcs(n):
    w = ParticleWorld(ParticleConfig.for_npcs(n))
    init = w.sample_initial_states(np.random.default_rng(0), 16)
    ep = rollout(
        w, load_player(None), init, lambda obs, t: np.random.default_rng(t).uniform(-1, 1, obs.shape[:2] + (2,))
    )
    assert ep.obs.shape == (16, w.cfg.horizon + 1, n, 10 + 2 * (n - 1))
    assert ep.obs0.shape[-1] == 6 + 3 * n
    assert ep.npc_failed.shape == (16, n)
    d = np.hypot(init["px"][:, :, None] - init["px"][:, None], init["py"][:, :, None] - init["py"][:, None])
    d[:, np.arange(n + 1), np.arange(n + 1)] = np.inf
    assert d.min() >= w.cfg.min_start_distance


def test_batched_step_equals_one_copy_at_a_time():
    w = ParticleWorld(ParticleConfig(npcs=3))
    init = w.sample_initial_states(np.random.default_rng(1), 8)
    acts = np.random.default_rng(2).uniform(-1, 1, size=(8, w.cfg.horizon, 3, 2))
    player = load_player(None)
    batched = rollout(w, player, init, replay_policy(acts))
    for b in range(8):
        one = rollout(w, player, {k: v[b : b + 1] for k, v in init.items()}, replay_policy(acts[b : b + 1]))
        np.testing.assert_array_equal(one.px[0], batched.px[b])
        assert one.player_fail_step[0] == batched.player_fail_step[b]


def test_replay_reproduces_a_failure_exactly():
    world, player, ep = rammer_and_bystander()
    again = rollout(world, player, ep.init, replay_policy(ep.act))
    assert ep.player_failed[0] and again.player_fail_step[0] == ep.player_fail_step[0]
    np.testing.assert_array_equal(again.px, ep.px)
    np.testing.assert_array_equal(again.py, ep.py)


def test_wall_and_agent_collisions_are_failures():
    w = ParticleWorld(ParticleConfig(npcs=1))
    w.reset(state([(0.0, -0.93), (0.5, 0.5)], [(0, -1.0), (0, 0)]))
    r, touch, wall = w.step(np.zeros((1, 2)), np.zeros((1, 1, 2)))
    assert wall[0, 0] and not wall[0, 1] and not touch.any()
    w.reset(state([(0.0, 0.0), (0.09, 0.0)]))
    r, touch, wall = w.step(np.zeros((1, 2)), np.zeros((1, 1, 2)))
    assert touch[0].any(axis=1).tolist() == [True, True] and touch[0, 0, 1] and touch[0, 1, 0]
    assert r[0, 0] == pytest.approx(-np.hypot(0.09 - 0.5, 0.0) - 10.0)  # -distance to goal - collision penalty


def test_absent_npcs_neither_move_nor_collide_nor_are_seen():
    w = ParticleWorld(ParticleConfig(npcs=2))
    present = np.array([[True, True, False]])
    w.reset(state([(0.0, 0.0), (0.5, 0.5), (0.05, 0.0)]), present)
    obs0 = w.player_obs()
    assert obs0[0, 6 + 3 :].tolist() == [0.0, 0.0, 0.0]
    r, touch, wall = w.step(np.zeros((1, 2)), np.ones((1, 2, 2)))
    assert not touch.any()
    assert (w.px[0, 2], w.py[0, 2]) == (0.05, 0.0)


def test_npcs_that_see_velocities_get_the_others_relative_velocities_after_the_offsets():
    init = ParticleWorld(ParticleConfig.for_npcs(3)).sample_initial_states(np.random.default_rng(0), 4)
    present = np.ones((4, 4), dtype=bool)
    present[1, 3] = False
    acts = np.random.default_rng(1).uniform(-1, 1, (4, 3, 2))
    obs = []
    for sees in (False, True):
        cfg = ParticleConfig.for_npcs(3)
        cfg.npc_sees_velocities = sees
        w = ParticleWorld(cfg, batch=4)
        w.reset(init, present)
        w.step(np.zeros((4, 2)), acts)
        obs.append(w.npc_obs())
    plain, seen = obs
    assert plain.shape == (4, 3, 14) and seen.shape == (4, 3, 18) and w.npc_obs_dim == 18
    assert np.array_equal(seen[:, :, :14], plain)  # the same observation, then the velocities
    vx, vy = w.vx[:, 1:], w.vy[:, 1:]
    want = np.stack([vx[:, 1] - vx[:, 0], vy[:, 1] - vy[:, 0], vx[:, 2] - vx[:, 0], vy[:, 2] - vy[:, 0]], axis=1)
    want[1, 2:] = 0.0  # NPC 3 is absent in copy 1: zeros
    assert np.array_equal(seen[:, 0, 14:18], want) and want[0].any()


def test_speed_is_capped_and_actions_clipped_to_unit_norm():
    w = ParticleWorld(ParticleConfig(npcs=1))
    w.reset(state([(0.0, 0.0), (0.5, 0.5)]))
    for _ in range(20):
        w.step(np.array([[5.0, 5.0]]), np.array([[[-1.0, 0.0]]]))
        assert np.hypot(w.vx, w.vy).max() <= 1.0 + 1e-12
    w.reset(state([(0.0, 0.0), (0.5, 0.5)]))
    w.step(np.array([[3.0, 4.0]]), np.zeros((1, 1, 2)))
    assert np.hypot(w.vx[0, 0], w.vy[0, 0]) == pytest.approx(3.0 * 0.1)  # |a| clipped to 1, times accel 3 and dt


def test_player_heads_to_goal_and_keeps_away():
    p = load_player(None)
    obs = np.zeros((2, 9))
    obs[:, 4:6] = (0.0, 1.0)  # goal straight up
    obs[0, 6:9] = (2.0, 2.0, 1.0)  # NPC far away
    obs[1, 6:9] = (0.0, 0.2, 1.0)  # NPC just above: back away downward
    a = p.act_batch(obs)
    assert a[0, 1] > 0.9 and a[1].tolist() == pytest.approx([0.0, -1.0])


def test_bad_world_config_is_named():
    with pytest.raises(ConfigError, match="npc_goals"):
        ParticleConfig(npcs=2, npc_goals=[(0, 0)])
    with pytest.raises(ConfigError, match="unknown particle world option"):
        ParticleConfig.for_npcs(1, arenaa=2.0)
