"""Particle crowds: the keep-out and headway rules of the NPCs' base controller."""

import numpy as np
import pytest

from failmaker.envs import make_world
from failmaker.envs.registry import world_spec
from failmaker.errors import ConfigError
from failmaker.training.setup import preset
from tests.helpers import same_zero_action_episodes


def _particle_pair(keep_out, npc_v=0.0):
    w = make_world("particle", 1, {"npc_keep_out": keep_out}, batch=1)
    w.reset(
        {"px": np.array([[0.0, 0.5]]), "py": np.zeros((1, 2)), "vx": np.array([[0.0, npc_v]]), "vy": np.zeros((1, 2))}
    )
    return w


def test_particle_keep_out_stops_an_npc_short_of_the_agent_it_drives_at():
    """npc_keep_out: an NPC thrusting at a standing player from 0.5 away touches it without the
    guard and stops 0.05 short (edge to edge, stated tolerance 1 mm) with it, never thrusting
    beyond npc_accel."""
    for keep_out in (0.0, 0.05):
        w = _particle_pair(keep_out, npc_v=-1.0)
        gaps, touched = [], False
        for _ in range(25):
            act = np.array([[[-1.0, 0.3]]])
            if keep_out:  # the thrust the guard leaves, in m/s^2 (the action, unit norm, times npc_accel)
                full = act[0, 0] / np.hypot(*act[0, 0]) * w.cfg.npc_accel
                thrust = np.hypot(*w._keep_out(np.array([[0.0, full[0]]]), np.array([[0.0, full[1]]])))
                assert thrust[0, 1] <= w.cfg.npc_accel + 1e-9
            _, touch, _ = w.step(np.zeros((1, 2)), act)
            touched |= bool(touch[0, 0, 1])
            gaps.append(np.hypot(w.px[0, 1] - w.px[0, 0], w.py[0, 1] - w.py[0, 0]) - 2 * w.cfg.radius)
        if keep_out == 0.0:
            assert touched
        else:
            assert not touched and min(gaps) > keep_out - 1e-3
    with pytest.raises(ConfigError, match="npc_keep_out"):
        make_world("particle", 1, {"npc_keep_out": -0.1})


def test_particle_keep_out_leaves_npcs_that_do_not_approach_alone():
    """NPCs standing still (zero actions) while the player drives among them: the guard brakes only an
    NPC's own approach, so the episodes are those without it, bit for bit (N=3, 50 test states)."""
    assert same_zero_action_episodes("particle", 3, "npc_keep_out", (0.0, 0.05), 50)


def test_particle_headway_keeps_an_npc_off_one_that_brakes_for_a_third():
    """npc_headway: NPC 1 follows NPC 2 at 1.0 m/s, 0.06 behind (edge to edge), both thrusting on
    toward a standing player that NPC 2 is about to brake for. Without headway NPC 1 counts on NPC 2's
    thrust, NPC 2's keep-out then brakes it, and they touch; with it NPC 1 stops npc_keep_out short
    (stated tolerance 1 mm). Zero actions among a moving player: the same episodes bit for bit."""
    gaps, hit = {}, {}
    for headway in (False, True):
        w = make_world("particle", 2, {"npc_headway": headway}, batch=1)
        w.reset(
            {
                "px": np.array([[0.45, 0.04, 0.2]]),
                "py": np.zeros((1, 3)),
                "vx": np.array([[0.0, 1.0, 0.9]]),
                "vy": np.zeros((1, 3)),
            }
        )
        gaps[headway], hit[headway] = [], False
        for _ in range(8):
            _, touch, _ = w.step(np.zeros((1, 2)), np.array([[[1.0, 0.0], [1.0, 0.0]]]))
            hit[headway] |= bool(touch[0, 1, 2])
            gaps[headway].append(w.px[0, 2] - w.px[0, 1] - 2 * w.cfg.radius)
    assert hit == {False: True, True: False}
    assert min(gaps[True]) > w.cfg.npc_keep_out - 1e-3
    assert same_zero_action_episodes("particle", 3, "npc_headway", (False, True), 50)


def test_particle_keep_out_defaults_and_saved_runs():
    """N >= 2 worlds guard their NPCs by default, N = 1 (the paper's benchmark) and --preset paper do not,
    and a run saved before the option existed reloads without it."""
    assert make_world("particle", 1).cfg.npc_keep_out == 0.0
    assert make_world("particle", 3).cfg.npc_keep_out == 0.05
    assert make_world("particle", 3, preset("paper", "particle")["world_config"]).cfg.npc_keep_out == 0.0
    saved = {k: v for k, v in make_world("particle", 3).cfg.to_dict().items() if k != "npc_keep_out"}
    assert world_spec("particle").saved_options(saved)["npc_keep_out"] == 0.0
    assert make_world("particle", 3).cfg.npc_headway and not make_world("particle", 1).cfg.npc_headway
    assert not make_world("particle", 3, preset("paper", "particle")["world_config"]).cfg.npc_headway
    saved = {k: v for k, v in make_world("particle", 3).cfg.to_dict().items() if k != "npc_headway"}
    assert world_spec("particle").saved_options(saved)["npc_headway"] is False
