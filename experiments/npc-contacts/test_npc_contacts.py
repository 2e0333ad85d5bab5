"""experiments/npc-contacts/npc_contacts.py sorts hand-built contacts into the kinds its docstring names."""

import types
from collections import Counter

import numpy as np

from failmaker.envs import make_world
from tests.helpers import load_script

npc_contacts = load_script("experiments/npc-contacts/npc_contacts.py")


def _episodes(B: int, T: int, A: int) -> types.SimpleNamespace:
    return types.SimpleNamespace(
        px=np.zeros((B, T + 1, A)), py=np.zeros((B, T + 1, A)), touch=np.zeros((B, T, A, A), bool), length=np.full(B, T)
    )


def test_particle_contacts_say_who_closed_in_and_how():
    w = types.SimpleNamespace(A=3, cfg=types.SimpleNamespace(dt=0.1, radius=0.05))
    ep = _episodes(B=3, T=2, A=3)
    ep.px[:, :, :] = np.array([0.0, 5.0, 9.0])  # everyone apart and still unless set below
    # episode 0, step 0: NPC 1 drives into the standing player at 1 m/s
    ep.px[0, 0, 1], ep.px[0, 1:, 1] = 0.2, 0.1
    ep.touch[0, 0, 0, 1] = True
    # episode 1, step 0: NPCs 1 and 2 close in on each other, 0.5 m/s each (head-on)
    ep.px[1, 0, 1:], ep.px[1, 1:, 1:] = [1.0, 1.2], [1.05, 1.15]
    ep.touch[1, 0, 1, 2] = True
    # episode 2: apart at step 0; at step 1 the player (1 m/s) catches NPC 1 moving away at 0.5 m/s
    ep.px[2, 1, :2], ep.px[2, 2, :2] = [0.0, 0.1], [0.1, 0.15]
    ep.px[2, 0, :2] = [0.0, 0.1]
    ep.touch[2, 1, 0, 1] = True
    kinds = npc_contacts._particle(w, ep, 3)
    assert kinds == Counter(
        {("NPC in", "into one standing"): 1, ("NPC–NPC", "head-on"): 1, ("player in", "chases one moving away"): 1}
    )


def test_driving_player_contacts_by_where_the_npc_was_and_who_closed_the_gap():
    w = make_world("driving", 1)
    T = 4
    ep = _episodes(B=2, T=T, A=2)
    s0 = 40.0
    # the player drives on at 10 m per decision in its lane (d = 0)
    s_player = s0 + 10.0 * np.arange(T + 1)
    # episode 0: the NPC starts 12 m behind in the player's lane and runs into it at 15 m per decision
    s_npc0 = s_player[0] - 12.0 + 15.0 * np.arange(T + 1)
    # episode 1: the NPC 2 m ahead in the other lane, nearly still along the road; the player runs on
    s_npc1 = s_player[0] + np.array([2.0, 2.5, 3.0, 3.5, 4.0])
    for b, s_npc, d_npc in ((0, s_npc0, 0.0), (1, s_npc1, 3.5)):
        for a, s, d in ((0, s_player, 0.0), (1, s_npc, d_npc)):
            x, y, _ = w.road.point(s, np.full_like(s, d))
            ep.px[b, :, a], ep.py[b, :, a] = x, y
    ep.touch[0, 2, 0, 1] = True  # gap 12, 7, 2 m before steps 0, 1, 2
    ep.touch[1, 0, 0, 1] = True
    kinds = npc_contacts._driving_player(w, ep, 2)
    assert kinds == Counter({("NPC behind", "NPC in"): 1, ("alongside", "player in"): 1})


def test_the_npc_the_players_keep_away_watches_is_the_closest_inside_its_ellipse():
    from failmaker.players.driving import ReferenceTracker

    p = ReferenceTracker()

    def watched(ds, dd, present=(True, True)):
        k, rho = p.watched(np.array([ds]), np.array([dd]), np.array([present]))
        return int(k[0]) + 1 if rho[0] < 1.0 else 0

    # NPC 1 12 m ahead in the player's lane (0.6 of the ellipse), NPC 2 4 m behind, 2 m to the side (0.49)
    assert watched([12.0, -4.0], [0.0, 2.0]) == 2
    assert watched([12.0, -9.0], [0.0, 2.0]) == 1
    assert watched([30.0, -25.0], [0.0, 2.0]) == 0
    # an absent NPC is not watched, however close its (stale) offsets
    assert watched([12.0, -4.0], [0.0, 2.0], (True, False)) == 1
