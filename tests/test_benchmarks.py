"""Every benchmark script runs end to end at a tiny size, so a benchmark that breaks fails CI."""

import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
EXPECT = {  # a line each figure prints
    "bench_core.py": ["MADDPG update, driving N=2", "ratio", "fp32 / auto wall time"],
    "bench_ratios.py": ["MADDPG update N=8", "CI re-simulation"],
    "bench_driving.py": ["highway-env's own objects", "IDMVehicle player speed-up", "driving training"],
    "scripted_good_agents.py": ["N>=2 world"],
    "bench_grid.py": ["one at a time with", "beside it (--workers"],
    "pettingzoo_adapter.py": ["env steps/s", "CI / rollout"],
}


def test_every_benchmark_is_covered():
    assert {p.name for p in BENCH.glob("*.py")} == set(EXPECT)


@pytest.mark.parametrize("script", sorted(EXPECT))
def test_benchmark_quick_mode_runs(script):
    r = subprocess.run([sys.executable, str(BENCH / script), "--quick"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    for needle in EXPECT[script]:
        assert needle in r.stdout, r.stdout
