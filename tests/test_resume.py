import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from failmaker.errors import CheckpointError
from failmaker.io import load_checkpoint
from failmaker.training.pipeline import train_run
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer
from tests.helpers import full_and_crashed

CFG = dict(episodes=256, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16), checkpoint_every=64)


def same_agent(a, b):
    return all(
        torch.equal(p, q)
        for p, q in zip(a.agent.state_dict()["actors"].values(), b.agent.state_dict()["actors"].values())
    ) and all(torch.equal(p, q) for p, q in zip(a.agent.critics.parameters(), b.agent.critics.parameters()))


@pytest.mark.parametrize("method,npcs,crash_episode", [("failmaker", 2, 160), ("p-adv", 1, 128)])
def test_resume_continues_exactly_as_an_uninterrupted_run(tmp_path, method, npcs, crash_episode):
    cfg = make_config(method=method, npcs=npcs, **CFG)
    full, broken = full_and_crashed(cfg, tmp_path, crash_episode)
    resumed = Trainer.resume(broken, progress=False)
    assert resumed.episode == 128  # the last checkpoint before the crash
    train_run(resumed)
    assert resumed.curve == full.curve
    assert resumed.updates == full.updates
    assert same_agent(resumed, full)
    assert (tmp_path / "broken" / "curve.csv").read_text() == (tmp_path / "full" / "curve.csv").read_text()


def test_sigkilled_training_resumes_from_its_last_checkpoint(tmp_path):
    out = tmp_path / "run"
    base = [sys.executable, "-m", "failmaker.cli", "train"]
    # no checkpoint selection: after train() the reference holds its last weights, as resume does
    args = ["--episodes", "1600", "--batch-size", "64", "--checkpoint-every", "64", "--select-every", "0", "--quiet"]
    proc = subprocess.Popen(
        base + args + ["--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    ckpt = out / "checkpoints" / "latest.pt"
    deadline = time.time() + 240
    while time.time() < deadline:
        if ckpt.exists() and load_checkpoint(ckpt)["episode"] >= 192:
            break
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    saved = load_checkpoint(ckpt)["episode"]
    assert 192 <= saved < 1600
    res = subprocess.run(base + ["--resume", str(out), "--quiet"], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    final = load_checkpoint(out / "checkpoints" / "final.pt")
    assert final["episode"] == 1600
    assert len((out / "curve.csv").read_text().splitlines()) == 1601
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as the CLI: results are bit-exact for a given thread count
    try:
        ref = Trainer(
            make_config(episodes=1600, batch_size=64, checkpoint_every=64, select_every=0), None, progress=False
        )
        train_run(ref)
    finally:
        torch.set_num_threads(threads)
    resumed = Trainer.resume(out, progress=False)
    assert resumed.curve == ref.curve and same_agent(resumed, ref)
    again = subprocess.run(base + ["--resume", str(out), "--quiet"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0 and "already finished" in again.stdout


def test_tampered_or_truncated_checkpoint_is_refused(tmp_path):
    out = tmp_path / "run"
    train_run(Trainer(make_config(**CFG), out, progress=False))
    ckpt = out / "checkpoints" / "latest.pt"
    data = ckpt.read_bytes()
    ckpt.write_bytes(data[: len(data) // 2])
    with pytest.raises(CheckpointError, match="truncated"):
        Trainer.resume(out, progress=False)

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {tmp_path / 'pwned'}",))

    import pickle

    ckpt.write_bytes(pickle.dumps({"maddpg": Evil()}))
    with pytest.raises(CheckpointError):
        Trainer.resume(out, progress=False)
    assert not (tmp_path / "pwned").exists()


def test_resume_keeps_the_best_validated_policy(tmp_path):
    cfg = make_config(method="failmaker", select_every=32, select_episodes=8, **CFG)
    full, broken = full_and_crashed(cfg, tmp_path, 160)
    resumed = Trainer.resume(broken, progress=False)
    assert resumed.selected is not None and resumed.selected["episode"] <= 128
    train_run(resumed)
    assert (resumed.selected["episode"], resumed.selected["score"]) == (
        full.selected["episode"],
        full.selected["score"],
    )
    assert resumed.validations == full.validations and len(full.validations) == cfg.budget.episodes // 32
    assert same_agent(resumed, full)  # both deliver the same selected policy


def test_a_run_checkpointed_before_a_knob_existed_resumes_with_it_at_its_default(tmp_path):
    import json

    from failmaker.io import save_checkpoint, write_json

    cfg = make_config(method="failmaker", **CFG)
    full, broken = full_and_crashed(cfg, tmp_path, 160)
    # as written before the option groups and before `restarts` was added: flat, without it
    old = {k: v for k, v in cfg.flat().items() if k != "restarts"}
    ck = load_checkpoint(broken / "checkpoints" / "latest.pt")
    save_checkpoint(broken / "checkpoints" / "latest.pt", {**ck, "config": json.dumps(old)})
    meta = json.loads((broken / "config.json").read_text())
    write_json(broken / "config.json", {**meta, "train": old})
    resumed = Trainer.resume(broken, progress=False)
    train_run(resumed)
    assert resumed.curve == full.curve and same_agent(resumed, full)
    # an option at another value than its default is still another config
    save_checkpoint(broken / "checkpoints" / "latest.pt", {**ck, "config": json.dumps({**old, "alpha": 99.0})})
    with pytest.raises(CheckpointError, match="another config"):
        Trainer.resume(broken, progress=False)
