"""experiments/validation-scores/validation_scores.py reads a warm-started run's validations around its actors' first
update."""

import json
from pathlib import Path

from failmaker.training.setup import make_config
from tests.helpers import load_script

vs = load_script("experiments/validation-scores/validation_scores.py")
steady = load_script("experiments/validation-scores/validation_steadiness.py")


def _run(root: Path, name: str, scores, selected: int, warm: str = "n1", delay: int = 1000) -> Path:
    run = root / name
    run.mkdir()
    train = make_config(world="driving", npcs=2, warm_start=warm, actor_delay=delay).to_dict()
    (run / "config.json").write_text(json.dumps({"train": train}))
    (run / "train_summary.json").write_text(json.dumps({"validation_scores": scores, "selected_episode": selected}))
    return run


def test_a_run_that_delivers_its_start_and_one_that_climbs_past_it(tmp_path):
    kept = vs.row(_run(tmp_path, "a", [[0, 94.5], [768, 94.5], [1024, 45.5], [3776, 92.5]], 768))
    assert kept == "| a | 94.5 | 94.5 | 45.5 (@1024) | 92.5 (@3776) | 768 | yes |"
    climbed = vs.row(_run(tmp_path, "b", [[0, 96.5], [768, 96.5], [1024, 82.5], [4512, 97.0]], 4512))
    assert climbed.endswith("| 97.0 (@4512) | 4512 | no |")


def test_cold_runs_and_runs_without_validation_are_left_out(tmp_path):
    assert vs.row(_run(tmp_path, "cold", [[0, 50.0], [1024, 60.0]], 1024, warm="")) is None
    assert vs.row(_run(tmp_path, "none", [], 5000)) is None
    assert vs.row(tmp_path / "missing") is None


def test_steadiness_counts_only_the_checks_after_the_given_episode(tmp_path):
    run = tmp_path / "r"
    run.mkdir()
    scores = [[1024, 10.0], [5024, 100.0], [6016, 90.0], [7008, 100.0]]
    (run / "train_summary.json").write_text(
        json.dumps({"validation_scores": scores, "selected_episode": 7008, "confirm_score": 99.5})
    )
    assert steady.row(run, 5000) == "| r | 3 | 90.0 | 96.7 | 100.0 | 2 | 7008 | 99.5 |"
    assert steady.row(run, 7008) is None  # no check after it
    assert steady.row(tmp_path / "missing", 0) is None
