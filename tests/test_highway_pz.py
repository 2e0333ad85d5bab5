"""highway-env scenes as PettingZoo worlds (failmaker/envs/highway/scenes.py): `--world highway-intersection`
and `--world highway-multilane` resolve through the registry, follow the env contract (check-world),
remove absent NPCs from the road, report failures consistently, train and replay exactly.
The tests marked slow (training, evaluation, replay) take most of this file's time."""

import json

import numpy as np
import pytest

from failmaker.envs.highway.scenes import IntersectionEnv, MultilaneEnv
from failmaker.envs.registry import canonical, world_spec
from failmaker.evaluation.check import check_world, format_results
from failmaker.evaluation.scenarios import load_scenario, replay, scenario_files
from failmaker.training.pipeline import train_run
from failmaker.training.setup import make_config
from failmaker.training.trainer import Trainer

WORLDS = {"highway-intersection": IntersectionEnv, "highway-multilane": MultilaneEnv}


@pytest.mark.parametrize("name", sorted(WORLDS))
def test_names_resolve_to_the_pettingzoo_envs(name):
    cls = WORLDS[name]
    key = canonical(name)
    assert key == f"pettingzoo:failmaker.envs.highway.scenes:{cls.__name__}"
    spec = world_spec(name)
    assert spec is world_spec(key) and not spec.builtin  # not in the scenario schema's built-in worlds
    assert spec.name == name and spec.hit_kinds == ("crash", "late")
    assert spec.cls.action_dim == 2 and spec.default_player == "failmaker.envs.pettingzoo.world:EnvPlayer"
    opts = spec.cls.default_config(2)
    assert opts["horizon"] == 30 and opts["dt"] == 0.5 and "render_mode" not in opts
    json.dumps(opts)


@pytest.mark.parametrize("name", sorted(WORLDS))
def test_check_world_passes_every_point(name):
    results = check_world(name, npcs=2, episodes=2)
    assert all(r.ok for r in results), format_results(results)


def zero_action_crashes(env, episodes: int) -> int:
    """NPC failures over `episodes` scenes (reset seeds 0, 1, ...) with every NPC at the zero action."""
    crashes = 0
    for seed in range(episodes):
        env.reset(seed=seed)
        while env.agents:
            _, _, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
            crashes += sum(bool(i["npc_failed"]) for i in infos.values())
    return crashes


def test_idm_npcs_add_their_command_to_highway_envs_idm_law_and_keep_off_each_other(monkeypatch):
    from highway_env.vehicle.behavior import IDMVehicle
    from highway_env.vehicle.kinematics import Vehicle

    env = MultilaneEnv(npcs=2)  # npc_drive="idm", the default
    env.reset(seed=4)
    v = env.npcs[0]
    assert v.drive == "idm" and v.target_speed == env.npc_speed
    front, rear = v.road.neighbour_vehicles(v, v.lane_index)
    idm = float(np.clip(IDMVehicle.acceleration(v, v, front, rear), -v.ACC_MAX, v.ACC_MAX))
    assert v.idm_acceleration() == idm
    seen = []
    v.act({"acceleration": 1.5, "steering": 0.0})  # the policy's command, kept for the sub-steps
    orig = Vehicle.act
    monkeypatch.setattr(Vehicle, "act", lambda self, action=None: seen.append(action) or orig(self, action))
    v.act()  # a simulation sub-step: lane keeping, IDM + the command
    monkeypatch.undo()
    assert seen[0]["acceleration"] == pytest.approx(1.5 + idm)
    # zero actions: the IDM NPCs drive like background cars
    crashes = {drive: zero_action_crashes(MultilaneEnv(npcs=2, npc_drive=drive), 12) for drive in ("raw", "idm")}
    assert crashes["idm"] == 0 and crashes["raw"] > 0, crashes
    with pytest.raises(ValueError, match="npc_drive must be one of 'raw', 'idm', got 'fast'"):
        MultilaneEnv(npc_drive="fast")
    with pytest.raises(ValueError, match="npc_drive must be one of 'raw', 'idm', got 'yield'"):
        MultilaneEnv(npc_drive="yield")  # (no intersection to yield at)
    # runs and records from before the option rebuild with the raw NPCs they were made with
    assert world_spec("highway-intersection").saved_options({"npcs": 2, "horizon": 30})["npc_drive"] == "raw"


def test_yielding_npcs_wait_at_the_intersection_for_crossing_cars_and_keep_off_them():
    from failmaker.envs.highway.vehicles import yield_gap

    env = IntersectionEnv(npcs=1, npc_drive="yield")
    env.reset(seed=3)
    v, p = env.npcs[0], env.player
    assert v.drive == "yield"
    env.hw.road.vehicles = [v]  # alone on the road: nothing to wait for
    assert yield_gap(v) is None
    lane = env.hw.road.network.get_lane(("ir0", "il1", 0))  # the player's left turn crosses it
    p.lane_index, p.lane, p.position = ("ir0", "il1", 0), lane, lane.position(8.0, 0.0)
    env.hw.road.vehicles = [v, p]
    gap = yield_gap(v)
    assert gap == pytest.approx(v.lane.length - v.lane.local_coordinates(v.position)[0] - v.LENGTH / 2)
    assert v.idm_acceleration() < 0 or v.speed == 0  # it brakes for the entry
    v.speed = 40.0  # too fast to stop before the entry: committed
    assert yield_gap(v) is None
    # zero actions: highway-env's IDM NPCs run into crossing cars, yielding ones do not
    crashes = {drive: zero_action_crashes(IntersectionEnv(npcs=3, npc_drive=drive), 16) for drive in ("idm", "yield")}
    assert crashes["yield"] == 0 and crashes["idm"] > 0, crashes


@pytest.mark.parametrize("cls", [IntersectionEnv, MultilaneEnv])
def test_observations_are_highway_envs_kinematics(cls):
    """The pandas-free Kinematics gives exactly what highway-env's MultiAgentObservation gives."""
    env = cls(npcs=3, vehicles_count=3)
    rng = np.random.default_rng(0)
    n = 0
    for seed in range(3):
        obs, _ = env.reset(seed=seed, options={"npcs_present": env.possible_agents[seed % 2 :]})
        while True:
            ref = env.hw.observation_type.observe()
            assert list(obs) == env.possible_agents[seed % 2 :] and len(ref) == len(obs)
            for r, o in zip(ref, obs.values()):
                assert o.dtype == np.float32 and np.array_equal(r, o)
                n += 1
            if not env.agents:
                break
            obs, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    assert n > 20


@pytest.mark.parametrize("cls", [IntersectionEnv, MultilaneEnv])
def test_absent_npcs_are_off_the_road_and_change_no_initial_state(cls):
    env = cls(npcs=3, vehicles_count=3)
    obs_all, info_all = env.reset(seed=7)
    road_all = [(type(v).__name__, tuple(v.position), v.speed) for v in env.hw.road.vehicles]
    npc_state = [(tuple(v.position), v.speed, v.heading) for v in env.npcs]
    obs, infos = env.reset(seed=7, options={"npcs_present": ["npc_1"]})
    assert env.agents == ["npc_1"] and list(obs) == ["npc_1"] and list(infos) == ["npc_1"]
    absent = [env.npcs[0], env.npcs[2]]
    assert not any(v in env.hw.road.vehicles for v in absent)
    assert env.hw.controlled_vehicles == [env.npcs[1]]
    # the same scene from the seed, less the absent NPCs
    kept = [s for s in road_all if s[1] not in (npc_state[0][0], npc_state[2][0])]
    assert [(type(v).__name__, tuple(v.position), v.speed) for v in env.hw.road.vehicles] == kept
    assert [(tuple(v.position), v.speed, v.heading) for v in env.npcs] == npc_state
    assert infos["npc_1"]["player_distance"] == info_all["npc_1"]["player_distance"]
    # nobody observes them: npc_1 sees fewer vehicles than with everybody present, all of them on the road
    present_rows = lambda o: int((o[:, 0] > 0).sum())
    assert present_rows(obs["npc_1"]) <= present_rows(obs_all["npc_1"])
    assert present_rows(obs["npc_1"]) <= len(env.hw.road.vehicles)
    for _ in range(3):
        obs, *_ = env.step({"npc_1": np.array([1.0, 0.0])})
        assert all(v.position.tolist() == list(s[0]) for v, s in zip(absent, [npc_state[0], npc_state[2]]))


def test_episodes_do_not_depend_on_what_ran_before():
    """No highway-env class attribute or global RNG leaks between scenes, envs or episodes."""

    def episode(env, seed):
        env.reset(seed=seed)
        acts = np.random.default_rng(seed)
        out = []
        while env.agents:
            _, rew, _, _, infos = env.step({a: acts.uniform(-1, 1, 2) for a in env.agents})
            out.append((env.player.position.tolist(), [v.position.tolist() for v in env.npcs], rew))
        return out

    fresh = episode(IntersectionEnv(npcs=2, vehicles_count=2), 5)
    used = IntersectionEnv(npcs=2, vehicles_count=2)
    episode(used, 6)
    episode(MultilaneEnv(npcs=3, vehicles_count=4), 5)
    np.random.seed(123)
    assert episode(used, 5) == fresh


def _scan(env, seeds, horizon):
    """Zero-action episodes: every step's infos checked against the vehicles; the failures seen."""
    seen = set()
    for seed in seeds:
        env.reset(seed=seed)
        crashed = {a: False for a in env.possible_agents}
        while env.agents:
            obs, rew, terms, truncs, infos = env.step({a: np.zeros(2) for a in env.agents})
            pf = {i["player_failed"] for i in infos.values()}
            assert len(pf) == 1  # the same in every NPC's info
            for i, (a, info) in enumerate(infos.items()):
                v = env.npcs[env.possible_agents.index(a)]
                assert info["player_distance"] == pytest.approx(np.hypot(*(v.position - env.player.position)))
                if info["contact"]:
                    seen.add("contact")
                    assert info["player_failed"] and info["npc_failed"] and env.player.crashed and v.crashed
                    assert info["player_distance"] < 2 * v.diagonal
                if info["npc_failed"]:
                    assert v.crashed and info["npc_failure_kind"] == "crash"
                    # the collision penalty, unless it had crashed before (the player ran into it)
                    assert rew[a] <= -env.collision_penalty if not crashed[a] else rew[a] == 0.0
                    if not info["contact"]:
                        seen.add("npc crash")
                elif crashed[a]:
                    assert rew[a] == 0.0  # a crashed NPC stays, stopped, with no reward
                else:
                    assert -1.0 <= rew[a] <= 0.0
                crashed[a] = crashed[a] or info["npc_failed"]
            info = next(iter(infos.values()))
            if info["player_failed"] and not any(i["contact"] for i in infos.values()):
                seen.add(info["failure_kind"])
                if info["failure_kind"] == "crash":
                    assert env.player.crashed
                else:
                    assert info["failure_kind"] == "late" and env.t == horizon and not env._arrived()
                    assert not env.player.crashed
            if info["player_failed"] or env._arrived():
                assert not env.agents  # the episode ends for everybody
                assert all(terms.values()) == (env.player.crashed or env._arrived()) and terms
        if not env.player.crashed and env._arrived():
            seen.add("arrived")
    return seen


def test_failures_are_the_players_and_the_npcs_own():
    env = IntersectionEnv(npcs=2, vehicles_count=3)
    seen = _scan(env, range(16), env.horizon)
    assert seen >= {"contact", "npc crash", "crash", "late", "arrived"}, seen
    env = MultilaneEnv(npcs=2)
    assert "arrived" in _scan(env, range(4), env.horizon)


def test_render_gives_rgb_frames():
    env = IntersectionEnv(npcs=2, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8 and frame.std() > 0
    env.close()


# ---------------------------------------------------------------- train, evaluate, replay (slow)
@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("highway") / "run"
    cfg = make_config(
        world="highway-intersection",
        npcs=2,
        episodes=64,
        parallel_episodes=16,
        batch_size=32,
        warmup=32,
        hidden=(16, 16),
        checkpoint_every=32,
        select_every=0,  # Algorithm 1: this tests the scene, not the fallback recipe's selection
    )
    trainer = Trainer(cfg, out, progress=False)
    train_run(trainer)
    return out, trainer


@pytest.mark.slow
def test_training_smoke_run(trained):
    out, trainer = trained
    assert trainer.episode == 64 and trainer.updates > 0
    saved = json.loads((out / "config.json").read_text())
    assert saved["train"]["world"] == "pettingzoo:failmaker.envs.highway.scenes:IntersectionEnv"
    assert saved["world"]["vehicles_count"] == 0 and "env_workers" not in saved["world"]


@pytest.mark.slow
def test_a_recorded_episode_replays_exactly(trained):
    from failmaker.evaluation.evaluate import evaluate

    out, _ = trained
    m = evaluate(out, episodes=12, seed=3)
    assert m["episodes"] == 12 and m["player_failure_pct"] > 0
    files = scenario_files(out / "scenarios")
    assert files
    record = load_scenario(files[0])
    assert record["world"]["import"] == "pettingzoo:failmaker.envs.highway.scenes:IntersectionEnv"
    res = replay(record)
    assert res.same and res.positions_equal


@pytest.mark.slow
def test_a_record_is_drawn_by_highway_envs_renderer(trained, tmp_path):
    """`render` replays the record in an env built with render_mode="rgb_array": one frame per
    state, each the env's own picture (not FailMaker's dots) and the same as rendering it by hand."""
    from failmaker.analysis.render import frames, write_animation

    out, _ = trained
    record = load_scenario(scenario_files(out / "scenarios")[0])
    imgs = frames(record)
    assert len(imgs) == record["steps"] + 1
    env = IntersectionEnv(npcs=2, render_mode="rgb_array")
    env.reset(seed=int(record["initial_state"]["seed"][0]), options={"npcs_present": ["npc_0", "npc_1"]})
    first = env.render()
    env.close()
    assert imgs[0].shape == first.shape and np.array_equal(imgs[0], first)
    assert not np.array_equal(imgs[0], imgs[-1])  # the cars moved
    gif = write_animation(record, tmp_path / "failure.gif")
    assert gif.stat().st_size > 1000
