"""experiments/beta/advra_spread.py counts the steps AdvRA spreads a failed episode's reward over
(moved from tests/test_credit.py; run from the repository root:
`python -m pytest experiments/beta/test_advra_spread.py`)."""

import numpy as np
import pytest

from tests.helpers import load_script


def test_advra_spread_counts_effective_steps():
    """experiments/beta/advra_spread.py: an NPC at a constant distance spreads r̄ evenly over the played steps;
    one far from the player but for one step pays (nearly) all of it there at a large beta."""
    mod = load_script("experiments/beta/advra_spread.py")
    active = np.array([[1, 1, 1, 1, 0, 0]], dtype=float)
    even = mod.spread(np.full((1, 6), 0.4), active, 2.0)
    assert even[0] == pytest.approx(4.0)
    spike = np.array([[2.0, 2.0, 0.05, 2.0, 0.0, 0.0]])
    assert mod.spread(spike, active, 8.0)[0] < 1.01 < mod.spread(spike, active, 0.5)[0]
