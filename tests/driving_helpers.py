"""Scripted scenes of the driving world: cars placed in road coordinates, scripted NPCs."""

import numpy as np

from failmaker.envs.driving.world import DrivingConfig, DrivingWorld
from failmaker.envs.rollout import rollout
from failmaker.players import load_player


def place(world, cars):
    """Initial state of one copy from (s, d, speed) per car, player first, heading along the road."""
    s = np.array([[c[0] for c in cars]], dtype=float)
    d = np.array([[c[1] for c in cars]], dtype=float)
    x, y, h = world.road.point(s, d)
    return {"x": x, "y": y, "heading": h, "speed": np.array([[c[2] for c in cars]], dtype=float)}


def lane_keeper(world, speed, lane_d=None):
    """NPC policy: keep the reference path (or lateral offset lane_d) at a constant speed."""
    R = world.cfg.curve_radius

    def policy(obs, t):
        d_err = obs[..., 0] * 2 if lane_d is None else obs[..., 1] * 4 - lane_d
        kappa = obs[..., 4] / R
        beta = np.arcsin(np.clip(kappa * 2.5, -1, 1))
        steer = np.arctan(2 * np.tan(beta)) - 0.12 * d_err - 0.9 * (obs[..., 2] + beta)
        acc = 0.8 * (speed - obs[..., 3] * 15)
        return np.stack([np.clip(acc / world.cfg.npc_accel, -1, 1), np.clip(steer / world.cfg.npc_steer, -1, 1)], -1)

    return policy


def squeezer(world, gap=2.3, others=None):
    """NPC 1 drives alongside the player, `gap` metres to its left, and closes in (the squeeze);
    further NPCs follow `others` (a policy) if given."""
    R = world.cfg.curve_radius

    def policy(obs, t):
        o = obs[:, 0]
        ds, dd = o[:, 9] * 20, o[:, 10] * 4  # player minus NPC
        d_target = o[:, 1] * 4 + dd + gap  # the player's d plus the gap
        kappa = o[:, 4] / R
        beta = np.arcsin(np.clip(kappa * 2.5, -1, 1))
        steer = np.arctan(2 * np.tan(beta)) - 0.05 * (o[:, 1] * 4 - d_target) - 0.6 * (o[:, 2] + beta)
        acc = 1.0 * ds + 1.5 * (o[:, 12] * 15 - o[:, 3] * 15)
        a = np.zeros(obs.shape[:2] + (2,))
        a[:, 0] = np.stack([np.clip(acc / world.cfg.npc_accel, -1, 1), np.clip(steer / world.cfg.npc_steer, -1, 1)], -1)
        if others is not None and obs.shape[1] > 1:
            a[:, 1:] = others(obs, t)[:, 1:]
        return a

    return policy


def scene(npcs, cars, policy_fn, player=None, present=None, **cfg):
    """Scripted NPCs act in raw [acceleration, steering] (npc_control="direct") unless told otherwise."""
    w = DrivingWorld(DrivingConfig(npcs=npcs, **{"npc_control": "direct", **cfg}))
    p = load_player(player, "driving")
    init = place(w, cars)
    ep = rollout(w, p, init, policy_fn(w), present=present)
    return w, p, ep
