import subprocess
import sys
import textwrap

import numpy as np
import pytest

from failmaker.errors import PlayerError
from failmaker.io import load_checkpoint
from failmaker.players import Player, load_player


def write_player(tmp_path, body, name="p.py"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(body))
    return path


def test_builtin_player_is_importable_by_spec():
    p = Player("failmaker.players.particle:GoalSeeker")
    assert p.act_batch(np.zeros((3, 9))).shape == (3, 2)
    assert load_player(None).spec == "failmaker.players.particle:GoalSeeker"


def test_file_plugin_with_act_only(tmp_path):
    path = write_player(
        tmp_path,
        """
        import numpy as np
        class Up:
            def act(self, obs):
                return np.array([0.0, 1.0])
    """,
    )
    p = Player(f"{path}:Up")
    assert p.act_batch(np.zeros((4, 9))).tolist() == [[0.0, 1.0]] * 4


@pytest.mark.parametrize(
    "body,match",
    [
        ("class P:\n    def act(self, obs):\n        raise ValueError('boom')\n", "raised ValueError: boom"),
        ("class P:\n    def act(self, obs):\n        return [float('nan'), 0.0]\n", "non-finite"),
        ("class P:\n    def act(self, obs):\n        return [0.0, 0.0, 0.0]\n", "shape"),
    ],
)
def test_misbehaving_player_errors_name_the_player(tmp_path, body, match):
    path = write_player(tmp_path, body)
    p = Player(f"{path}:P")
    with pytest.raises(PlayerError, match=match) as exc:
        p.act_batch(np.zeros((2, 9)))
    assert str(path) in str(exc.value)


@pytest.mark.parametrize(
    "spec,match",
    [
        ("nope_module_xyz:Player", "importing nope_module_xyz failed"),
        ("failmaker.players.particle:Missing", "no attribute 'Missing'"),
        ("missing/file.py:P", "not found"),
        ("no_colon", "expected 'module:Class'"),
    ],
)
def test_unloadable_player_specs(spec, match):
    with pytest.raises(PlayerError, match=match):
        Player(spec)


def test_cli_bad_player_stops_with_a_message_and_keeps_saved_files(tmp_path):
    """A player that breaks mid-training: clear message, exit 2, no traceback, checkpoints intact."""
    path = write_player(
        tmp_path,
        """
        import numpy as np
        from failmaker.players.particle import GoalSeeker
        class Flaky(GoalSeeker):
            calls = 0
            def act_batch(self, obs):
                Flaky.calls += 1
                if Flaky.calls > 400:
                    raise RuntimeError("sensor fault")
                return super().act_batch(obs)
    """,
    )
    out = tmp_path / "run"
    cmd = [
        sys.executable,
        "-m",
        "failmaker.cli",
        "train",
        "--episodes",
        "2000",
        "--out",
        str(out),
        "--quiet",
        "--player",
        f"{path}:Flaky",
        "--parallel-episodes",
        "32",
    ]
    res = subprocess.run(cmd + ["--checkpoint-every", "64"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2
    assert "sensor fault" in res.stderr and str(path) in res.stderr
    assert "Traceback" not in res.stderr + res.stdout
    assert (out / "config.json").exists()
    ckpt = load_checkpoint(out / "checkpoints" / "latest.pt")  # the last checkpoint before the fault loads
    assert ckpt["episode"] >= 64
    assert len((out / "curve.csv").read_text().splitlines()) == ckpt["episode"] + 1


def test_wall_aware_example_reads_the_arena_of_the_world_it_plays_in():
    """examples/wall_aware.py stops pushing toward a wall within its margin of the world's own walls:
    at x = 1.0 that is the N = 1 arena's wall (1.0), not the N >= 2 arena's (1.5)."""
    from failmaker.envs import make_world

    obs = np.zeros((1, 9))
    obs[0, 0] = 1.0  # player at x = 1.0 ...
    obs[0, 6:9] = [-0.2, 0.0, 1.0]  # ... an NPC 0.2 to its left: it backs away to the right (+x)
    pushes = {}
    for npcs in (1, 3):
        world = make_world("particle", npcs)
        p = Player("examples/wall_aware.py:WallAware")
        p.bind(world)
        o = np.zeros((1, world.player_obs_dim))
        o[0, :9] = obs[0]
        pushes[npcs] = p.act_batch(o)[0, 0]
    assert pushes[1] == 0.0  # within 0.25 of the wall at 1.0: the push into it is dropped
    assert pushes[3] > 0.9  # 0.5 from the wall at 1.5: it backs away at full thrust


def test_crowd_shy_example_ignores_a_lone_npc_and_backs_away_from_two():
    from tests.helpers import ROOT

    p = load_player(f"{ROOT}/examples/crowd_shy.py:CrowdShy", "particle")
    # [x, y, vx, vy, goal dx, goal dy, then per NPC dx, dy, present]: the goal straight up
    lone = np.array([[0.0, -1.0, 0, 0, 0.0, 1.5, 0.0, 0.3, 1, 1.0, 1.0, 1]])
    pair = np.array([[0.0, -1.0, 0, 0, 0.0, 1.5, -0.1, 0.3, 1, 0.1, 0.3, 1]])
    assert p.act_batch(lone)[0, 1] > 0.9  # on toward its goal, through the lone NPC if it must
    assert p.act_batch(pair)[0, 1] < -0.9  # straight down, away from the pair's centroid
