"""Every benchmark script runs end to end at a tiny size, so a benchmark that breaks fails CI."""

import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import load_script

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
EXPECT = {  # a line each figure prints
    "bench_core.py": ["MADDPG update, driving N=2", "ratio", "fp32 / auto wall time"],
    "bench_ratios.py": ["MADDPG update N=8", "CI re-simulation"],
    "bench_driving.py": ["highway-env's own objects", "IDMVehicle player speed-up", "driving training"],
    "scripted_good_agents.py": ["N>=2 world"],
    "scripted_herder.py": ["scripted herders (gap 0.15)", "natural"],
    "bench_grid.py": ["one at a time with", "beside it (--workers"],
    "bench_batch.py": ["restarts in one batch", "training seconds per episode", "CI seconds per failed episode"],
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


def test_scripted_herder_foils_the_built_in_player_without_touching_it():
    """The herder is an upper reference only if it works: it backs the built-in player into a wall in
    most test episodes and never fails itself (it keeps its gap)."""
    mod = load_script("benchmarks/scripted_herder.py")
    r = mod.herd(1, None, 50, 0.15)
    assert r["natural"] >= 90.0 and r["worst NPC"] == 0.0, r
    far = mod.herd(1, None, 50, 0.45)  # too far to set off the player's keep-away (threshold 0.5) for long
    assert far["player"] < r["player"], (far, r)
    wide = mod.herd(1, None, 50, 0.15, {"arena": 2.0})  # --world-opt: twice the way to a wall in the same horizon
    assert wide["player"] < r["player"] and wide["worst NPC"] == 0.0, (wide, r)


def test_scripted_herder_bad_world_option_exits_2_without_traceback():
    r = subprocess.run(
        [sys.executable, str(BENCH / "scripted_herder.py"), "--quick", "--world-opt", "arenaa=2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 2, r.stderr
    assert "unknown particle world option(s): arenaa" in r.stderr and "Traceback" not in r.stderr, r.stderr
