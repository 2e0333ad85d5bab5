"""The PettingZoo adapter (failmaker/envs/pettingzoo/world.py): a contract-following ParallelEnv
(tests/pz_toy.py) is a FailMaker world through `--world pettingzoo:...`: it passes check-world,
trains, evaluates, replays exactly and resumes; envs that break the contract get a WorldError."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from failmaker.envs import make_world
from failmaker.envs.pettingzoo.world import ABSENT_DISTANCE, EnvPlayer
from failmaker.envs.registry import canonical, world_spec
from failmaker.envs.rollout import replay_policy, rollout
from failmaker.errors import ConfigError, WorldError
from failmaker.evaluation.check import check_world, format_results
from failmaker.evaluation.metrics import personal_return
from failmaker.evaluation.scenarios import DivergenceError, replay, validate
from failmaker.players import load_player
from failmaker.training.pipeline import train_run
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer
from tests.helpers import crash_at
from tests.pz_toy import ToyEnv

ROOT = Path(__file__).resolve().parents[1]
TOY = ROOT / "tests" / "pz_toy.py"
WORLD = f"pettingzoo:{TOY}:ToyEnv"
CFG = dict(
    world=WORLD,
    npcs=2,
    episodes=96,
    parallel_episodes=32,
    batch_size=64,
    warmup=64,
    hidden=(16, 16),
    checkpoint_every=32,
    select_every=0,  # Algorithm 1: the adapter's tests need no validation (the fallback recipe's are elsewhere)
)


def broken(cls: str) -> str:
    return f"pettingzoo:{TOY}:{cls}"


# ---------------------------------------------------------------- registration and conformance
def test_spellings_route_to_the_adapter(monkeypatch):
    monkeypatch.chdir(ROOT)
    assert canonical("pettingzoo:tests/pz_toy.py:ToyEnv") == WORLD  # a file by its absolute path
    assert canonical("pettingzoo:tests.pz_toy:ToyEnv") == "pettingzoo:tests.pz_toy:ToyEnv"
    spec = world_spec("pettingzoo:tests/pz_toy.py:ToyEnv")
    assert spec.key == WORLD and not spec.builtin
    assert spec.name == "pz_toy_v0"  # the env's metadata name
    assert spec.hit_kinds == ("wall", "bump")  # the env's failure_kinds
    assert spec.hit_text["wall"] == "walks into the wall"
    assert spec.default_player == "failmaker.envs.pettingzoo.world:EnvPlayer"
    # the env's own, and no warm start: its NPC observations do not declare that they grow with N
    assert spec.train_defaults == {"episodes": 96, "hidden": (16, 16), "warm_start": ""}
    assert spec.cls.action_dim == 2 and spec.cls.player_action_dim == 1
    # the env's constructor parameters with JSON-able defaults are the world options
    opts = spec.cls.default_config(2)
    assert opts == {
        "npcs": 2,
        "horizon": 25,
        "end_on_player_failure": True,
        "radius": 0.2,
        "npc_speed": 0.12,
        "player_speed": 0.08,
        "keep_away": 0.5,
        "player": None,
    }
    w = spec.make(2, {"radius": 0.3, "horizon": 10})
    kwargs = {k: v for k, v in opts.items() if k != "end_on_player_failure"}  # not a ToyEnv parameter
    assert w.env_kwargs() == {**kwargs, "radius": 0.3, "horizon": 10}  # passed to ToyEnv(npcs=2, ...)
    assert w._envs[0].radius == 0.3 and w._envs[0].horizon == 10 and w.cfg.horizon == 10
    with pytest.raises(ConfigError, match="unknown world option"):
        spec.make(2, {"radiu": 0.3})


@pytest.mark.parametrize(
    "world,npcs",
    [
        ("pettingzoo:tests/pz_toy.py:ToyEnv", 2),
        ("pettingzoo:tests.pz_toy:ToyEnv", 1),
        ("pettingzoo:tests/pz_toy.py:ToyEnv", 3),
    ],
)
def test_check_world_passes_every_point(monkeypatch, world, npcs):
    monkeypatch.chdir(ROOT)
    results = check_world(world, npcs=npcs)
    assert all(r.ok for r in results), format_results(results)


def test_the_adapter_plays_the_env_as_a_direct_loop_would():
    """Seeds, action scaling (Box [-0.12, 0.12]), positions, rewards, contact/hit mapping and the
    distance timing, against ToyEnv stepped by hand."""
    w = make_world(WORLD, 2)
    player = load_player(None, WORLD)
    init = w.sample_initial_states(np.random.default_rng(5), 24)
    assert set(init) == {"seed"} and init["seed"].shape == (24, 3)
    assert np.all(init["seed"] == init["seed"][:, :1]) and np.all(init["seed"] == np.floor(init["seed"]))
    chase = lambda obs, t: np.clip(10 * obs[:, :, 4:6], -1, 1)  # toward the player
    ep = rollout(w, player, init, chase)
    assert ep.player_failed.any() and np.all(ep.act0 == 0.0)
    env = ToyEnv(npcs=2)
    for b in range(24):
        obs, infos = env.reset(seed=int(init["seed"][b, 0]), options={"npcs_present": ["npc_0", "npc_1"]})
        L = int(ep.length[b])
        for t in range(L):
            assert ep.px[b, t, 0] == env.p[0] and ep.py[b, t, 1] == env.q[0, 1]
            assert np.array_equal(ep.obs[b, t, 1], obs["npc_1"])
            assert ep.dist[b, t, 0] == infos["npc_0"]["player_distance"]  # the state a_t was chosen from
            acts = {}
            for i, a in enumerate(env.possible_agents):  # [-1, 1] -> the Box [low, high], in its dtype
                box = env.action_space(a)
                lo, hi = box.low.astype(np.float64), box.high.astype(np.float64)
                acts[a] = (lo + (ep.act[b, t, i] + 1) * 0.5 * (hi - lo)).astype(box.dtype)
                assert box.contains(acts[a])
            obs, rew, terms, truncs, infos = env.step(acts)
            assert list(ep.r_hat[b, t]) == [rew["npc_0"], rew["npc_1"]]
            for i, a in enumerate(env.possible_agents):
                contact = infos[a]["contact"]
                assert ep.touch[b, t, 0, i + 1] == ep.touch[b, t, i + 1, 0] == contact
                kind = infos[a]["npc_failure_kind"]
                want = 0 if contact or kind is None else 1 + ToyEnv.failure_kinds.index(kind)
                assert ep.hit[b, t, i + 1] == want
            wall = infos["npc_0"]["failure_kind"] == "wall" and not ep.touch[b, t, 0].any()
            assert ep.hit[b, t, 0] == (1 if wall else 0)
        assert ep.player_failed[b] == any(terms.values())
        assert bool(w.finished()[b]) == (not env.agents)
    assert np.all(ep.goal_distance >= 0) and ep.goal_distance.any()


def test_personal_return_counts_the_missing_steps_at_the_envs_idle_reward():
    """Episodes that end early: without `idle_reward` infos the missing steps count nothing; with
    them, each counts the env's idle reward of the last state (here -goal distance)."""
    init = make_world(WORLD, 2).sample_initial_states(np.random.default_rng(5), 24)
    chase = lambda obs, t: np.clip(10 * obs[:, :, 4:6], -1, 1)
    plain = rollout(make_world(WORLD, 2), load_player(None, WORLD), init, chase)
    idles = rollout(make_world(broken("Idles"), 2), load_player(None, WORLD), init, chase)
    T = make_world(WORLD, 2).cfg.horizon
    missing = T - plain.length
    assert missing.any() and np.array_equal(plain.r_hat, idles.r_hat)
    played = (plain.r_hat * plain.active[:, :, None]).sum(axis=1)
    assert np.array_equal(personal_return(plain, T), played)
    assert np.all(idles.idle_reward == -idles.goal_distance)
    assert np.allclose(personal_return(idles, T), played - missing[:, None] * idles.goal_distance)


def test_absent_npcs_are_zero_and_never_fail():
    w = make_world(WORLD, 3)
    init = w.sample_initial_states(np.random.default_rng(1), 6)
    present = np.ones((6, 4), dtype=bool)
    present[:, 2] = False
    ep = rollout(w, load_player(None, WORLD), init, lambda o, t: np.ones((6, 3, 2)), present=present)
    assert np.all(ep.obs[:, :, 1] == 0.0) and np.all(ep.r_hat[:, :, 1] == 0.0)
    assert not ep.touch[:, :, 2].any() and not ep.hit[:, :, 2].any() and not ep.npc_failed[:, 1].any()
    assert np.all(ep.px[:, :, 2] == 0.0)
    assert np.all(w.player_npc_distance()[:, 1] == ABSENT_DISTANCE)
    assert np.all(ep.obs0[:, :, 4 + 3 + 2] == 0.0) and np.all(ep.obs0[:, 0, 4 + 2] == 1.0)  # present flags
    assert all("npc_1" not in env.agents for env in w._envs[:6])


def test_env_player_is_zeros():
    assert np.array_equal(EnvPlayer().act_batch(np.ones((3, 7))), np.zeros((3, 1)))


# -------------------------------------------------------------------------------- bad input
def test_env_that_ignores_npcs_present_is_a_clear_error():
    w = make_world(broken("IgnoresMask"), 2)
    init = w.sample_initial_states(np.random.default_rng(0), 2)
    w.reset(init)  # everybody present: fine
    with pytest.raises(WorldError, match=r"IgnoresMask.*npcs_present.*\['npc_0'\] still take part"):
        w.reset(init, np.array([[True, False, True]] * 2))
    res = {r.name: r for r in check_world(broken("IgnoresMask"), npcs=2)}
    assert not res["presence mask"].ok and "npcs_present" in res["presence mask"].detail


def test_env_whose_infos_lack_player_failed_is_a_clear_error():
    w = make_world(broken("NoPlayerFailed"), 2)
    w.reset(w.sample_initial_states(np.random.default_rng(0), 2))
    with pytest.raises(WorldError, match=r"NoPlayerFailed.*step 0.*lacks 'player_failed'"):
        w.step(np.zeros((2, 1)), np.zeros((2, 2, 2)))
    res = {r.name: r for r in check_world(broken("NoPlayerFailed"), npcs=2)}
    assert not res["shapes"].ok and "player_failed" in res["shapes"].detail


def test_nondeterministic_env_fails_determinism():
    res = {r.name: r for r in check_world(broken("Unseeded"), npcs=2)}
    assert res["shapes"].ok and not res["determinism"].ok


def test_not_a_parallel_env_and_bad_kinds(tmp_path):
    f = tmp_path / "bad.py"
    f.write_text(
        "class NoStep:\n    def __init__(self, npcs=1): pass\n"
        "    def reset(self, seed=None, options=None): pass\n"
        "from tests.pz_toy import ToyEnv\n"
        "class BadKinds(ToyEnv):\n    failure_kinds = ('npc',)\n"
        "class NeedsArg(ToyEnv):\n    def __init__(self, npcs=1, size=None, *, level):\n"
        "        super().__init__(npcs)\n"
    )
    with pytest.raises(WorldError, match="NoStep.*no step"):
        world_spec(f"pettingzoo:{f}:NoStep")
    with pytest.raises(WorldError, match="BadKinds.*failure_kinds"):
        world_spec(f"pettingzoo:{f}:BadKinds")
    with pytest.raises(WorldError, match="NeedsArg.*'level' has no default"):
        world_spec(f"pettingzoo:{f}:NeedsArg")
    with pytest.raises(WorldError, match="PettingZoo env.*no attribute 'Nope'"):
        world_spec(f"pettingzoo:{f}:Nope")


# ------------------------------------------------------------------------- worker processes
def test_worker_processes_give_the_in_process_episodes():
    res = check_world(broken("Chatty"), npcs=2, world_opts={"env_workers": 2}, episodes=6)
    assert all(r.ok for r in res), format_results(res)
    B = 10
    init = make_world(WORLD, 3).sample_initial_states(np.random.default_rng(2), B)
    present = np.ones((B, 4), dtype=bool)
    present[::3, 2] = False
    acts = np.random.default_rng(3).uniform(-1.2, 1.2, (B, 25, 3, 2))
    eps = []
    # in-process, 3 worker processes, 2 Ray actors (a local Ray instance)
    for opts in ({}, {"env_workers": 3}, {"env_workers": 2, "env_ray": "local"}):
        w = make_world(WORLD, 3, opts)
        assert w.cfg.to_dict() == make_world(WORLD, 3).cfg.to_dict()  # not a world option that is saved
        eps.append(rollout(w, load_player(None, WORLD), init, replay_policy(acts), present=present))
        assert (w._envs == []) == bool(opts)  # the copies live in the workers or actors
        if "env_ray" in opts:
            assert len(w._runner.actors) == 2
            with pytest.raises(WorldError, match=r"NoPlayerFailed.*lacks 'player_failed'"):
                bad = make_world(broken("NoPlayerFailed"), 2, opts)
                bad.reset(bad.sample_initial_states(np.random.default_rng(0), 4))
                bad.step(np.zeros((4, 1)), np.zeros((4, 2, 2)))
            bad.close()
        w.close()
    for ep in eps[1:]:
        for f in (
            "px",
            "py",
            "obs0",
            "obs",
            "r_hat",
            "dist",
            "touch",
            "hit",
            "active",
            "player_fail_step",
            "goal_distance",
            "idle_reward",
        ):
            assert np.array_equal(getattr(eps[0], f), getattr(ep, f)), f


def test_worker_errors_name_the_env_and_the_contract_point():
    w = make_world(broken("NoPlayerFailed"), 2, {"env_workers": 2})
    w.reset(w.sample_initial_states(np.random.default_rng(0), 4))
    with pytest.raises(WorldError, match=r"NoPlayerFailed.*lacks 'player_failed'"):
        w.step(np.zeros((4, 1)), np.zeros((4, 2, 2)))
    w.close()
    w = make_world(broken("IgnoresMask"), 2, {"env_workers": 2})
    with pytest.raises(WorldError, match=r"IgnoresMask.*npcs_present"):
        w.reset(w.sample_initial_states(np.random.default_rng(0), 4), np.array([[True, False, True]] * 4))
    w.close()
    with pytest.raises(WorldError, match="env_workers must be an integer >= 0"):
        make_world(WORLD, 2, {"env_workers": -1})
    with pytest.raises(ConfigError, match="env_ray must be a string"):  # by its default's type (envs/base.py)
        make_world(WORLD, 2, {"env_ray": 3})


def test_ray_on_a_world_that_is_not_pettingzoo_is_a_clear_error():
    res = subprocess.run(
        [sys.executable, "-m", "failmaker.cli", "train", "--world", "particle", "--ray", "local", "--episodes", "1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert res.returncode == 2 and "--ray runs a PettingZoo world's env copies" in res.stderr
    assert "Traceback" not in res.stderr


# ------------------------------------------------------------------- train, evaluate, replay
@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pz") / "run"
    trainer = Trainer(make_config(**CFG), out, progress=False)
    train_run(trainer)
    return out, trainer


def test_trains_evaluates_and_replays_exactly(run):
    out, trainer = run
    assert trainer.episode == 96 and trainer.updates > 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["train"]["world"] == WORLD and saved["world"]["radius"] == 0.2
    cli = [sys.executable, "-m", "failmaker.cli"]
    res = subprocess.run(
        cli + ["evaluate", str(out), "--episodes", "50", "--json"], capture_output=True, text=True, timeout=600, cwd="/"
    )  # another folder: the run finds its world by the saved path
    assert res.returncode == 0, res.stderr
    m = json.loads(res.stdout)
    assert m["episodes"] == 50 and 0 < m["player_failure_pct"] <= 100
    assert set(m["failure_kinds"]["player"]) >= {"wall", "bump", "npc"}
    scenarios = sorted(p for p in (out / "scenarios").glob("*.json") if p.name != "index.json")
    assert scenarios
    record = json.loads(scenarios[0].read_text())
    assert record["world"]["import"] == WORLD and set(record["initial_state"]) == {"seed"}
    res = subprocess.run(cli + ["replay", str(scenarios[0])], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    assert "trajectory identical" in res.stdout
    record["world"]["import"] = broken("Unseeded")  # the same record played in an env that jitters
    with pytest.raises(DivergenceError, match=r"replay diverged from the record at state 1 .*not deterministic"):
        replay(validate(record))


def test_training_with_the_copies_in_ray_actors_is_the_same_training(run, tmp_path):
    """`train --ray local`: the same trainer, CI re-runs with masks through the actors, the same networks."""
    _, plain = run
    cli = [
        sys.executable,
        "-m",
        "failmaker.cli",
        "train",
        "--world",
        WORLD,
        "--npcs",
        "2",
        "--quiet",
        "--ray",
        "local",
        "--world-opt",
        "env_workers=2",
        "--out",
        str(tmp_path / "ray"),
    ]
    for k, v in CFG.items():
        if k not in ("world", "npcs"):
            cli += [f"--{k.replace('_', '-')}", ",".join(map(str, v)) if isinstance(v, tuple) else str(v)]
    res = subprocess.run(cli, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    saved = json.loads((tmp_path / "ray" / "config.json").read_text())
    assert saved["train"]["world_config"] == {"env_workers": 2, "env_ray": "local"}
    ck = torch.load(tmp_path / "ray" / "checkpoints" / "final.pt", weights_only=True)
    mine = plain.agent.state_dict()
    assert ck["episode"] == 96
    assert ck["maddpg"]["actors"].keys() == mine["actors"].keys()
    for k, v in ck["maddpg"]["actors"].items():
        assert torch.equal(v, mine["actors"][k]), k


def test_resume_after_a_crash_continues_exactly(run, tmp_path):
    _, full = run
    broken_run = Trainer(make_config(**CFG), tmp_path / "broken", progress=False)
    crash_at(broken_run, 64)
    with pytest.raises(KeyboardInterrupt):
        train_run(broken_run)
    resumed = Trainer.resume(tmp_path / "broken", progress=False)
    assert resumed.episode == 64
    train_run(resumed)
    assert resumed.curve == full.curve and resumed.updates == full.updates
    for p, q in zip(resumed.agent.critics.parameters(), full.agent.critics.parameters()):
        assert torch.equal(p, q)


def test_an_env_that_cannot_draw_still_renders_and_reports(tmp_path):
    """An env whose metadata lists rgb_array but that has no render() (PettingZoo's base class raises
    NotImplementedError): its records are drawn as dots with a one-line warning, and check-world says so."""
    cli = [sys.executable, "-m", "failmaker.cli"]
    world, out = broken("DrawsBadly"), tmp_path / "run"
    run = lambda *a: subprocess.run(cli + [*map(str, a)], capture_output=True, text=True, timeout=600)
    res = run(
        "train", "--world", world, "--npcs", "2", "--episodes", "32", "--select-every", "0", "--out", out, "--quiet"
    )
    assert res.returncode == 0, res.stderr
    assert run("evaluate", out, "--episodes", "40").returncode == 0
    scenario = next(p for p in (out / "scenarios").glob("*.json") if p.name != "index.json")
    res = run("render", scenario, "--out", tmp_path / "f.gif")
    assert res.returncode == 0 and (tmp_path / "f.gif").stat().st_size > 0, res.stderr
    assert "Traceback" not in res.stderr
    assert [line for line in res.stderr.splitlines() if "render() failed" in line] == [
        "warning: DrawsBadly: render() failed (NotImplementedError: no message); drawing the record as dots and paths"
    ]
    res = run("report", out, "--out", tmp_path / "r.html", "--episodes", "40")
    assert res.returncode == 0 and (tmp_path / "r.html").is_file() and "Traceback" not in res.stderr, res.stderr
    res = run("check-world", world, "--npcs", "2")
    assert res.returncode == 0 and "NOTE  drawing" in res.stdout and "render() failed" in res.stdout


def test_a_world_whose_observations_do_not_grow_warm_starts_only_from_as_many_npcs(run, tmp_path):
    """The fallback recipe starts N >= 2 from the lone attack only where a world says its NPC
    observations grow with N; a source with as many NPCs (e.g. a Good Agent's run) reads the same ones."""
    out, trainer = run
    assert make_config(**{**CFG, "select_every": None}).warm is None  # no 'n1' warm start by default here
    cfg = make_config(**{**CFG, "method": "good", "warm_start": str(out), "episodes": 32})
    warm = Trainer(cfg, tmp_path / "warm", progress=False)
    train_run(warm)
    assert warm.episode == 32 and json.loads((tmp_path / "warm" / "config.json").read_text())["train"]["warm"]
    with pytest.raises(ConfigError, match="npc_obs_grows"):
        train_run(Trainer(make_config(**{**CFG, "warm_start": "n1"}), tmp_path / "n1", progress=False))
