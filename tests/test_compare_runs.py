"""`failmaker compare` reads the evaluations a run folder holds: 1000 test episodes, or --episodes E."""

import subprocess
import sys
from pathlib import Path

from failmaker.io import write_json
from failmaker.training.setup import make_config

ROOT = Path(__file__).resolve().parents[1]


def fake_run(folder: Path, episodes: int, natural: float, ci: tuple[float, float]) -> None:
    """A run folder with only what the script reads: config.json and one saved evaluation."""
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / "config.json", {"train": make_config(world="particle", episodes=5).to_dict()})
    write_json(
        folder / "eval" / f"episodes{episodes}-seed2019.json",
        {
            "run": str(folder),
            "finished": True,
            "trained_episodes": 5,
            "player_failure_pct": natural,
            "npc_failure_pct": [0.0],
            "natural_failure_pct": natural,
            "personal_return": [-15.0],
            "failure_kinds": {"player": {"wall": natural}, "npc": [{"npc": 0.0}]},
            "ci95": {"natural_failure_pct": list(ci)},
        },
    )


def compare(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "failmaker.cli", "compare", *args], capture_output=True, text=True, cwd=ROOT
    )


def test_episodes_picks_the_longer_evaluation_and_natural_ci_prints_its_interval(tmp_path):
    fake_run(tmp_path / "particle-failmaker-n1-s0", 1000, 99.4, (98.7, 99.7))
    fake_run(tmp_path / "particle-failmaker-n1-s0", 5000, 99.76, (99.58, 99.86))
    base = [f"runs={tmp_path}", "--world", "particle", "--npcs", "1", "--seeds", "0"]
    short = compare(*base, "--natural-ci")
    assert short.returncode == 0, short.stderr
    assert "| 99.4 |" in short.stdout and "98.70–99.70" in short.stdout
    long = compare(*base, "--episodes", "5000", "--natural-ci")
    assert long.returncode == 0, long.stderr
    assert "| 99.8 |" in long.stdout and "99.58–99.86" in long.stdout and "98.70" not in long.stdout


def test_episodes_with_a_table_exits_2_naming_it(tmp_path):
    table = tmp_path / "table1.json"
    write_json(table, {"table": {}})
    out = compare(f"t={table}", "--episodes", "5000")
    assert out.returncode == 2 and "1000-episode" in out.stderr and "Traceback" not in out.stderr


def test_selection_column_names_the_confirmed_pick(tmp_path):
    run = tmp_path / "particle-failmaker-n1-s0"
    fake_run(run, 1000, 99.4, (98.7, 99.7))
    write_json(
        run / "train_summary.json",
        {
            "validation_scores": [[256, 8.5], [14752, 100.0]],
            "selected_score": 100.0,
            "selected_episode": 14752,
            "confirmed": f"{run.name}@14752",
            "confirm_score": 100.0,
        },
    )
    out = compare(f"runs={tmp_path}", "--world", "particle", "--npcs", "1", "--seeds", "0", "--selection")
    assert out.returncode == 0, out.stderr
    assert "8.5 → 100.0 (@14752); confirmed @14752 100.0" in out.stdout
