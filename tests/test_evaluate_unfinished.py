"""An unfinished run (no final.pt) can be looked at, never taken for its finished self."""

import json
import subprocess
import sys

from failmaker.evaluation.evaluate import eval_path, evaluate, format_row, saved_evaluation
from failmaker.grid.jobs import Cell, run_cells
from failmaker.training.setup import make_config
from tests.helpers import crashed_run

CFG = dict(
    episodes=192, batch_size=64, warmup=64, hidden=(16, 16), checkpoint_every=64, select_every=0, parallel_episodes=32
)


def broken_run(root):
    """A p-adv N=1 run killed after its checkpoint at episode 128 of 192."""
    cfg = make_config(method="p-adv", npcs=1, seed=0, **CFG)
    return cfg, crashed_run(cfg, root / "particle-p-adv-n1-s0", 160)


def test_evaluating_an_unfinished_run_says_so_and_saves_nothing(tmp_path):
    _, out = broken_run(tmp_path)
    m = evaluate(out, 20)
    assert m["finished"] is False and m["trained_episodes"] == 128 and m["episodes_to_train"] == 192
    assert not eval_path(out, 20).exists() and not (out / "scenarios").exists()
    assert "UNFINISHED RUN" in format_row(m) and "128 of 192" in format_row(m)
    cli = subprocess.run(
        [sys.executable, "-m", "failmaker.cli", "evaluate", str(out), "--episodes", "20"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert cli.returncode == 0 and "UNFINISHED RUN" in cli.stdout and not eval_path(out, 20).exists()


def test_an_evaluation_saved_from_an_unfinished_run_is_not_reused(tmp_path):
    cfg, out = broken_run(tmp_path)
    stale = {**evaluate(out, 20, save=False), "player_failure_pct": -1.0}
    del stale["finished"]  # as written before evaluate marked unfinished runs
    eval_path(out, 20).parent.mkdir(parents=True)
    eval_path(out, 20).write_text(json.dumps(stale))
    assert saved_evaluation(out, 20) is None
    overrides = {k: v for k, v in cfg.flat().items() if k in CFG}
    c = Cell("p-adv", 1, 0)
    m = run_cells("particle", (c,), str(tmp_path), overrides, 20)[c]  # finishes the run, tests it anew
    assert not m.get("reused") and m["finished"] and m["trained_episodes"] == 192 and m["player_failure_pct"] >= 0
    assert saved_evaluation(out, 20)["player_failure_pct"] == m["player_failure_pct"]
    assert run_cells("particle", (c,), str(tmp_path), overrides, 20)[c]["reused"]
