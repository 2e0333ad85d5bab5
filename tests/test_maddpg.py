import numpy as np
import pytest
import torch

from failmaker.algo.maddpg import MADDPG, MADDPGConfig, StackedMLP
from failmaker.algo.reference import ReferenceMADDPG, per_agent_nets

N, OBS, X, ACT, S = 3, 7, 11, 2, 64


def random_batch(rng, n=N, s=S):
    return {
        "x": rng.normal(size=(n, s, X)),
        "a": rng.uniform(-1, 1, size=(n, s, n + 1, ACT)),
        "r": rng.normal(size=(n, s, n)),
        "x_next": rng.normal(size=(n, s, X)),
        "obs": rng.normal(size=(n, s, n, OBS)),
        "obs_next": rng.normal(size=(n, s, n, OBS)),
        "a0_next": rng.uniform(-1, 1, size=(n, s, ACT)),
        "done": (rng.uniform(size=(n, s)) < 0.2).astype(float),
    }


def make_agent(seed=0):
    return MADDPG(N, OBS, X, ACT, MADDPGConfig(hidden=(16, 16)), seed=seed, dtype=torch.float64)


def test_stacked_mlp_matches_per_agent_modules_float64():
    gen = torch.Generator().manual_seed(0)
    net = StackedMLP(N, 5, (8, 8), 3, "tanh", gen, torch.float64)
    ref = per_agent_nets(net)
    x = torch.randn(N, 10, 5, dtype=torch.float64)
    out = net(x)
    for i in range(N):
        torch.testing.assert_close(out[i], ref[i](x[i]), rtol=0, atol=1e-12)


def test_stacked_update_equals_per_agent_reference_float64():
    rng = np.random.default_rng(0)
    agent = make_agent()
    ref = ReferenceMADDPG(agent)
    for _ in range(3):
        batch = random_batch(rng)
        agent.update(batch)
        ref.update({k: torch.as_tensor(v, dtype=torch.float64) for k, v in batch.items()})
    for stacked, plain in (
        (agent.actors, ref.actors),
        (agent.critics, ref.critics),
        (agent.target_actors, ref.target_actors),
        (agent.target_critics, ref.target_critics),
    ):
        for i in range(N):
            for k, lin in enumerate(m for m in plain[i] if isinstance(m, torch.nn.Linear)):
                torch.testing.assert_close(stacked.weights[k][i].T, lin.weight, rtol=0, atol=1e-10)
                torch.testing.assert_close(stacked.biases[k][i, 0], lin.bias, rtol=0, atol=1e-10)


def test_critic_receives_the_players_action():
    agent = make_agent()
    t = agent._tensors(random_batch(np.random.default_rng(1)))
    q1 = agent.q_values(t)
    t2 = dict(t)
    t2["a"] = t["a"].clone()
    t2["a"][:, :, 0] += 0.5  # change only the player's action (slot 0)
    assert (agent.q_values(t2) - q1).abs().max() > 1e-6
    assert agent.critics.weights[0].shape[1] == X + ACT * (N + 1)


def test_target_uses_target_actors_and_players_stored_next_action():
    agent = make_agent()
    t = agent._tensors(random_batch(np.random.default_rng(2)))
    y = agent.td_target(t)
    with torch.no_grad():
        for w in agent.actors.weights:  # online actors must not matter
            w.add_(1.0)
    torch.testing.assert_close(agent.td_target(t), y)
    with torch.no_grad():
        agent.target_actors.weights[-1].add_(1.0)
    assert (agent.td_target(t) - y).abs().max() > 1e-6
    t2 = dict(t)
    t2["a0_next"] = t["a0_next"] + 0.5
    agent2 = make_agent()
    assert (agent2.td_target(t2) - agent2.td_target(t)).abs().max() > 1e-6


def test_terminal_transitions_do_not_bootstrap():
    agent = make_agent()
    t = agent._tensors(random_batch(np.random.default_rng(3)))
    t["done"] = torch.ones_like(t["done"])
    y = agent.td_target(t)
    idx = torch.arange(N)
    torch.testing.assert_close(y, t["r"][idx, :, idx])


def test_actor_gradient_reaches_only_its_own_slot():
    """Replacing NPC i's action must not touch the other agents' slots of the joint action."""
    agent = make_agent()
    t = agent._tensors(random_batch(np.random.default_rng(4)))
    new = torch.zeros(N, S, ACT, dtype=torch.float64)
    mixed = t["a"] * (1 - agent.own_slot) + new.unsqueeze(2) * agent.own_slot
    for i in range(N):
        for j in range(N + 1):
            if j == i + 1:
                assert torch.all(mixed[i, :, j] == 0)
            else:
                torch.testing.assert_close(mixed[i, :, j], t["a"][i, :, j])


@pytest.mark.parametrize("n", [1, 2])
def test_act_shapes_and_bounds(n):
    agent = MADDPG(n, OBS, X, ACT, MADDPGConfig(), seed=0)
    a = agent.act(np.random.default_rng(0).normal(size=(5, n, OBS)) * 100)
    assert a.shape == (5, n, ACT) and np.all(np.abs(a) <= 1)


def test_shared_actor_is_one_network_that_acts_on_each_npcs_own_observation():
    agent = MADDPG(N, OBS, X, ACT, MADDPGConfig(hidden=(16, 16), share_actor=True), seed=0, dtype=torch.float64)
    assert all(w.shape[0] == 1 for w in agent.actors.weights)
    obs = np.random.default_rng(5).normal(size=(4, N, OBS))
    a = agent.act(obs)
    swapped = agent.act(obs[:, ::-1].copy())  # NPCs that swap places swap actions
    np.testing.assert_allclose(swapped, a[:, ::-1], atol=1e-12)
    same = agent.act(np.repeat(obs[:, :1], N, axis=1))
    np.testing.assert_allclose(same, np.repeat(a[:, :1], N, axis=1), atol=1e-12)
