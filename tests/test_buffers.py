import inspect

import numpy as np
import pytest

from failmaker.algo.buffers import BaseBuffer, PartitionedBuffer, ReplayBuffer, eta


def rows(m, tag):
    n, x, obs = 2, 3, 4
    return {
        "x": np.full((m, x), tag),
        "a": np.zeros((m, n + 1, 2)),
        "r": np.zeros((m, n)),
        "x_next": np.zeros((m, x)),
        "obs": np.zeros((m, n, obs)),
        "obs_next": np.zeros((m, n, obs)),
        "a0_next": np.zeros((m, 2)),
        "done": np.zeros(m),
    }


def test_eta_schedule_is_the_papers():
    assert eta(0) == 0.5 and eta(2499) == 0.5 and eta(2500) == 0.25


@pytest.mark.parametrize("share", [0.5, 0.25])
def test_psrbp_minibatch_proportions(share):
    buf = PartitionedBuffer(1000, 3, 2, 4, share_plus=lambda e: share)
    buf.add(rows(500, 1.0), failed=False)  # D+
    buf.add(rows(100, -1.0), failed=True)  # D-
    batch = buf.sample(np.random.default_rng(0), 1024)
    n_plus = int((batch["x"][:, 0] == 1.0).sum())
    assert n_plus == round(share * 1024) and len(batch["x"]) == 1024


def test_psrbp_falls_back_while_one_side_is_empty():
    buf = PartitionedBuffer(1000, 3, 2, 4, share_plus=lambda e: 0.25)
    buf.add(rows(50, 1.0), failed=False)
    batch = buf.sample(np.random.default_rng(0), 64)
    assert batch["x"].shape == (64, 3) and np.all(batch["x"] == 1.0)
    buf2 = PartitionedBuffer(1000, 3, 2, 4, share_plus=lambda e: 0.25)
    buf2.add(rows(50, -1.0), failed=True)
    batch = buf2.sample(np.random.default_rng(0), 64, batches=3)
    assert batch["x"].shape == (3, 64, 3) and np.all(batch["x"] == -1.0)
    # the fallback draws exactly what the non-empty side alone would
    assert np.array_equal(
        buf2.sample(np.random.default_rng(5), 64)["x"], buf2.minus.sample(np.random.default_rng(5), 64)["x"]
    )


def test_ring_buffer_keeps_the_newest():
    buf = ReplayBuffer(10, 3, 2, 4)
    buf.add(rows(8, 1.0))
    buf.add(rows(5, 2.0))
    assert len(buf) == 10
    assert (buf.data["x"][:, 0] == 2.0).sum() == 5 and (buf.data["x"][:, 0] == 1.0).sum() == 5
    buf.add(rows(30, 3.0))
    assert np.all(buf.data["x"] == 3.0)


def tagged(m, start=0.0):
    """rows whose x[:, 0] numbers them start, start+1, ..."""
    r = rows(m, 0.0)
    r["x"][:, 0] = start + np.arange(m)
    return r


@pytest.mark.parametrize("make", [lambda: ReplayBuffer(50, 3, 2, 4), lambda: PartitionedBuffer(50, 3, 2, 4)])
def test_both_buffers_implement_one_interface(make):
    buf = make()
    assert isinstance(buf, BaseBuffer)
    for name in ("add", "sample", "__len__"):
        assert inspect.signature(getattr(type(buf), name)) == inspect.signature(getattr(BaseBuffer, name)), name
    # the calls the trainer makes, the same whatever the buffer
    buf.add(rows(6, 1.0), failed=np.array([True, False, True, False, False, False]))
    assert len(buf) == 6
    batch = buf.sample(np.random.default_rng(0), 8, batches=2, episode=0)
    assert batch["x"].shape == (2, 8, 3) and batch["a"].shape == (2, 8, 3, 2) and batch["done"].shape == (2, 8)
    assert buf.sample(np.random.default_rng(0), 8)["obs"].shape == (8, 2, 4)


def test_base_buffer_is_abstract():
    with pytest.raises(TypeError):
        BaseBuffer()


def test_psrbp_mixes_d_plus_and_d_minus_at_eta_of_the_episode():
    buf = PartitionedBuffer(1000, 3, 2, 4)  # the paper's eta: 0.5 before episode 2500, 0.25 after
    buf.add(rows(100, 1.0), failed=False)  # D+: the player survived
    buf.add(rows(100, -1.0), failed=True)  # D-: the player failed
    rng = np.random.default_rng(1)
    late = buf.sample(rng, 64, batches=3, episode=2500)["x"][..., 0]
    assert (
        late.shape == (3, 64) and np.all((late == 1.0).sum(axis=1) == 16) and np.all((late == -1.0).sum(axis=1) == 48)
    )
    early = buf.sample(rng, 64, episode=10)["x"][:, 0]
    assert (early == 1.0).sum() == 32 and (early == -1.0).sum() == 32
    # a schedule passed in (the trainer's cfg.eta_*) replaces the paper's
    custom = PartitionedBuffer(1000, 3, 2, 4, share_plus=lambda e: 0.75)
    custom.add(rows(100, 1.0), failed=False)
    custom.add(rows(100, -1.0), failed=True)
    assert (custom.sample(rng, 64, episode=0)["x"][:, 0] == 1.0).sum() == 48


def test_psrbp_add_routes_rows_by_their_own_flag_keeping_order():
    buf = PartitionedBuffer(100, 3, 2, 4)
    failed = np.array([True, False, False, True, False])
    buf.add(tagged(5), failed=failed)
    assert buf.minus.data["x"][: len(buf.minus), 0].tolist() == [0.0, 3.0]
    assert buf.plus.data["x"][: len(buf.plus), 0].tolist() == [1.0, 2.0, 4.0]
    with pytest.raises(ValueError):
        buf.add(tagged(5))  # a partitioned buffer must be told which rows come from failures


def test_psrbp_draw_order_is_d_plus_then_d_minus_from_one_generator():
    """Pins the RNG stream: the same seed gives the same minibatches as before the interface."""
    buf = PartitionedBuffer(100, 3, 2, 4, share_plus=lambda e: 0.25)
    buf.add(tagged(40), failed=False)
    buf.add(tagged(30, start=100.0), failed=True)
    got = buf.sample(np.random.default_rng(7), 64, batches=2)["x"]
    rng = np.random.default_rng(7)
    plus = buf.plus.rows[rng.integers(0, 40, size=(2, 16))]
    minus = buf.minus.rows[rng.integers(0, 30, size=(2, 48))]
    assert np.array_equal(got, buf.plus._fields(np.concatenate([plus, minus], axis=-2))["x"])


def test_plain_sample_is_uniform_over_the_rows_held():
    buf = ReplayBuffer(40, 3, 2, 4)  # half full: the empty rows must never be drawn
    buf.add(tagged(20, start=1.0), failed=True)  # `failed` is ignored by the plain buffer
    x = buf.sample(np.random.default_rng(0), 200_000)["x"][:, 0]
    counts = np.bincount(x.astype(int), minlength=41)
    assert counts[0] == 0 and counts[21:].sum() == 0
    expected = 200_000 / 20  # sd ~ 97
    assert np.all(np.abs(counts[1:21] - expected) < 5 * np.sqrt(expected))
    # the same stream as one uniform integer draw per row
    assert np.array_equal(
        buf.sample(np.random.default_rng(3), 10)["x"][:, 0], 1.0 + np.random.default_rng(3).integers(0, 20, size=10)
    )


def test_ring_overwrites_the_oldest_at_capacity():
    buf = ReplayBuffer(10, 3, 2, 4)
    buf.add(tagged(7))  # rows 0..6
    buf.add(tagged(5, start=7.0))  # rows 7..11: 10 and 11 overwrite 0 and 1
    assert len(buf) == 10 and buf.pos == 2
    assert buf.data["x"][:, 0].tolist() == [10.0, 11.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]
    assert set(buf.sample(np.random.default_rng(0), 1000)["x"][:, 0]) == set(range(2, 12))
    part = PartitionedBuffer(4, 3, 2, 4)  # each side is its own ring of `capacity`
    part.add(tagged(6), failed=False)
    part.add(tagged(2, start=50.0), failed=True)
    assert len(part) == 6 and sorted(part.plus.data["x"][:, 0].tolist()) == [2.0, 3.0, 4.0, 5.0]


def test_sampling_an_empty_buffer_raises():
    for buf in (ReplayBuffer(10, 3, 2, 4), PartitionedBuffer(10, 3, 2, 4)):
        with pytest.raises(ValueError):
            buf.sample(np.random.default_rng(0), 4)


def test_trainer_picks_the_buffer_once_from_the_method():
    from failmaker.training.setup import make_config
    from failmaker.training.trainer import Trainer

    tiny = dict(episodes=64, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16))
    fm = Trainer(
        make_config(method="failmaker", eta_before=0.75, eta_after=0.125, eta_switch=10, **tiny), None, progress=False
    )
    assert isinstance(fm.buffer, PartitionedBuffer)
    assert fm.buffer.share_plus(9) == 0.75 and fm.buffer.share_plus(10) == 0.125
    assert isinstance(Trainer(make_config(method="p-adv", **tiny), None, progress=False).buffer, ReplayBuffer)
