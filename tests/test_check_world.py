"""failmaker.evaluation.check: the built-in worlds pass every point; broken worlds fail the point they break."""

import textwrap

import pytest

from failmaker.errors import ConfigError
from failmaker.evaluation.check import POINTS, REQUIRES, CheckResult, check_world, format_results

# Broken worlds, each breaking one contract point; loaded as 'path/to/file.py:Class'.
BROKEN = textwrap.dedent('''
    import numpy as np

    from failmaker.envs.base import World
    from failmaker.envs.particle.world import ParticleConfig, ParticleWorld


    class GlobalNoise(ParticleWorld):
        """Steps with NumPy's global (unseeded) RNG: not deterministic."""

        def step(self, a0, a):
            out = super().step(a0, a)
            self.px = np.where(self.present, self.px + 1e-4 * np.random.standard_normal(self.px.shape), self.px)
            return out


    class KeepsInit(ParticleWorld):
        """Writes its state back into the initial-state arrays it was given."""

        def reset(self, init, present=None):
            super().reset(init, present)
            self._init = init

        def step(self, a0, a):
            out = super().step(a0, a)
            self._init["px"][...] = self.px
            return out


    class Coupled(ParticleWorld):
        """The player drifts by the batch mean of the players' x: copies influence each other."""

        def step(self, a0, a):
            out = super().step(a0, a)
            self.px = self.px.copy()
            self.px[:, 0] += 0.01 * self.px[:, 0].mean()
            return out


    class SeesAbsent(ParticleWorld):
        """npc_obs ignores the present mask: NPCs see absent NPCs."""

        def npc_obs(self):
            saved = self.present
            self.present = np.ones_like(saved)
            try:
                return super().npc_obs()
            finally:
                self.present = saved


    class MovesAbsent(ParticleWorld):
        """Absent NPCs drift (they touch nothing and nobody sees them)."""

        def step(self, a0, a):
            out = super().step(a0, a)
            self.px = np.where(self.present, self.px, self.px + 0.01)
            return out


    class NanReward(ParticleWorld):
        def step(self, a0, a):
            r_hat, touch, hit = super().step(a0, a)
            r_hat = r_hat.copy()
            r_hat[:, 0] = np.nan
            return r_hat, touch, hit


    class ShortNpcObs(ParticleWorld):
        def npc_obs(self):
            return super().npc_obs()[:, :, :-1]


    class RaisingGoal(ParticleWorld):
        def goal_distance_at(self, x, y):
            raise RuntimeError("no goals here")


    class NoBatchOfOne(ParticleWorld):
        """Fails when it steps a single copy (what a CI re-run does)."""

        def step_xy(self, ax, ay):
            if self.B == 1:
                raise ValueError("cannot step a batch of one")
            return super().step_xy(ax, ay)


    class NotJsonConfig(ParticleConfig):
        def to_dict(self):
            return {**super().to_dict(), "scale": np.float32(1.0)}


    class NotJsonWorld(ParticleWorld):
        Config = NotJsonConfig


    class NoStep(World):
        """Everything but step."""

        name = "nostep"
        Config = ParticleConfig
        hit_kinds = ("wall",)
        default_player = "failmaker.players.particle:GoalSeeker"
        __init__ = ParticleWorld.__init__
        sample_initial_states = ParticleWorld.sample_initial_states
        reset = ParticleWorld.reset
        player_obs = ParticleWorld.player_obs
        npc_obs = ParticleWorld.npc_obs
        positions = ParticleWorld.positions
        player_npc_distance = ParticleWorld.player_npc_distance
        goal_distance_at = ParticleWorld.goal_distance_at
''')


@pytest.fixture(scope="module")
def broken(tmp_path_factory):
    path = tmp_path_factory.mktemp("worlds") / "broken_worlds.py"
    path.write_text(BROKEN)
    return lambda cls: f"{path}:{cls}"


def by_name(results):
    """The contract points' results by name (the reports after them, when loads passed, left out)."""
    from failmaker.evaluation.check_points import REPORTS

    names = [r.name for r in results]
    assert names in (list(POINTS), [*POINTS, *REPORTS])
    assert all(isinstance(r, CheckResult) and r.detail for r in results)
    return {r.name: r for r in results if r.name in POINTS}


def test_every_point_has_one_check():
    from failmaker.evaluation.check_points import CHECKS

    assert tuple(CHECKS) == POINTS and all(callable(f) for f in CHECKS.values())
    assert set(REQUIRES) <= set(POINTS) and set(REQUIRES.values()) <= set(POINTS)


def dependents(point):
    """Points skipped when `point` fails (directly or through another point)."""
    out = set()
    for name in POINTS:
        need = REQUIRES.get(name)
        if need == point or need in out:
            out.add(name)
    return out


def assert_fails_only(results, point, *words):
    """`point` fails with all `words` in its detail, the points needing it are skipped naming it,
    and every other point passes."""
    res = by_name(results)
    assert not res[point].ok, format_results(results)
    for w in words:
        assert w in res[point].detail, res[point].detail
    skipped = dependents(point)
    for name, r in res.items():
        if name in skipped:
            assert not r.ok and r.detail == f"skipped: {point} failed", format_results(results)
        elif name != point:
            assert r.ok, format_results(results)


@pytest.mark.parametrize("world, npcs, episodes", [("particle", 1, 8), ("particle", 3, 6), ("driving", 2, 3)])
def test_builtin_worlds_pass_every_point(world, npcs, episodes):
    results = check_world(world, npcs, episodes=episodes)
    assert all(r.ok for r in results), format_results(results)
    text = format_results(results).splitlines()
    assert len(text) == len(POINTS) + 2 and all(line.startswith("PASS") for line in text[: len(POINTS)])
    assert text[-2].startswith("INFO  zero action") and "some NPC failed in 0.0 %" in text[-2]  # they stand still
    assert text[-1].startswith("INFO  drawing")
    res = by_name(results)
    if npcs == 1:
        assert res["presence mask"].detail == "N=1: nothing to check"


def test_player_and_options_are_used():
    results = check_world(
        "particle", 2, world_opts={"horizon": 6}, player="failmaker.players.particle:GoalSeeker", episodes=3, seed=5
    )
    assert all(r.ok for r in results), format_results(results)
    assert "T=6" in results[0].detail


def test_unseeded_rng_fails_determinism(broken):
    results = check_world(broken("GlobalNoise"), 1, episodes=4)
    assert_fails_only(results, "determinism", "second run", "px", "episode")


def test_writing_into_the_initial_state_fails_determinism(broken):
    results = check_world(broken("KeepsInit"), 1, episodes=3)
    assert_fails_only(results, "determinism", "changed the initial-state array 'px'")


def test_coupled_copies_fail_batch_independence(broken):
    results = check_world(broken("Coupled"), 2, episodes=4)
    assert_fails_only(results, "batch independence", "alone vs in the batch", "step 0: px (agent 0) differs in episode")


def test_npc_obs_ignoring_present_fails_presence_mask(broken):
    results = check_world(broken("SeesAbsent"), 3, episodes=6)
    assert_fails_only(results, "presence mask", "state leaks: initial state: obs (NPC", "absent)")


def test_absent_npc_moving_fails_presence_mask(broken):
    results = check_world(broken("MovesAbsent"), 2, episodes=4)
    assert_fails_only(results, "presence mask", "step 0: absent NPC 1 moved in episode 0")
    # with one NPC there is no mask to check: every point passes
    assert all(r.ok for r in check_world(broken("MovesAbsent"), 1, episodes=2))


def test_nan_reward_fails_shapes(broken):
    results = check_world(broken("NanReward"), 1, episodes=2)
    assert_fails_only(results, "shapes", "step 0", "non-finite personal reward")


def test_wrong_npc_obs_shape_fails_shapes_naming_it(broken):
    results = check_world(broken("ShortNpcObs"), 2, episodes=2)
    assert_fails_only(results, "shapes", "after reset: npc_obs: shape (2, 2, 11), expected (2, 2, 12)")


def test_exception_in_a_method_is_a_failure_naming_it(broken):
    results = check_world(broken("RaisingGoal"), 1, episodes=2)
    assert_fails_only(results, "shapes", "goal_distance_at() raised RuntimeError: no goals here")


def test_exception_during_a_rollout_fails_that_point_naming_the_method(broken):
    results = check_world(broken("NoBatchOfOne"), 1, episodes=3)
    assert_fails_only(results, "batch independence", "step() raised ValueError: cannot step a batch of one")


def test_missing_step_fails_loads_naming_it(broken):
    results = check_world(broken("NoStep"), 1)
    assert_fails_only(results, "loads", "step (abstract, not implemented)")
    assert "sample_initial_states" not in results[0].detail


def test_unjsonable_config_fails_loads(broken):
    assert_fails_only(check_world(broken("NotJsonWorld"), 1), "loads", "not JSON-serialisable")


def test_spec_or_options_that_do_not_load_fail_loads(tmp_path):
    assert_fails_only(check_world(f"{tmp_path}/nowhere.py:World"), "loads", "not found")
    assert_fails_only(check_world("particle", world_opts={"gravity": 1.0}), "loads", "gravity")
    assert_fails_only(check_world("particle", player="no_such_module:Player"), "loads", "player")


def test_bad_episodes_is_a_config_error():
    with pytest.raises(ConfigError):
        check_world("particle", episodes=0)


def test_format_results():
    text = format_results([CheckResult("loads", True, "ok"), CheckResult("shapes", False, "npc_obs: shape")])
    assert text.splitlines() == ["PASS  loads   ok", "FAIL  shapes  npc_obs: shape"]
    skipped = format_results([CheckResult("shapes", False, "skipped: loads failed")])
    assert skipped.startswith("SKIP")


def test_check_world_notes_npcs_that_crash_at_the_zero_action():
    """The paper preset's raw-control driving NPCs drive straight at the zero action: some leave the
    road or hit a rock before any training, and check-world says so (a note, not a failed point)."""
    from failmaker.training.setup import preset

    results = check_world("driving", 2, world_opts=preset("paper", "driving")["world_config"], episodes=8)
    zero = next(r for r in results if r.name == "zero action")
    assert all(r.ok for r in results) and zero.note, format_results(results)
    assert "NPCs crash before any training" in zero.detail and "competent zero action" in zero.detail
    assert format_results(results).splitlines()[-2].startswith("NOTE  zero action")
