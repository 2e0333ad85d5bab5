"""--device / --precision: resolution, what a run records, determinism per precision, exact replay."""

import json
import subprocess
import sys
import warnings

import numpy as np
import pytest
import torch

import failmaker.config.hardware as precision
from failmaker.cli import commands as cli
from failmaker.config.hardware import SlowPrecisionWarning, cpu_bf16_features, resolve_device, resolve_precision
from failmaker.errors import ConfigError
from failmaker.evaluation.evaluate import evaluate
from failmaker.training.pipeline import train_run
from failmaker.training.setup import load_config, make_config
from failmaker.training.trainer import Trainer

TINY = dict(episodes=96, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16))


def test_auto_resolves_from_the_hardware_and_bad_names_are_named():
    dev = resolve_device("auto")
    assert dev == ("cuda" if torch.cuda.is_available() else "cpu")
    if dev == "cpu":
        assert resolve_precision("auto", "cpu") == ("bf16" if cpu_bf16_features() else "fp32")
        # narrow networks stay fp32 under auto: the matmul units do not pay for 2 x 64 layers
        assert resolve_precision("auto", "cpu", (64, 64)) == "fp32"
        assert resolve_precision("auto", "cpu", (256, 256, 256)) == resolve_precision("auto", "cpu")
        assert make_config(world="particle").hardware.precision == "fp32"
    assert resolve_precision("fp32", dev) == "fp32" and resolve_precision("bf16", dev) == "bf16"
    with pytest.raises(ConfigError, match="precision must be one of"):
        make_config(precision="fp16")
    with pytest.raises(ConfigError, match="device must be one of"):
        make_config(device="tpu")
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="no CUDA GPU"):
            make_config(device="cuda")


def test_bf16_on_a_cpu_without_bf16_units_warns_and_fp32_or_bf16_hardware_does_not(monkeypatch):
    import warnings

    cfg = make_config(seed=1, precision="bf16", device="cpu", **TINY)
    monkeypatch.setattr(precision, "cpu_bf16_features", lambda: [])  # an AMD EPYC without AVX-512
    with pytest.warns(SlowPrecisionWarning, match="without bf16 matmul units.*--precision fp32 or auto"):
        Trainer(cfg, None, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SlowPrecisionWarning)
        Trainer(make_config(seed=1, precision="fp32", device="cpu", **TINY), None, progress=False)
        monkeypatch.setattr(precision, "cpu_bf16_features", lambda: ["amx_bf16"])
        Trainer(cfg, None, progress=False)


def test_the_command_line_prints_the_warning_as_one_line(tmp_path):
    code = (
        "import sys; from failmaker.cli import commands as cli; from failmaker.config import hardware as precision; "
        "precision.cpu_bf16_features = lambda: []; "
        "sys.argv = ['failmaker', 'train', '--world', 'particle', '--npcs', '1', '--method', 'good', "
        "'--episodes', '32', '--precision', 'bf16', '--out', sys.argv[1], '--quiet']; cli.main()"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "run")], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    lines = [ln for ln in done.stderr.splitlines() if "bf16 matmul units" in ln]
    assert len(lines) == 1 and lines[0].startswith("warning: precision bf16 on a CPU without"), done.stderr
    assert "warnings.warn" not in done.stderr and "train.py" not in done.stderr


def test_the_command_line_leaves_library_warnings_their_source():
    """Only FailMaker's own warnings lose their file and line: a library's says where it came from."""
    fmt = cli._warning_format(warnings.formatwarning)
    assert fmt("slow", precision.SlowPrecisionWarning, "failmaker/training/trainer.py", 9) == "warning: slow\n"
    out = fmt("old api", DeprecationWarning, "somelib/core.py", 12, "")
    assert "somelib/core.py:12" in out and "DeprecationWarning: old api" in out, out


def test_config_records_the_resolved_precision(tmp_path):
    cfg = make_config(precision="auto", **{**TINY, "hidden": (128,)})
    assert cfg.hardware.precision in ("fp32", "bf16") and cfg.hardware.device in ("cpu", "cuda")
    train_run(Trainer(cfg, tmp_path / "run", progress=False))
    saved = json.loads((tmp_path / "run" / "config.json").read_text())["train"]
    assert saved["hardware"] == {"device": cfg.hardware.device, "precision": cfg.hardware.precision}
    # a run folder written before these fields existed (flat, before the option groups) trained in fp32 on the CPU
    meta = json.loads((tmp_path / "run" / "config.json").read_text())
    flat = {k: v for k, v in cfg.flat().items() if k not in ("precision", "device")}
    (tmp_path / "run" / "config.json").write_text(json.dumps({**meta, "train": flat}))
    old = load_config(tmp_path / "run")
    assert old.hardware.precision == "fp32" and old.hardware.device == "cpu"


def _weights(t):
    return [p.detach().clone() for p in t.agent.actors.parameters()]


def test_same_seed_same_precision_same_run_and_bf16_really_differs():
    runs = {}
    for tag, prec in (("a", "bf16"), ("b", "bf16"), ("f", "fp32")):
        t = Trainer(make_config(seed=5, precision=prec, **TINY), None, progress=False)
        train_run(t)
        runs[tag] = t
    assert runs["a"].curve == runs["b"].curve
    assert all(torch.equal(p, q) for p, q in zip(_weights(runs["a"]), _weights(runs["b"])))
    # float32 master weights under bf16, and bf16 matmuls make the updates differ from fp32
    assert all(p.dtype == torch.float32 for p in runs["a"].agent.actors.parameters())
    assert any(not torch.equal(p, q) for p, q in zip(_weights(runs["a"]), _weights(runs["f"])))


def test_bf16_actor_matches_fp32_actor_to_bf16_accuracy():
    t = Trainer(make_config(precision="bf16", **TINY), None, progress=False)
    obs = np.random.default_rng(0).normal(size=(64, 1, t.world.npc_obs_dim))
    a16 = t.agent.act(obs)
    t.agent.precision = "fp32"
    a32 = t.agent.act(obs)
    assert a16.dtype == np.float64 and a16.shape == a32.shape
    assert np.abs(a16 - a32).max() < 0.05 and not np.array_equal(a16, a32)


def test_bf16_run_replays_its_scenarios_exactly_and_other_precision_is_not_saved(tmp_path):
    from failmaker.evaluation.scenarios import load_scenario, replay

    out = tmp_path / "run"
    train_run(Trainer(make_config(precision="bf16", method="attacker", **TINY), out, progress=False))
    m = evaluate(out, 40)
    assert m["precision"] == "bf16"
    index = json.loads((out / "scenarios" / "index.json").read_text())
    files = sorted((out / "scenarios").glob("*.json"))
    records = [f for f in files if f.name != "index.json"]
    assert records, index  # an attacker fails the player in some of 40 episodes
    for f in records[:5]:
        res = replay(load_scenario(f))
        assert res.same and res.positions_equal
    saved = (out / "eval" / "episodes40-seed2019.json").read_text()
    m32 = evaluate(out, 40, precision="fp32")
    assert m32["precision"] == "fp32"
    assert (out / "eval" / "episodes40-seed2019.json").read_text() == saved  # the run's own numbers stay
    # auto at evaluation follows the same width rule as at training (these 16-wide nets: fp32)
    assert evaluate(out, 8, precision="auto", save=False)["precision"] == "fp32"


def test_cli_bad_precision_exits_2_without_traceback(tmp_path):
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "failmaker.cli",
            "train",
            "--precision",
            "half",
            "--episodes",
            "32",
            "--out",
            str(tmp_path / "x"),
            "--quiet",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "precision must be one of" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x").exists()
