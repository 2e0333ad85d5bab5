"""How the adapter reads a PettingZoo env's info dicts (the contract's per-NPC infos: distance
to the player, who failed, positions, the player's observation) into the world's arrays: a mixin
of PettingZooWorld, whose state it fills."""

from __future__ import annotations

import math

import numpy as np

from failmaker.envs.pettingzoo.spec import CONTRACT_DOC, _xy
from failmaker.errors import WorldError

REQUIRED_INFO = ("player_failed", "npc_failed", "player_distance")


class InfoReader:
    """PettingZooWorld's reading of infos (a mixin: it reads and sets the world's arrays)."""

    def _absorb_infos(self, b: int, ids: list, infos: dict, where: str):
        """Read the present NPCs' infos of copy b into the world's arrays; after a step also who
        failed: (player_failed, contact (N,) bool, the player's failure kind, {NPC: its kind})."""
        at_step = where != "reset()"
        contact = np.zeros(self.n, dtype=bool)
        player_failed, kind, npc_kinds = False, None, {}
        player_obs = player_pos = None
        for x in ids:
            info = infos.get(x)
            if not isinstance(info, dict):
                raise WorldError(
                    f"{self.label}: {where} returned no info dict for present NPC {x!r}; "
                    f"each holds {', '.join(REQUIRED_INFO)} ({CONTRACT_DOC}, infos)"
                )
            need = REQUIRED_INFO if at_step else ("player_distance",)
            lacks = [k for k in need if k not in info]
            if lacks:
                raise WorldError(
                    f"{self.label}: {where} infos[{x!r}] lacks {', '.join(repr(k) for k in lacks)}; "
                    f"every info of a present NPC holds {', '.join(need)} ({CONTRACT_DOC}, infos)"
                )
            i = self.index[x]
            d = float(info["player_distance"])
            if not math.isfinite(d):
                raise WorldError(f"{self.label}: {where} infos[{x!r}]['player_distance'] is {d} (not finite)")
            self._dist[b, i] = d
            if "position" in info:
                self._px[b, i + 1], self._py[b, i + 1] = _xy(
                    info["position"], f"{where} infos[{x!r}]['position']", self.label
                )
            if "goal_distance" in info:
                self._gd[b, i] = float(info["goal_distance"])
            if "idle_reward" in info:
                self._idle[b, i] = float(info["idle_reward"])
            if player_obs is None and "player_obs" in info:
                player_obs = info["player_obs"]
            if player_pos is None and "player_position" in info:
                player_pos = info["player_position"]
            if at_step:
                if bool(info["player_failed"]):
                    player_failed = True
                    if kind is None and info.get("failure_kind") is not None:
                        kind = info["failure_kind"]
                contact[i] = bool(info.get("contact", False))
                if bool(info["npc_failed"]):
                    npc_kinds[i] = info.get("npc_failure_kind")
                if "player_action" in info:
                    pa = np.asarray(info["player_action"], dtype=np.float64).reshape(-1)
                    if self.last_player_action is None or self.last_player_action.shape != (self.B, pa.size):
                        self.last_player_action = np.zeros((self.B, pa.size))
                    self.last_player_action[b] = pa
        if at_step and contact.any() and not player_failed:
            who = [self.agent_ids[i] for i in np.nonzero(contact)[0]]
            raise WorldError(
                f"{self.label}: {where} reports a contact of {who} with the player but player_failed "
                f"is False; a contact is a failure of the player ({CONTRACT_DOC}, infos)"
            )
        if self.has_player_obs:
            if player_obs is None and ids:
                raise WorldError(
                    f"{self.label}: {where} infos carry no 'player_obs' (reset's did: then every "
                    f"reset and step info must; {CONTRACT_DOC}, infos)"
                )
            if player_obs is not None:
                po = np.asarray(player_obs, dtype=np.float64).reshape(-1)
                if po.size != self.player_obs_dim:
                    raise WorldError(
                        f"{self.label}: {where} player_obs has {po.size} entries, expected {self.player_obs_dim}"
                    )
                self._obs0[b] = po
        if player_pos is not None:
            self._px[b, 0], self._py[b, 0] = _xy(player_pos, f"{where} infos' player_position", self.label)
        return player_failed, contact, kind, npc_kinds
