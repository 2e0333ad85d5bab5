"""`failmaker train`'s options are generated from the option groups: one flag per option (its flat
name), its help the field's, bad values refused with exit 2, given flags reach config.json, and a
preset's values are kept unless a flag is given."""

import json

import pytest
import torch
import typer
from typer.testing import CliRunner

from failmaker.cli import commands as cli
from failmaker.config.options import GROUPS, OPTIONS, TrainConfig, knob_type, option_field
from failmaker.config.retired import check_not_retired
from failmaker.errors import ConfigError
from failmaker.training import pipeline
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer

NOT_FLAGS = {"world_config"}  # given as --world-opt KEY=VALUE
# every flag `train` had before its options were generated (besides --help): they keep working
OLD_FLAGS = {
    "--world",
    "--npcs",
    "--method",
    "--seed",
    "--episodes",
    "--out",
    "--player",
    "--alpha",
    "--beta",
    "--K",
    "--ci-mode",
    "--w-base",
    "--eta-before",
    "--eta-after",
    "--eta-switch",
    "--lr",
    "--gamma",
    "--tau",
    "--batch-size",
    "--noise-sigma",
    "--actor-zero-init",
    "--no-actor-zero-init",
    "--actor-anchor",
    "--select-every",
    "--select-episodes",
    "--failed-npc-credit",
    "--preset",
    "--parallel-episodes",
    "--updates-per-episode",
    "--checkpoint-every",
    "--continue-after-failure",
    "--world-opt",
    "--resume",
    "--threads",
    "--device",
    "--precision",
    "--quiet",
}  # (and --player-failure-end, --noise-correlation: retired study options, refused naming their study)


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    n = torch.get_num_threads()  # the command sets torch's thread count (--threads)
    yield
    torch.set_num_threads(n)


def _train_params():
    command = typer.main.get_command(cli.app).commands["train"]
    return {p.name: p for p in command.params}


def _flag(name):
    return "--" + name.replace("_", "-")


def test_every_option_has_a_flag_with_the_fields_help():
    params = _train_params()
    missing = [name for name in OPTIONS if name not in params]
    assert not missing, f"options without a `failmaker train` flag: {missing}"
    for name in OPTIONS:
        f = option_field(name)
        assert f.metadata.get("help"), f"option {name} has no help text"
        assert _flag(name) in params[name].opts
        assert params[name].help == f.metadata["help"]
    assert option_field("world").metadata.get("flag", True) is not False
    opts = {o for p in params.values() for o in (*p.opts, *p.secondary_opts)}
    assert OLD_FLAGS <= opts, sorted(OLD_FLAGS - opts)
    assert {"--hidden", "--warmup", "--buffer-size", "--grad-clip"} <= opts


def test_options_are_in_groups_and_the_config_has_few_top_level_fields():
    from dataclasses import fields

    top = [f.name for f in fields(TrainConfig)]
    assert len(top) <= 20 and set(GROUPS) <= set(top)
    assert {OPTIONS[n][0] for n in ("alpha", "beta", "K", "eta_switch")} == {"algo"}
    assert OPTIONS["select_every"] == ("selection", "every") and OPTIONS["warm_restarts"] == ("warm", "restarts")


def test_every_numeric_option_has_a_range():
    for name in OPTIONS:
        if knob_type(name)[0] in (int, float):
            assert option_field(name).metadata["range"] is not None, f"option {name} declares no valid range"


@pytest.mark.parametrize(
    "args, field",
    [
        (["--lr", "-1"], "lr"),
        (["--gamma", "2"], "gamma"),
        (["--hidden", "0"], "hidden"),
        (["--hidden", "64,x"], "hidden"),
        (["--warmup", "-5"], "warmup"),
        (["--batch-size", "0"], "batch_size"),
        (["--method", "nope"], "method"),
        (["--grad-clip", "-0.5"], "grad_clip"),
        (["--buffer-size", "0"], "buffer_size"),
        (["--tau", "1.5"], "tau"),
        (["--noise-sigma", "0.2,-1"], "noise_sigma"),
        (["--checkpoint-every", "0"], "checkpoint_every"),
    ],
)
def test_bad_values_exit_2_with_one_line_naming_the_field(tmp_path, args, field):
    res = CliRunner().invoke(cli.app, ["train", *args, "--out", str(tmp_path / "r"), "--quiet"])
    assert res.exit_code == 2, res.output
    assert field in res.output and "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1, res.output
    assert not (tmp_path / "r").exists()


def test_given_flags_reach_the_saved_config(tmp_path):
    out = tmp_path / "run"
    args = [
        "--world",
        "particle",
        "--episodes",
        "64",
        "--parallel-episodes",
        "32",
        "--warmup",
        "64",
        "--batch-size",
        "64",
        "--hidden",
        "16,16",
        "--buffer-size",
        "5000",
        "--grad-clip",
        "1.0",
        "--noise-sigma",
        "0.3,0.1",
        "--K",
        "1",
        "--no-actor-zero-init",
        "--checkpoint-every",
        "32",
    ]
    res = CliRunner().invoke(cli.app, ["train", *args, "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    saved = json.loads((out / "config.json").read_text())["train"]
    flat = TrainConfig.from_dict(saved).flat()
    assert {
        k: flat[k]
        for k in (
            "episodes",
            "parallel_episodes",
            "warmup",
            "batch_size",
            "hidden",
            "buffer_size",
            "grad_clip",
            "noise_sigma",
            "K",
            "actor_zero_init",
            "checkpoint_every",
        )
    } == {
        "episodes": 64,
        "parallel_episodes": 32,
        "warmup": 64,
        "batch_size": 64,
        "hidden": [16, 16],
        "buffer_size": 5000,
        "grad_clip": 1.0,
        "noise_sigma": [0.3, 0.1],
        "K": 1,
        "actor_zero_init": False,
        "checkpoint_every": 32,
    }
    # the same entry (keys and values) as the config built directly
    direct = make_config(
        world="particle",
        episodes=64,
        warmup=64,
        batch_size=64,
        hidden=(16, 16),
        buffer_size=5000,
        grad_clip=1.0,
        noise_sigma=[0.3, 0.1],
        K=1,
        actor_zero_init=False,
        checkpoint_every=32,
    )
    assert saved == direct.to_dict()


@pytest.fixture
def seen_config(monkeypatch):
    """Run `train` without training: the config it builds."""
    seen = {}

    def fake_train(trainer, workers=1):
        seen["cfg"] = trainer.cfg
        trainer.episode = 0

    monkeypatch.setattr(pipeline, "train_run", fake_train)
    monkeypatch.setattr(Trainer, "recent_rates", lambda self: (0.0, 0.0))

    def run(*args):
        res = CliRunner().invoke(cli.app, ["train", *args])
        assert res.exit_code == 0, res.output
        return seen.pop("cfg")

    return run


def test_a_preset_is_kept_unless_a_flag_is_given(seen_config, tmp_path):
    base = ["--world", "driving", "--out", str(tmp_path / "r")]
    assert seen_config(*base).algo.alpha == 300.0  # the driving world's default
    cfg = seen_config(*base, "--preset", "paper")
    assert (cfg.algo.alpha, cfg.algo.failed_npc_credit, cfg.learner.actor_zero_init, cfg.selection.every) == (
        30.0,
        "keep",
        False,
        0,
    )
    assert cfg.world_config["npc_control"] == "direct"
    cfg = seen_config(*base, "--preset", "paper", "--alpha", "7", "--lr", "0.001", "--world-opt", "npc_control=target")
    assert (cfg.algo.alpha, cfg.learner.lr, cfg.algo.failed_npc_credit, cfg.selection.every) == (7.0, 0.001, "keep", 0)
    assert cfg.world_config["npc_control"] == "target" and cfg.world_config["npc_reference"] == "reference"
    # a flag given at the world's default value still overrides the preset
    assert seen_config(*base, "--preset", "paper", "--select-every", "250").selection.every == 250


def test_a_float_knob_given_as_an_integer_is_saved_as_a_float():
    a, b = make_config(alpha=100, select_npc_penalty=1), make_config(alpha=100.0, select_npc_penalty=1.0)
    assert isinstance(a.algo.alpha, float) and isinstance(a.selection.npc_penalty, float)
    assert a.to_dict() == b.to_dict() and a.digest() == b.digest()
    assert isinstance(make_config(episodes=64).budget.episodes, int)


def test_every_command_reports_a_users_error_with_exit_2(monkeypatch, tmp_path):
    """cli.App wraps each command: a FailMakerError raised anywhere in one (here after the part a
    command used to guard) is a red message and exit code 2, not a traceback."""
    from failmaker.errors import ConfigError

    group = typer.main.get_command(cli.app)
    assert set(group.commands) >= {"train", "evaluate", "sweep", "replay", "render", "catalog", "regress", "merge"}
    for name, command in group.commands.items():
        assert hasattr(command.callback, "__wrapped__"), f"{name} is not wrapped by cli.App"

    def boom(self):
        raise ConfigError("the player plug-in answered NaN")

    monkeypatch.setattr(pipeline, "train_run", lambda trainer, workers=1: None)
    monkeypatch.setattr(Trainer, "recent_rates", boom)
    res = CliRunner().invoke(cli.app, ["train", "--world", "particle", "--out", str(tmp_path / "r"), "--quiet"])
    assert res.exit_code == 2, res.output
    assert "error: the player plug-in answered NaN" in res.output
    assert "Traceback" not in res.output and isinstance(res.exception, SystemExit)


def test_a_grouped_config_saved_with_an_option_retired_since_still_loads_and_names_it():
    saved = make_config().to_dict()
    saved["learner"]["safety"] = 2.0  # a study option of 2026-12-25, retired the same day
    saved["algo"]["near_miss"] = 0.0  # at its off value: the run trained as FailMaker does today
    cfg = TrainConfig.from_dict(saved)
    assert cfg.retired == {"safety": 2.0} and cfg.learner == make_config().learner
    with pytest.raises(ConfigError, match="experiments/safety-critic"):
        check_not_retired(cfg.retired, "resuming")
