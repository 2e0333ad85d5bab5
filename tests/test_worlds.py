"""The World contract and registry: one place knows the worlds, a user's world runs every command."""

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from failmaker.envs import make_world, world_spec
from failmaker.envs.registry import BUILTIN, builtin_specs
from failmaker.errors import ConfigError, WorldError
from failmaker.evaluation.scenarios import SCHEMA_PATH, scenario_schema
from failmaker.training.pipeline import train_run
from failmaker.training.setup import default_out, make_config, preset
from failmaker.training.trainer import Trainer
from failmaker.training.warm_start import source_config
from tests.helpers import crash_at

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE = "examples/crossing.py:CrossingWorld"
CLI = [sys.executable, "-m", "failmaker.cli"]


def cli(*args, cwd=ROOT, ok=True):
    res = subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=600, cwd=cwd)
    if ok:
        assert res.returncode == 0, res.stdout + res.stderr
    return res


def test_committed_schema_is_the_one_the_registered_worlds_give():
    generated = scenario_schema(builtin_specs())
    assert json.loads(SCHEMA_PATH.read_text()) == generated, (
        "failmaker/evaluation/schemas/scenario-v1.schema.json disagrees with the registered worlds: regenerate it from "
        "failmaker.scenarios.scenario_schema(failmaker.envs.registry.builtin_specs())"
    )
    kinds = generated["properties"]["npc_failures"]["items"]["properties"]["kinds"]["items"]["enum"]
    assert set(kinds) == {"player", "npc", "wall", "rock", "offroad", "late"}
    assert generated["properties"]["world"]["properties"]["name"]["enum"] == list(BUILTIN)


def test_no_world_name_is_checked_outside_the_registry_and_the_worlds():
    allowed = {"envs/registry.py", "envs/particle.py", "envs/driving.py", "envs/driving_draw.py"}
    pattern = re.compile(
        r"""([=!]=\s*["'](particle|driving)["'])|(["'](particle|driving)["']\s*:\s*[{\["'0-9])"""
        r"""|(in\s*\(\s*["'](particle|driving)["'])"""
    )
    offenders = []
    for f in (ROOT / "failmaker").rglob("*.py"):
        rel = f.relative_to(ROOT / "failmaker").as_posix()
        if rel in allowed:
            continue
        for k, line in enumerate(f.read_text().splitlines(), 1):
            if pattern.search(line):
                offenders.append(f"{rel}:{k}: {line.strip()}")
    assert not offenders, "\n".join(offenders)


def test_builtin_specs_carry_what_the_name_checks_carried():
    p, d = world_spec("particle"), world_spec("driving")
    assert p.default_player == "failmaker.players.particle:GoalSeeker"
    assert d.default_player == "failmaker.players.driving:ReferenceTracker"
    assert (p.length_unit, d.length_unit) == (1.0, 20.0)
    assert (p.grid_npcs, d.grid_npcs) == ((1, 3), (1, 2))
    assert make_config(world="particle").budget.episodes == 15000 and make_config(world="driving").learner.hidden == (
        256,
        256,
        256,
    )
    assert make_config(world="driving").algo.alpha == 300.0 and make_config(world="particle").algo.alpha == 30.0
    assert d.paper_options == {
        "npc_control": "direct",
        "npc_reference": "reference",
        "npc_side_gap": 0.0,
        "npc_follow": "lane",
        "npc_rear_brake": 0.0,
        "npc_merge_brake": 0.0,
        "npc_cut_in_brake": 0.0,
    }


def test_a_world_without_train_defaults_gets_the_fallback_recipe_scaled_to_its_budget(tmp_path):
    cfg = make_config(world=EXAMPLE, npcs=1)  # the example sets episodes, hidden and actor_zero_init only
    assert (cfg.algo.failed_npc_credit, cfg.learner.actor_zero_init, cfg.algo.alpha) == ("forfeit", True, 30.0)
    sel = cfg.selection
    assert (sel.every, sel.npc_penalty, sel.confirm_episodes, sel.restarts) == (150, 1.0, 1000, 3)  # 3000 / 20
    assert make_config(world=EXAMPLE, npcs=1, episodes=1000).selection.every == 50
    assert make_config(world=EXAMPLE, npcs=2).warm is None  # its NPC observations do not declare npc_obs_grows
    (tmp_path / "grows.py").write_text(
        "from failmaker.envs.particle.world import ParticleWorld\n"
        "class Grows(ParticleWorld):\n    name = 'grows'\n    train_defaults = {}\n"
    )
    two = make_config(world=f"{tmp_path / 'grows.py'}:Grows", npcs=2, episodes=2000)
    assert two.warm is not None and (two.warm.source, two.warm.restarts, two.selection.restarts) == ("n1", 3, 1)
    assert (two.learner.actor_delay, two.learner.actor_anchor, two.selection.every) == (400, 0.1, 100)
    # its source is the grid's N = 1 cell: the warm knobs back at their cold defaults (a grid checks this)
    one = make_config(world=f"{tmp_path / 'grows.py'}:Grows", npcs=1, episodes=2000)
    assert source_config(two).digest() == one.digest() and one.learner.actor_delay == 0
    paper = make_config(world=EXAMPLE, npcs=2, **{k: v for k, v in preset("paper", EXAMPLE).items()})
    assert (paper.algo.failed_npc_credit, paper.selection.every, paper.selection.restarts) == ("keep", 0, 1)


def test_user_world_is_saved_by_absolute_path_and_named_by_its_class():
    cfg = make_config(world=EXAMPLE, npcs=2)
    assert cfg.world == f"{ROOT / 'examples' / 'crossing.py'}:CrossingWorld"
    assert str(default_out(cfg)) == "runs/crossing-failmaker-n2-s0"
    assert cfg.budget.episodes == 3000 and cfg.learner.hidden == (64, 64)  # the world's train_defaults
    assert world_spec(cfg.world) is world_spec(EXAMPLE)


def test_bad_worlds_get_named_errors(tmp_path):
    with pytest.raises(ConfigError, match="unknown world 'nope'"):
        world_spec("nope")
    with pytest.raises(WorldError, match="no_such_module"):
        world_spec("no_such_module:World")
    (tmp_path / "half.py").write_text(
        "from failmaker.envs import World, WorldConfig\n"
        "class HalfWorld(World):\n    name = 'half'\n    Config = WorldConfig\n"
        "    def reset(self, init, present=None): pass\n"
    )
    with pytest.raises(WorldError, match=r"missing: .*sample_initial_states.*step"):
        world_spec(f"{tmp_path / 'half.py'}:HalfWorld")
    res = cli(
        "train", "--world", f"{tmp_path / 'half.py'}:HalfWorld", "--episodes", "32", "--out", tmp_path / "r", ok=False
    )
    assert res.returncode == 2 and "does not follow the World contract" in res.stderr + res.stdout
    assert "Traceback" not in res.stderr + res.stdout
    # a step that returns NaN is stopped with the world named
    (tmp_path / "nan.py").write_text(
        "import numpy as np\nfrom failmaker.envs.particle.world import ParticleWorld\n"
        "class NanWorld(ParticleWorld):\n    name = 'nan'\n"
        "    def step(self, a0, a):\n        r, t, h = super().step(a0, a)\n        return r * np.nan, t, h\n"
    )
    res = cli(
        "train", "--world", f"{tmp_path / 'nan.py'}:NanWorld", "--episodes", "32", "--out", tmp_path / "n", ok=False
    )
    assert res.returncode == 2 and "non-finite personal reward" in res.stderr + res.stdout
    assert "Traceback" not in res.stderr + res.stdout
    assert not (tmp_path / "n" / "checkpoints").exists() or not any((tmp_path / "n" / "checkpoints").iterdir())


def test_world_options_reach_a_user_world_and_unknown_ones_are_refused():
    w = make_world(EXAMPLE, 2, {"car_speed": 12.0})
    assert w.cfg.car_speed == 12.0 and w.n == 2 and w.player_action_dim == 1
    with pytest.raises(ConfigError, match="unknown world option"):
        make_world(EXAMPLE, 1, {"car_sped": 12.0})


def test_world_options_of_the_wrong_type_are_refused_by_name():
    """A string for a bool would be truthy ("no" turns an option on): every world's options are
    checked against their defaults' types; an integer for a float option is a number."""
    bad = [
        ("particle", 3, {"npc_headway": "no"}, "npc_headway must be true or false"),
        ("particle", 3, {"npc_keep_out": True}, "npc_keep_out must be a number"),
        ("driving", 1, {"horizon": 10.5}, "horizon must be an integer"),
        ("driving", 1, {"npc_follow": 1}, "npc_follow must be a string"),
        ("driving", 1, {"npc_speed": 12}, "npc_speed must be a list"),
        (EXAMPLE, 1, {"car_speed": "fast"}, "car_speed must be a number"),
    ]
    for world, n, opts, msg in bad:
        with pytest.raises(ConfigError, match=msg):
            make_world(world, n, opts)
    assert make_world("particle", 3, {"npc_keep_out": 1}).cfg.npc_keep_out == 1
    assert make_world("particle", 3, {"npc_headway": True}).cfg.npc_headway is True


SMALL = dict(
    episodes=192, parallel_episodes=32, batch_size=64, warmup=64, hidden=(16, 16), checkpoint_every=64, select_every=0
)


@pytest.fixture(scope="module")
def example_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("crossing")
    cfg = make_config(world=EXAMPLE, npcs=2, method="failmaker", seed=1, **SMALL)
    full = Trainer(cfg, root / "full", progress=False)
    train_run(full)
    return root, cfg, full


def test_example_world_trains_and_resumes_exactly(example_run):
    root, cfg, full = example_run
    broken = Trainer(cfg, root / "broken", progress=False)
    crash_at(broken, 160)
    with pytest.raises(KeyboardInterrupt):
        train_run(broken)
    resumed = Trainer.resume(root / "broken", progress=False)
    assert resumed.episode == 128
    train_run(resumed)
    assert resumed.curve == full.curve
    assert (root / "broken" / "curve.csv").read_text() == (root / "full" / "curve.csv").read_text()


def test_example_world_evaluates_replays_catalogs_regresses_renders_from_another_folder(example_run, tmp_path):
    root, _, _ = example_run
    run = root / "full"
    # from another folder: the run finds its world by the absolute path it saved
    out = json.loads(cli("evaluate", run, "--episodes", "100", "--json", cwd=tmp_path).stdout)
    assert out["episodes"] == 100 and len(out["npc_failure_pct"]) == 2
    assert set(out["failure_kinds"]["player"]) >= {"hard_brake", "late", "npc"}
    index = json.loads((run / "scenarios" / "index.json").read_text())["scenarios"]
    assert index, "the example's FailMaker should make the car fail at least once in 100 episodes"
    rec = json.loads((run / "scenarios" / index[0]["file"]).read_text())
    assert rec["world"]["name"] == "crossing" and rec["world"]["import"].endswith("examples/crossing.py:CrossingWorld")
    assert len(rec["actions"]["player"][0]) == 1  # the car's action size, not 2
    res = cli("replay", run / "scenarios" / index[0]["file"], cwd=tmp_path)
    assert "trajectory identical" in res.stdout
    cli("catalog", run, cwd=tmp_path)
    assert json.loads((run / "catalog.json").read_text())
    res = cli(
        "regress",
        run,
        "--player",
        f"{ROOT / 'examples' / 'crossing.py'}:BrakingDriver",
        "--junit",
        tmp_path / "junit.xml",
        cwd=tmp_path,
        ok=False,
    )
    assert res.returncode == 1 and (tmp_path / "junit.xml").exists()  # the same driver still fails them
    cli("render", run / "scenarios" / index[0]["file"], "--out", tmp_path / "f.gif", cwd=tmp_path)
    assert (tmp_path / "f.gif").stat().st_size > 1000


def test_failure_still_is_the_failure_step_with_the_paths(example_run):
    from failmaker.analysis.render import failure_frame, frames
    from failmaker.evaluation.scenarios import load_scenario

    root, _, _ = example_run
    run = root / "full"
    if not (run / "scenarios" / "index.json").exists():
        cli("evaluate", run, "--episodes", "100")
    index = json.loads((run / "scenarios" / "index.json").read_text())["scenarios"]
    rec = load_scenario(run / "scenarios" / index[0]["file"])
    imgs = frames(rec, 200)
    still = failure_frame(rec, 200)
    assert np.array_equal(still, imgs[rec["failure"]["step"] + 1])
    assert not np.array_equal(still, imgs[0])


def test_check_world_command_passes_the_example_and_names_a_broken_point(tmp_path):
    res = cli("check-world", EXAMPLE, "--npcs", "2", "--episodes", "4")
    assert "every point holds" in res.stdout and res.stdout.count("PASS") == 6
    (tmp_path / "leaky.py").write_text(
        "import numpy as np\nfrom failmaker.envs.particle.world import ParticleWorld\n"
        "class LeakyWorld(ParticleWorld):\n    name = 'leaky'\n"
        "    def step(self, a0, a):\n        out = super().step(a0, a)\n"
        "        self.px = self.px + 1e-3 * self.px.mean()\n        return out\n"
    )
    res = cli("check-world", f"{tmp_path / 'leaky.py'}:LeakyWorld", "--npcs", "2", "--episodes", "4", ok=False)
    assert res.returncode == 1 and "FAIL  batch independence" in res.stdout, res.stdout
    assert "Traceback" not in res.stdout + res.stderr


def test_grid_cells_of_a_user_world_are_named_by_its_short_name():
    from failmaker.grid.jobs import Cell

    assert Cell("good", 2, 0).folder(EXAMPLE) == "crossing-good-n2-s0"
    assert Cell("good", 2, 0).folder("particle") == "particle-good-n2-s0"


def test_make_env_follows_the_pettingzoo_contract_with_a_mask():
    import failmaker

    env = failmaker.make_env("particle", npcs=3)
    full, info_full = env.reset(seed=4)
    part, info = env.reset(seed=4, options={"npcs_present": ["npc_1", "npc_3"]})
    assert env.agents == ["npc_1", "npc_3"] and set(part) == {"npc_1", "npc_3"}
    assert info["npc_1"]["player_distance"] == info_full["npc_1"]["player_distance"]  # same start whatever the mask
    obs, rew, term, trunc, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert set(infos) == {"npc_1", "npc_3"}
    assert {"player_failed", "npc_failed", "player_distance", "contact", "position"} <= set(infos["npc_1"])
    with pytest.raises(ValueError, match="unknown agents"):
        env.reset(seed=4, options={"npcs_present": ["npc_9"]})


def test_a_run_folder_without_scenarios_says_to_evaluate_first(tmp_path):
    from failmaker.evaluation.scenarios import ScenarioError, scenario_files

    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(ScenarioError, match="failmaker evaluate"):
        scenario_files(tmp_path)
