import numpy as np
import pytest

from failmaker.algo.buffers import PartitionedBuffer, ReplayBuffer, eta


def rows(m, tag):
    n, x, obs = 2, 3, 4
    return {"x": np.full((m, x), tag), "a": np.zeros((m, n + 1, 2)), "r": np.zeros((m, n)), "x_next": np.zeros((m, x)),
            "obs": np.zeros((m, n, obs)), "obs_next": np.zeros((m, n, obs)), "a0_next": np.zeros((m, 2)), "done": np.zeros(m)}


def test_eta_schedule_is_the_papers():
    assert eta(0) == 0.5 and eta(2499) == 0.5 and eta(2500) == 0.25


@pytest.mark.parametrize("share", [0.5, 0.25])
def test_psrbp_minibatch_proportions(share):
    buf = PartitionedBuffer(1000, 3, 2, 4)
    buf.add(rows(500, 1.0), player_failed=False)  # D+
    buf.add(rows(100, -1.0), player_failed=True)  # D-
    batch = buf.sample(np.random.default_rng(0), 1024, share)
    n_plus = int((batch["x"][:, 0] == 1.0).sum())
    assert n_plus == round(share * 1024) and len(batch["x"]) == 1024


def test_psrbp_falls_back_while_one_side_is_empty():
    buf = PartitionedBuffer(1000, 3, 2, 4)
    buf.add(rows(50, 1.0), player_failed=False)
    assert np.all(buf.sample(np.random.default_rng(0), 64, 0.25)["x"] == 1.0)
    buf2 = PartitionedBuffer(1000, 3, 2, 4)
    buf2.add(rows(50, -1.0), player_failed=True)
    assert np.all(buf2.sample(np.random.default_rng(0), 64, 0.25)["x"] == -1.0)


def test_ring_buffer_keeps_the_newest():
    buf = ReplayBuffer(10, 3, 2, 4)
    buf.add(rows(8, 1.0))
    buf.add(rows(5, 2.0))
    assert len(buf) == 10
    assert (buf.data["x"][:, 0] == 2.0).sum() == 5 and (buf.data["x"][:, 0] == 1.0).sum() == 5
    buf.add(rows(30, 3.0))
    assert np.all(buf.data["x"] == 3.0)
