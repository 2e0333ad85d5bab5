import json
import subprocess
import sys

import numpy as np
import pytest
import torch

from failmaker.config.methods import METHODS
from failmaker.config.options import TrainConfig
from failmaker.errors import CheckpointError, ConfigError
from failmaker.evaluation.evaluate import Run, evaluate, run_test_episodes
from failmaker.training.pipeline import train, train_run
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer

TINY = dict(episodes=96, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16))


def test_same_seed_same_result_different_seed_different():
    a = Trainer(make_config(seed=3, **TINY), None, progress=False)
    b = Trainer(make_config(seed=3, **TINY), None, progress=False)
    c = Trainer(make_config(seed=4, **TINY), None, progress=False)
    for t in (a, b, c):
        train_run(t)
    assert a.curve == b.curve
    for p, q in zip(a.agent.actors.parameters(), b.agent.actors.parameters()):
        assert torch.equal(p, q)
    assert any(not torch.equal(p, q) for p, q in zip(a.agent.actors.parameters(), c.agent.actors.parameters()))


def test_seven_methods_are_configurations_of_one_trainer():
    assert set(METHODS) == {"good", "attacker", "p-adv", "p-adv-advra", "p-adv-advra-ci", "p-adv-psrbp", "failmaker"}
    fm = METHODS["failmaker"]
    assert fm.personal and fm.adversarial and fm.advra and fm.ci and fm.psrbp
    assert not METHODS["good"].adversarial and not METHODS["attacker"].personal
    assert make_config(npcs=1).algo.K == 1 and make_config(npcs=3).algo.K == 2


def _round(method, npcs=1, rounds=4):
    t = Trainer(make_config(method=method, npcs=npcs, **TINY), None, progress=False)
    for _ in range(rounds):
        t.run_round(32)
    return t


def _stored_rewards(t):
    bufs = [t.buffer.plus, t.buffer.minus] if t.cfg.spec.psrbp else [t.buffer]
    return np.concatenate([b.data["r"][: b.size] for b in bufs])


def test_rewards_follow_the_method():
    good = _stored_rewards(_round("good"))
    assert np.all(good <= 0)  # r_hat only: -distance - penalties
    attacker = _stored_rewards(_round("attacker"))
    assert np.all(attacker >= 0) and np.all(np.isin(attacker, [0.0, 30.0]))  # alpha * 1 at the failure step
    fm = _round("failmaker", npcs=3)
    assert fm.buffer.minus.size > 0 and fm.buffer.plus.size > 0  # PS-RBP split by player failure
    assert np.all(fm.buffer.plus.data["r"][: fm.buffer.plus.size] <= 0)  # no adversarial reward in D+


def test_contributor_classes_are_kept_with_each_episode():
    t = _round("failmaker", npcs=3)
    failed = [r for r in t.curve if r["player_failed"]]
    assert failed and all(any(int(k) > 0 for k in r["contributor_classes"].split()) for r in failed)
    assert all(r["contributor_classes"] == "0 0 0" for r in t.curve if not r["player_failed"])


def test_end_to_end_train_evaluate_cli(tmp_path):
    out = tmp_path / "run"
    base = [sys.executable, "-m", "failmaker.cli"]
    res = subprocess.run(
        base + ["train", "--episodes", "256", "--out", str(out), "--batch-size", "128", "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    for f in ("config.json", "curve.csv", "checkpoints/final.pt", "train_summary.json"):
        assert (out / f).exists()
    assert len((out / "curve.csv").read_text().splitlines()) == 257
    res = subprocess.run(
        base + ["evaluate", str(out), "--episodes", "100", "--json"], capture_output=True, text=True, timeout=300
    )
    assert res.returncode == 0, res.stderr
    m = json.loads(res.stdout)
    for key in (
        "player_failure_pct",
        "npc_failure_pct",
        "natural_failure_pct",
        "personal_return",
        "goal_distance",
        "episodes",
        "ci95",
    ):
        assert key in m
    assert m["episodes"] == 100 and len(m["npc_failure_pct"]) == 1
    lo, hi = m["ci95"]["player_failure_pct"]
    assert lo <= m["player_failure_pct"] <= hi
    assert m["natural_failure_pct"] <= m["player_failure_pct"]
    # evaluation is deterministic: the same episodes again give the same numbers
    assert evaluate(out, 100, save=False)["player_failure_pct"] == m["player_failure_pct"]
    assert json.loads((out / "scenarios" / "index.json").read_text())["episodes"] == 100
    # --no-scenarios: the numbers saved, the scenario records of the evaluation before left as they were
    res = subprocess.run(
        base + ["evaluate", str(out), "--episodes", "150", "--no-scenarios", "--json"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert "scenarios" not in json.loads(res.stdout) and (out / "eval" / "episodes150-seed2019.json").is_file()
    assert json.loads((out / "scenarios" / "index.json").read_text())["episodes"] == 100


def test_test_episodes_are_indexed_stably(tmp_path):
    out = tmp_path / "run"
    train(make_config(**TINY), out, progress=False)
    run = Run.load(out)
    all_ep = run_test_episodes(run, 12)
    tail = run_test_episodes(run, 4, start=8)
    np.testing.assert_array_equal(all_ep.px[8:], tail.px)


def test_existing_run_is_not_overwritten(tmp_path):
    out = tmp_path / "run"
    train(make_config(**TINY), out, progress=False)
    before = (out / "checkpoints" / "final.pt").read_bytes()
    with pytest.raises(ConfigError, match="already holds a run"):
        train(make_config(**TINY), out, progress=False)
    assert (out / "checkpoints" / "final.pt").read_bytes() == before


def test_truncated_checkpoint_gets_a_clear_error(tmp_path):
    out = tmp_path / "run"
    train(make_config(**TINY), out, progress=False)
    ck = out / "checkpoints" / "final.pt"
    ck.write_bytes(ck.read_bytes()[:200])
    with pytest.raises(CheckpointError, match="truncated"):
        Run.load(out)


def test_bad_config_values_are_named():
    with pytest.raises(ConfigError, match="unknown method"):
        make_config(method="nope")
    with pytest.raises(ConfigError, match="K must be"):
        make_config(npcs=1, K=2)
    with pytest.raises(ConfigError, match="unknown training option.*alpah"):
        TrainConfig.from_dict({"alpah": 3})  # a saved flat config
    with pytest.raises(ConfigError, match="unknown algo option.*alpah"):
        TrainConfig.from_dict({"algo": {"alpah": 3}})  # a saved grouped one


@pytest.mark.parametrize("end", [True, False])
def test_done_flag_follows_the_termination_rule(end):
    t = Trainer(make_config(method="good", world_config={"end_on_player_failure": end}, **TINY), None, progress=False)
    for _ in range(3):
        t.run_round(32)
    done = t.buffer.data["done"][: len(t.buffer)]
    failed = sum(r["player_failed"] for r in t.curve)
    assert failed > 0
    assert done.sum() == (failed if end else 0)  # one terminal transition per failed episode, none past it


def test_profile_prints_where_the_time_went_and_changes_nothing(tmp_path):
    import subprocess
    import sys

    import torch

    from failmaker.training.profile import PARTS

    args = [
        "--episodes",
        "64",
        "--hidden",
        "16,16",
        "--batch-size",
        "32",
        "--warmup",
        "32",
        "--select-every",
        "32",
        "--select-episodes",
        "8",
        "--confirm-episodes",
        "8",
        "--restarts",
        "1",
        "--quiet",
        "--workers",
        "1",
    ]
    base = [sys.executable, "-m", "failmaker.cli", "train", *args]
    plain = subprocess.run([*base, "--out", str(tmp_path / "a")], capture_output=True, text=True)
    prof = subprocess.run([*base, "--out", str(tmp_path / "b"), "--profile"], capture_output=True, text=True)
    assert plain.returncode == 0 and prof.returncode == 0, prof.stderr
    assert "where the time went" in prof.stdout and "where the time went" not in plain.stdout
    table = prof.stdout.split("where the time went")[1]
    assert all(f"  {part} " in table for part in PARTS)
    a, b = (torch.load(tmp_path / r / "checkpoints" / "final.pt", weights_only=True) for r in "ab")
    assert all(torch.equal(a["maddpg"]["actors"][k], b["maddpg"]["actors"][k]) for k in a["maddpg"]["actors"])
