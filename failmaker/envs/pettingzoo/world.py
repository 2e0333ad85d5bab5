"""A PettingZoo `ParallelEnv` as a FailMaker world: `--world pettingzoo:my_pkg.my_env:MyEnv`.

The env follows the contract of docs/worlds.md ("A PettingZoo environment as a world"): built as
`Class(npcs=N, **world_opts)`, its `possible_agents` are the NPCs, the player under test lives
inside it, `reset(seed=, options={"npcs_present": [...]})` starts an episode with some NPCs,
`step(actions)` returns the five PettingZoo dicts and each NPC's info says who failed.

`world_class("module:Class")` (envs/pettingzoo_build.py) builds, once per env class, a subclass of
`PettingZooWorld` whose class attributes (name, Config, hit_kinds, action_dim, ...) are read from the env class, so the
registry (envs/registry.py) treats it like any other world. `PettingZooWorld` holds B copies of
the env and steps them one after the other in this process, or, with the world option
`env_workers=W`, in W worker processes (copy b in worker b % W; same episodes either way), or
with `env_ray=ADDRESS` in Ray actors; the runners are in envs/pettingzoo_workers.py, what is
read from the env class (options, failure kinds, spaces) in envs/pettingzoo_spec.py, and the env's
own drawing of a recorded episode in envs/pettingzoo_draw.py.

- Initial state: a PettingZoo episode is named by its reset seed, so `sample_initial_states`
  returns {"seed": (B, A)}: one integer seed per copy (a float array, the seed repeated in
  every agent's column; the adapter reads column 0, the player's, which is always present).
- The player's action `a0` is ignored: `EnvPlayer` (the default player) returns zeros of
  shape (B, 1). Scenarios record those zeros as the player's actions.
- NPC actions in [-1, 1] are scaled to each NPC's Box [low, high] (unbounded entries pass as is).
- A copy whose env has no agents left (all terminated or truncated), or whose player failed
  while `end_on_player_failure` is on, is not stepped again: it returns zero rewards and no
  contacts or hits, its observations stay as they were, and `finished()` says True for it.
"""

from __future__ import annotations

import weakref
from typing import Any, ClassVar

import numpy as np

from failmaker.envs.base import World, WorldConfig
from failmaker.envs.pettingzoo.draw import frames_or_none
from failmaker.envs.pettingzoo.infos import InfoReader
from failmaker.envs.pettingzoo.spec import (
    CONTRACT_DOC,
    RAY,
    WORKERS,
    _action_scaling,
    _construct,
    _flat_observation,
    _flatdim,
    _kind_code,
    _possible_agents,
    _scaled_action,
    _space,
)
from failmaker.envs.pettingzoo.workers import _InProcess, _RayActors, _Workers
from failmaker.errors import WorldError

ABSENT_DISTANCE = 1e6  # player_npc_distance of an absent NPC: far away (eq. 4's g is 0)
SEED_HIGH = 2**31 - 1  # seeds are drawn in [0, SEED_HIGH): exact as floats, valid for every RNG


class EnvPlayer:
    """The player of a PettingZoo world. It lives inside the env and acts there by its own rule;
    FailMaker's rollout still asks a player for an action, and this one answers zeros (B, 1)."""

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros((np.asarray(obs).shape[0], 1))


class PettingZooWorld(InfoReader, World):
    """B copies of a PettingZoo ParallelEnv; agent 0 the env's own player, 1..N its possible_agents.
    Use `world_class(target)` (or `--world pettingzoo:target`), which fills the class attributes."""

    env_class: ClassVar[type | None] = None  # the ParallelEnv class
    env_target: ClassVar[str] = ""  # its 'module:Class' or '/abs/file.py:Class'
    env_options: ClassVar[tuple[str, ...]] = ()  # Config fields passed to the env's constructor
    name = "pettingzoo"
    Config = WorldConfig
    hit_kinds = ("failure",)
    default_player = "failmaker.envs.pettingzoo.world:EnvPlayer"
    player_action_dim = 1  # EnvPlayer's zeros: the env's player acts inside the env
    action_dim = 1  # set from the env's action space by world_class

    def __init__(self, config: Any, batch: int = 1):
        super().__init__(config, batch)
        if self.env_class is None:
            raise WorldError(
                "PettingZooWorld needs an env class: use --world pettingzoo:module:Class "
                "(failmaker.envs.pettingzoo_world.world_class)"
            )
        workers = getattr(config, WORKERS, 0)
        if not isinstance(workers, int) or isinstance(workers, bool) or workers < 0:
            raise WorldError(f"{self.label}: {WORKERS} must be an integer >= 0, got {workers!r}")
        self.ray_address = getattr(config, RAY, "") or ""
        if not isinstance(self.ray_address, str):
            raise WorldError(
                f"{self.label}: {RAY} must be a Ray address string ('local', 'auto', "
                f"'ray://host:10001'), got {self.ray_address!r}"
            )
        # this process's env: the spaces, one probe episode, and the copies when stepped in-process
        env = _construct(self.env_class, self.env_kwargs(), self.label)
        ids = [str(a) for a in _possible_agents(env, self.label)]
        if len(ids) != self.n:
            raise WorldError(
                f"{self.label}: built with npcs={self.n} it has {len(ids)} possible_agents "
                f"({', '.join(ids) or 'none'}); the contract wants one per NPC ({CONTRACT_DOC})"
            )
        self.agent_ids = list(env.possible_agents)
        self.index = {a: i for i, a in enumerate(self.agent_ids)}
        self._obs_spaces = [_space(env, "observation_space", a, self.label) for a in self.agent_ids]
        self._obs_dims = [_flatdim(s, a, self.label) for s, a in zip(self._obs_spaces, self.agent_ids)]
        self.npc_obs_dim = max(self._obs_dims)  # smaller observations are zero-padded
        self._act_spaces = [_space(env, "action_space", a, self.label) for a in self.agent_ids]
        self._low, self._high, self._bounded = _action_scaling(self._act_spaces, self.agent_ids, self.label)
        if self._low.shape[1] != type(self).action_dim:
            raise WorldError(
                f"{self.label}: NPC actions have {self._low.shape[1]} entries with these options "
                f"but {type(self).action_dim} with npcs=1 and the defaults; the action size may "
                f"not depend on npcs or the world options ({CONTRACT_DOC})"
            )
        self.action_dim = self._low.shape[1]
        # one probe episode: does the env report the player's observation (its size)?
        local = _InProcess(self.env_class, self.env_kwargs(), first=env)
        _, infos = self._checked_reset(local.run("reset", [(0, 0, list(self.agent_ids))])[0], 0, list(self.agent_ids))
        po = next((i["player_obs"] for i in infos.values() if isinstance(i, dict) and "player_obs" in i), None)
        self.has_player_obs = po is not None
        self.player_obs_dim = int(np.asarray(po, dtype=np.float64).size) if self.has_player_obs else 1
        if self.has_player_obs and self.player_obs_dim < 1:
            raise WorldError(f"{self.label}: reset() infos' player_obs is empty")
        self.state_dim = (self.player_obs_dim if self.has_player_obs else 0) + self.n * self.npc_obs_dim
        self.contact_reach = float(getattr(self.env_class, "contact_reach", World.contact_reach))
        self.workers = workers
        self._runner: _InProcess | _Workers | _RayActors = local  # workers start at the first reset
        self._agents: list[list] = []  # per copy: env.agents after its last reset or step
        self._alloc(batch)

    # ---- the env copies ----------------------------------------------------------------------
    @property
    def label(self) -> str:
        return f"PettingZoo env {self.env_class.__name__} ({self.env_target})"

    def env_kwargs(self) -> dict[str, Any]:
        """What the env's constructor gets: npcs and the world options it declares."""
        return {"npcs": self.n, **{k: getattr(self.cfg, k) for k in self.env_options}}

    @property
    def _envs(self) -> list:
        """The env copies of this process (in-process stepping), copy b at index b."""
        r = self._runner
        return [r.envs[b] for b in sorted(r.envs)] if isinstance(r, _InProcess) else []

    def close(self) -> None:
        """Stop the worker processes or Ray actors (if any); the world steps in-process afterwards."""
        if not isinstance(self._runner, _InProcess):
            self._runner.close()
            self._runner = _InProcess(self.env_class, self.env_kwargs())

    def _run(self, cmd: str, jobs: list) -> list:
        if (self.workers > 0 or self.ray_address) and isinstance(self._runner, _InProcess) and len(jobs) > 1:
            self._runner = (
                _RayActors(self.env_target, self.env_kwargs(), self.workers, self.ray_address, self.label)
                if self.ray_address
                else _Workers(self.env_target, self.env_kwargs(), self.workers, self.label)
            )
            weakref.finalize(self, self._runner.close)
        results = self._runner.run(cmd, jobs)
        for job, r in zip(jobs, results):
            if r[0] == "error":
                what = (
                    f"reset(seed={job[1]}, options={{'npcs_present': {job[2]}}})"
                    if cmd == "reset"
                    else f"step() at step {self.t - 1}"
                )
                raise WorldError(f"{self.label}: {what} raised {r[1]}")
        return results

    def _alloc(self, B: int) -> None:
        N, A = self.n, self.A
        self.B = B
        self.present = np.ones((B, A), dtype=bool)
        self._obs = np.zeros((B, N, self.npc_obs_dim))
        self._obs0 = np.zeros((B, self.player_obs_dim))
        self._px, self._py = np.zeros((B, A)), np.zeros((B, A))
        self._dist = np.full((B, N), ABSENT_DISTANCE)
        self._gd = np.zeros((B, N))
        self._idle = np.zeros((B, N))
        self._done = np.zeros(B, dtype=bool)
        self._hist: list[tuple[np.ndarray, ...]] = []  # (px, py, goal distance, idle reward) per state
        self.last_player_action: np.ndarray | None = None  # (B, k) the env's player_action infos, if any
        self.t = 0

    def _checked_reset(self, result: tuple, seed: int, ids: list) -> tuple[dict, dict]:
        """One copy's reset result, checked: two dicts, and the env honoured npcs_present."""
        if result[0] == "error":
            raise WorldError(f"{self.label}: reset(seed={seed}, options={{'npcs_present': {ids}}}) raised {result[1]}")
        _, out, agents = result
        if not (isinstance(out, tuple) and len(out) == 2 and isinstance(out[0], dict) and isinstance(out[1], dict)):
            raise WorldError(f"{self.label}: reset() must return (observations, infos), two dicts ({CONTRACT_DOC})")
        obs, infos = out
        if set(agents) != set(ids):
            extra = [a for a in agents if a not in ids]
            raise WorldError(
                f"{self.label}: reset(options={{'npcs_present': {list(ids)}}}) left env.agents = {agents}; "
                + (f"the absent NPC(s) {extra} still take part: " if extra else "")
                + f"the env must start exactly the NPCs in options['npcs_present'] ({CONTRACT_DOC}, reset)"
            )
        stray = [a for a in obs if a not in ids]
        if stray:
            raise WorldError(
                f"{self.label}: reset() returned observations of absent NPC(s) {stray} "
                f"(npcs_present {list(ids)}; {CONTRACT_DOC}, reset)"
            )
        missing = [a for a in ids if a not in obs]
        if missing:
            raise WorldError(f"{self.label}: reset() returned no observation for present NPC(s) {missing}")
        return obs, infos

    # ---- episodes ----------------------------------------------------------------------------
    def sample_initial_states(self, rng: np.random.Generator, batch: int) -> dict[str, np.ndarray]:
        seeds = rng.integers(0, SEED_HIGH, size=batch).astype(np.float64)
        return {"seed": np.repeat(seeds[:, None], self.A, axis=1)}

    def reset(self, init: dict[str, np.ndarray], present: np.ndarray | None = None) -> None:
        if "seed" not in init:
            raise WorldError(f"{self.label}: the initial state must be {{'seed': (B, A)}}, got keys {sorted(init)}")
        col = np.asarray(init["seed"], dtype=np.float64)
        if col.ndim != 2 or col.shape[1] != self.A:
            raise WorldError(f"{self.label}: initial state 'seed' has shape {col.shape}, expected (B, {self.A})")
        col = col[:, 0]
        if not np.all(np.isfinite(col)) or np.any(col != np.floor(col)) or np.any(col < 0):
            raise WorldError(f"{self.label}: initial-state seeds must be non-negative integers")
        B = col.shape[0]
        self._alloc(B)
        if present is not None:
            self.present = np.array(present, dtype=bool).reshape(B, self.A)
            self.present[:, 0] = True
        jobs = [(b, int(col[b]), [a for i, a in enumerate(self.agent_ids) if self.present[b, i + 1]]) for b in range(B)]
        results = self._run("reset", jobs)
        self._agents = []
        for (b, seed, ids), res in zip(jobs, results):
            obs, infos = self._checked_reset(res, seed, ids)
            self._agents.append(list(res[2]))
            for a in ids:
                i = self.index[a]
                self._obs[b, i] = self._flat_obs(i, obs[a])
            self._absorb_infos(b, ids, infos, where="reset()")
            if not ids:
                self._done[b] = True  # nothing to step: the player alone
        self._record()

    def step(self, a0: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        B, N, A = self.B, self.n, self.A
        a = np.asarray(a, dtype=np.float64)
        r_hat = np.zeros((B, N))
        touch = np.zeros((B, A, A), dtype=bool)
        hit = np.zeros((B, A), dtype=np.int8)
        self.t += 1
        where = f"step() at step {self.t - 1}"
        jobs = [
            (b, {x: self._env_action(self.index[x], a[b, self.index[x]]) for x in self._agents[b]})
            for b in range(B)
            if not self._done[b]
        ]
        results = self._run("step", jobs) if jobs else []
        for (b, actions), (_, out, agents) in zip(jobs, results):
            live = list(actions)
            if not (isinstance(out, tuple) and len(out) == 5 and all(isinstance(d, dict) for d in out)):
                raise WorldError(
                    f"{self.label}: step() must return (observations, rewards, terminations, "
                    f"truncations, infos), five dicts ({CONTRACT_DOC})"
                )
            obs, rewards, _, _, infos = out
            for x in live:
                i = self.index[x]
                if x in obs:
                    self._obs[b, i] = self._flat_obs(i, obs[x])
                r_hat[b, i] = float(rewards.get(x, 0.0))
            player_failed, contact, kind, npc_kinds = self._absorb_infos(b, live, infos, where=where)
            for i in np.nonzero(contact)[0]:
                touch[b, 0, i + 1] = touch[b, i + 1, 0] = True
            if player_failed and not contact.any():
                hit[b, 0] = self._code(kind, "failure_kind", where)
            for i, k in npc_kinds.items():
                if not contact[i]:
                    hit[b, i + 1] = self._code(k, "npc_failure_kind", where)
            stray = [x for x in agents if x not in self.index]
            if stray:
                raise WorldError(f"{self.label}: after {where} env.agents holds {stray}, not in possible_agents")
            self._agents[b] = list(agents)
            if not agents or (player_failed and self.end_on_player_failure):
                self._done[b] = True
        self._record()
        return r_hat, touch, hit

    def _code(self, kind: Any, key: str, where: str) -> int:
        return _kind_code(kind, self.hit_kinds, f"{self.label}: {where} reports {key}")

    def _flat_obs(self, i: int, o: Any) -> np.ndarray:
        return _flat_observation(
            self._obs_spaces[i],
            o,
            self._obs_dims[i],
            self.npc_obs_dim,
            f"{self.label}: observation of {self.agent_ids[i]!r}",
        )

    def _env_action(self, i: int, a: np.ndarray) -> np.ndarray:
        return _scaled_action(self._act_spaces[i], a, self._low[i], self._high[i], self._bounded[i])

    def _record(self) -> None:
        self._hist.append((self._px.copy(), self._py.copy(), self._gd.copy(), self._idle.copy()))

    def finished(self) -> np.ndarray:
        return self._done.copy()

    # ---- observations --------------------------------------------------------------------------
    def player_obs(self) -> np.ndarray:
        return self._obs0.copy()

    def npc_obs(self) -> np.ndarray:
        return self._obs * self.present[:, 1:, None]

    def joint_state(self, obs0: np.ndarray, obs: np.ndarray) -> np.ndarray:
        flat = obs.reshape(obs.shape[0], -1)
        return np.concatenate([obs0, flat], axis=1) if self.has_player_obs else flat

    # ---- geometry ------------------------------------------------------------------------------
    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        return self._px.copy(), self._py.copy()

    def player_npc_distance(self) -> np.ndarray:
        return np.where(self.present[:, 1:], self._dist, ABSENT_DISTANCE)

    def goal_distance_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The env's `goal_distance` infos at the latest state of this episode whose positions are
        (x, y) (zeros when the env reports none; the current state's when no state matches)."""
        return self._info_at(x, y, self._gd, 2)

    def idle_reward_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The env's `idle_reward` infos at that state (zeros when the env reports none: the steps
        after an early end then count nothing in the personal return)."""
        return self._info_at(x, y, self._idle, 3)

    # ---- drawing ----------------------------------------------------------------------------------
    @classmethod
    def frames(cls, record: dict, size: int = 360) -> list[np.ndarray]:
        """The env's own drawing where it has one (draw.py), else (or where it fails) the default dots and paths."""
        return frames_or_none(cls, record) or super().frames(record, size)

    def _info_at(self, x: np.ndarray, y: np.ndarray, now: np.ndarray, k: int) -> np.ndarray:
        """`now` (the current state's values) where no state of this episode has positions (x, y),
        else the latest such state's entry k of `_hist`."""
        out = now.copy()
        found = np.zeros(self.B, dtype=bool)
        for rec in reversed(self._hist):
            px, py = rec[0], rec[1]
            if px.shape != np.shape(x):
                break
            hit = ~found & np.all(px == x, axis=1) & np.all(py == y, axis=1)
            out[hit] = rec[k][hit]
            found |= hit
            if found.all():
                break
        return out
