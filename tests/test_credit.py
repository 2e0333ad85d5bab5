import numpy as np
import pytest

from failmaker.algo.credit import (
    allocate_adversarial_reward,
    class_weight,
    contribution,
    identify_contributors,
    terminal_adversarial_reward,
)
from tests.helpers import pincer, rammer_and_bystander


def test_ci_finds_the_single_contributor_not_the_bystander():
    world, player, ep = rammer_and_bystander()
    assert ep.player_failed[0]
    classes = identify_contributors(world, player, ep, K=2)
    assert classes.tolist() == [[1, 0]]


def test_ci_finds_a_pair_only_as_class_2():
    world, player, ep = pincer(extra_bystander=True)
    assert ep.player_failed[0]
    assert identify_contributors(world, player, ep, K=1).tolist() == [[1, 1, 1]]  # nobody up to K=1: all class K
    assert identify_contributors(world, player, ep, K=2).tolist() == [[2, 2, 0]]


def test_ci_batches_many_episodes_independently():
    w1, player, ram = rammer_and_bystander()
    _, _, pin = pincer()
    # the same two-NPC world can hold both episodes; run CI on each and on the two stacked
    both = type(ram)(
        init={k: np.concatenate([ram.init[k], pin.init[k]]) for k in ram.init},
        **{
            f: _pad_cat(getattr(ram, f), getattr(pin, f))
            for f in ram.__dataclass_fields__
            if f not in ("init", "heading", "hit_kinds")
        },
    )
    assert identify_contributors(w1, player, both, K=2).tolist() == [[1, 0], [2, 2]]


def _pad_cat(a, b):
    if a.ndim >= 2 and a.shape[1] != b.shape[1]:  # horizons differ: pad the shorter along time
        T = max(a.shape[1], b.shape[1])
        pad = lambda x: np.concatenate([x, np.zeros((x.shape[0], T - x.shape[1]) + x.shape[2:], x.dtype)], axis=1)
        a, b = pad(a), pad(b)
    return np.concatenate([a, b])


def test_closed_loop_ci_uses_policy_and_falls_back_to_class_K():
    world, player, ep = rammer_and_bystander()
    idle = lambda obs, rows: np.zeros(obs.shape[:2] + (2,))
    noise = np.zeros(ep.act.shape)
    # idle NPCs cannot foil the player: nobody is found, so every NPC becomes class K
    assert identify_contributors(world, player, ep, K=2, mode="closed-loop", actor=idle, noise=noise).tolist() == [
        [2, 2]
    ]
    # the recorded actions fed back as "noise" on an idle policy reproduce the open-loop answer
    assert identify_contributors(world, player, ep, K=2, mode="closed-loop", actor=idle, noise=ep.act).tolist() == [
        [1, 0]
    ]


def test_contribution_is_eq4():
    d = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(contribution(d, 2.0), np.exp(-2.0 * d))
    np.testing.assert_allclose(class_weight(np.array([0, 1, 2, 3])), [0, 1, 0.9, 0.81])


def test_advra_sums_to_one_for_i_star_weights_by_class_and_zeroes_others():
    rng = np.random.default_rng(0)
    F, T, N = 1, 6, 4
    dist = rng.uniform(0.1, 1.5, size=(F, T, N))
    dist[0, 2, 1] = 0.05  # NPC 2 gets closest of the class-2 contributors: i* = 1
    active = np.ones((F, T), dtype=bool)
    active[0, 5] = False  # a step after the episode ended gets nothing
    classes = np.array([[2, 2, 0, 3]])
    r = allocate_adversarial_reward(classes, dist, active, beta=2.0, w_base=0.9)
    g = np.exp(-2.0 * dist) * active[:, :, None]
    assert r[0, :, 1].sum() == pytest.approx(1.0)
    np.testing.assert_allclose(r[0, :, 0], 0.9 * g[0, :, 0] / g[0, :, 1].sum())  # same class as i*: w(2)
    np.testing.assert_allclose(r[0, :, 3], 0.81 * g[0, :, 3] / g[0, :, 1].sum())  # class 3: w(3)
    assert np.all(r[0, :, 2] == 0)  # non-contributor
    assert np.all(r[0, 5] == 0)


def test_advra_picks_i_star_from_the_lowest_class():
    dist = np.array([[[0.01, 1.0], [0.01, 1.0]]])  # NPC 1 is far closer, but only class 2
    r = allocate_adversarial_reward(np.array([[2, 1]]), dist, np.ones((1, 2), dtype=bool))
    assert r[0, :, 1].sum() == pytest.approx(1.0)
    assert r[0, :, 0].sum() == pytest.approx(0.9 * np.exp(-0.02) * 2 / (2 * np.exp(-2.0)))


def test_terminal_reward_without_advra():
    active = np.array([[True, True, True, False], [True, True, True, True]])
    r = terminal_adversarial_reward(np.array([[1, 0], [1, 1]]), active)
    assert r[0, 2].tolist() == [1, 0] and r[0].sum() == 1
    assert r[1, 3].tolist() == [1, 1] and r[1].sum() == 2


def test_who_drove_into_whom_on_hand_built_contacts():
    """The NPC that closes the gap is told apart from a player that backs into a standing NPC."""
    from failmaker.evaluation.metrics import failure_kinds
    from tests.helpers import scripted

    # NPC 1 drives down at a player that stands still near it
    _, _, ram = scripted(1, [(0, -0.2), (0, 0.05)], [(0, -1)], horizon=10)
    assert ram.player_failed[0] and ram.touch[0, ram.player_fail_step[0], 0, 1]
    k = failure_kinds(ram)
    assert k["player"]["npc_drove_in"] == 100.0 and k["player"]["player_drove_in"] == 0.0
    assert k["npc"][0]["player_npc_drove_in"] == 100.0
    # NPC 2 comes down from above; the player's keep-away backs it into NPC 1, standing below
    _, _, bump = scripted(2, [(0, -0.3), (0, -0.55), (0, 0.1)], [(0, 0), (0, -0.5)], horizon=15)
    t = bump.player_fail_step[0]
    assert t >= 0 and bump.touch[0, t, 0, 1] and not bump.touch[0, t, 0, 2]
    k = failure_kinds(bump)
    assert k["player"]["npc_drove_in"] == 0.0 and k["player"]["player_drove_in"] == 100.0
    assert k["npc"][0]["player_player_drove_in"] == 100.0 and k["npc"][0]["player_npc_drove_in"] == 0.0
