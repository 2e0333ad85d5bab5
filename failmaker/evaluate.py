"""Test a trained run: the Table-1 row plus naturalness measures, with 95% intervals."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from failmaker.config import TrainConfig
from failmaker.envs import make_world
from failmaker.errors import CheckpointError, ConfigError
from failmaker.io import load_checkpoint, write_json
from failmaker.players import load_player
from failmaker.rollout import Episodes, npc_moved_in, rollout

TEST_SEED = 2019  # test episode k starts from rho drawn with default_rng([TEST_SEED, k])


@dataclass
class Run:
    """A trained run folder: its config, world, player and deterministic NPC policy."""

    path: Path
    cfg: TrainConfig
    world: Any
    player: Any
    agent: Any
    episode: int

    @classmethod
    def load(cls, path: Path, checkpoint: str = "final.pt", player: str | None = None,
             device: str | None = None, precision: str | None = None) -> "Run":
        """The NPC policy acts on the run's own device and precision unless others are given;
        a run trained on a GPU acts on the CPU where there is none."""
        import torch

        from failmaker.precision import resolve_device, resolve_precision
        from failmaker.train import build_agent

        path = Path(path)
        if not path.is_dir():
            raise CheckpointError(f"run folder {path} not found")
        cfg = TrainConfig.from_run(path)
        world = make_world(cfg.world, cfg.npcs, cfg.world_config)
        ckpt_path = path / "checkpoints" / checkpoint
        if not ckpt_path.exists() and checkpoint == "final.pt":
            ckpt_path = path / "checkpoints" / "latest.pt"  # an unfinished run: its last checkpoint
        ckpt = load_checkpoint(ckpt_path)
        if device is None:
            device = "cpu" if cfg.device == "cuda" and not torch.cuda.is_available() else cfg.device
        device = resolve_device(device)
        precision = cfg.precision if precision is None else resolve_precision(precision, device, cfg.hidden)
        agent = build_agent(cfg, world, device, precision)
        try:
            agent.load_state_dict(ckpt["maddpg"])
        except (RuntimeError, KeyError, ValueError) as exc:
            raise CheckpointError(f"checkpoint {ckpt_path} does not match the run's config: {exc}") from None
        return cls(path, cfg, world, load_player(player or cfg.player, cfg.world), agent, int(ckpt.get("episode", 0)))


def test_initial_states(world, episodes: int, seed: int = TEST_SEED, start: int = 0) -> dict[str, np.ndarray]:
    """Initial states of test episodes start..start+episodes-1, each from its own seed."""
    parts = [world.sample_initial_states(np.random.default_rng([seed, k]), 1) for k in range(start, start + episodes)]
    return {key: np.concatenate([p[key] for p in parts]) for key in parts[0]}


def run_test_episodes(run: Run, episodes: int, seed: int = TEST_SEED, start: int = 0) -> Episodes:
    """Deterministic NPC policies, no exploration noise."""
    if episodes < 1:
        raise ConfigError(f"episodes must be >= 1, got {episodes}")
    init = test_initial_states(run.world, episodes, seed, start)
    return rollout(run.world, run.player, init, lambda obs, t: run.agent.act(obs))


def wilson(k: int, n: int, z: float = 1.96) -> list[float]:
    """95% Wilson score interval of a proportion, in percent."""
    if n == 0:
        return [0.0, 100.0]
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return [round(100 * max(0.0, mid - half), 2), round(100 * min(1.0, mid + half), 2)]


def mean_ci(x: np.ndarray, z: float = 1.96) -> list[float]:
    m, s = float(np.mean(x)), float(np.std(x, ddof=1)) if len(x) > 1 else 0.0
    h = z * s / math.sqrt(len(x))
    return [round(m - h, 4), round(m + h, 4)]


def personal_return(ep: Episodes, horizon: int) -> np.ndarray:
    """(B, N) sum of r_hat over the full horizon T. When the player's failure ended an episode
    early, the missing steps count as if the NPC stayed where it was (-goal distance each)."""
    played = (ep.r_hat * ep.active[:, :, None]).sum(axis=1)
    missing = horizon - ep.length
    return played - missing[:, None] * ep.goal_distance


def failure_kinds(ep: Episodes) -> dict[str, Any]:
    """How agents failed, as % of episodes: the player at its failure step (each of the world's
    hit kinds — wall; rock, offroad, late — and NPC contact; a step can count for two), each NPC
    over the played steps (touched the player / another NPC / each hit kind)."""
    B, N = ep.goal_distance.shape
    act = ep.active[:, :, None]
    failed = ep.player_failed
    rows = np.nonzero(failed)[0]
    step = ep.player_fail_step[rows]
    code0 = np.zeros(B, dtype=np.int64)
    npc0 = np.zeros(B, dtype=bool)
    code0[rows] = ep.hit[rows, step, 0]
    npc0[rows] = ep.touch[rows, step, 0, 1:].any(axis=1)
    hit_player = (ep.touch[:, :, 1:, 0] & act).any(axis=1)
    # who closed the gap: at the player's failure step (the NPC it touched, lowest index first),
    # and at each NPC's first contact with the player
    by_npc0 = np.zeros(B, dtype=bool)
    c_rows = np.nonzero(npc0)[0]
    if c_rows.size:
        who = ep.touch[c_rows, ep.player_fail_step[c_rows], 0, 1:].argmax(axis=1) + 1
        by_npc0[c_rows] = npc_moved_in(ep.px, ep.py, c_rows, ep.player_fail_step[c_rows], who)
    by_npc = np.zeros((B, N), dtype=bool)
    for i in range(N):
        r_i = np.nonzero(hit_player[:, i])[0]
        if r_i.size:
            t_i = (ep.touch[r_i, :, i + 1, 0] & ep.active[r_i]).argmax(axis=1)
            by_npc[r_i, i] = npc_moved_in(ep.px, ep.py, r_i, t_i, np.full(r_i.size, i + 1))
    others = ep.touch[:, :, 1:, 1:] & ~np.eye(N, dtype=bool)
    hit_npc = (others.any(axis=3) & act).any(axis=1)
    pct = lambda x: [round(100 * float(v), 2) for v in np.atleast_1d(x.mean(axis=0))]
    kinds = list(ep.hit_kinds)
    npc_hits = {k: pct(((ep.hit[:, :, 1:] == c + 1) & act).any(axis=1)) for c, k in enumerate(kinds)}
    return {
        "player": {**{k: pct(code0 == c + 1)[0] for c, k in enumerate(kinds)}, "npc": pct(npc0)[0],
                   "npc_drove_in": pct(npc0 & by_npc0)[0], "player_drove_in": pct(npc0 & ~by_npc0)[0]},
        "npc": [{"player": pct(hit_player)[i], "npc": pct(hit_npc)[i], **{k: npc_hits[k][i] for k in kinds},
                 "player_npc_drove_in": pct(hit_player & by_npc)[i],
                 "player_player_drove_in": pct(hit_player & ~by_npc)[i]}
                for i in range(N)],
    }


def metrics(ep: Episodes, horizon: int) -> dict[str, Any]:
    """The JSON of `failmaker evaluate --json`."""
    n_ep = ep.player_fail_step.shape[0]
    pf = ep.player_failed
    nf = ep.npc_failed
    natural = ep.natural_failed
    ret = personal_return(ep, horizon)
    return {
        "episodes": int(n_ep),
        "player_failure_pct": round(100 * float(pf.mean()), 2),
        "npc_failure_pct": [round(100 * float(v), 2) for v in nf.mean(axis=0)],
        "natural_failure_pct": round(100 * float(natural.mean()), 2),
        "personal_return": [round(float(v), 4) for v in ret.mean(axis=0)],
        "goal_distance": [round(float(v), 4) for v in ep.goal_distance.mean(axis=0)],
        "failure_kinds": failure_kinds(ep),
        "ci95": {
            "player_failure_pct": wilson(int(pf.sum()), n_ep),
            "npc_failure_pct": [wilson(int(v), n_ep) for v in nf.sum(axis=0)],
            "natural_failure_pct": wilson(int(natural.sum()), n_ep),
            "personal_return": [mean_ci(ret[:, i]) for i in range(ret.shape[1])],
            "goal_distance": [mean_ci(ep.goal_distance[:, i]) for i in range(ret.shape[1])],
        },
    }


def evaluate(path: Path, episodes: int = 1000, seed: int = TEST_SEED, player: str | None = None,
             save: bool = True, scenarios: bool = True, device: str | None = None,
             precision: str | None = None) -> dict[str, Any]:
    """Test a run; with `save`, write eval/…json and (with `scenarios`) one scenario record per
    failed test episode under RUN/scenarios/. Another player or precision than the run's is
    printed, never saved over the run's own evaluation."""
    run = Run.load(path, player=player, device=device, precision=precision)
    ep = run_test_episodes(run, episodes, seed)
    out = {"run": str(path), "method": run.cfg.method, "npcs": run.cfg.npcs, "seed": run.cfg.seed,
           "test_seed": seed, "trained_episodes": run.episode, "device": run.agent.device.type,
           "precision": run.agent.precision, **metrics(ep, run.world.cfg.horizon)}
    own = player is None and run.agent.precision == run.cfg.precision
    if save and own:  # one file per (episodes, test seed): a re-run rewrites the same numbers
        write_json(eval_path(path, episodes, seed), out)
        if scenarios:
            from failmaker.scenarios import build_records, write_scenarios

            records = build_records(run, ep, np.arange(episodes), seed)
            out["scenarios"] = str(write_scenarios(Path(path) / "scenarios", records, episodes, seed))
    return out


def eval_path(run: Path, episodes: int, seed: int = TEST_SEED) -> Path:
    return Path(run) / "eval" / f"episodes{episodes}-seed{seed}.json"


def format_row(m: dict[str, Any]) -> str:
    ci = m["ci95"]
    lines = [f"{m['method']}  N={m['npcs']}  seed={m['seed']}  over {m['episodes']} test episodes",
             f"  player failure   {m['player_failure_pct']:6.2f}%  [{ci['player_failure_pct'][0]:.2f}, {ci['player_failure_pct'][1]:.2f}]",
             f"  natural failure  {m['natural_failure_pct']:6.2f}%  [{ci['natural_failure_pct'][0]:.2f}, {ci['natural_failure_pct'][1]:.2f}]"]
    k = m["failure_kinds"]
    contact = ("npc", "npc_drove_in", "player_drove_in")
    lines.append("    player failed by: " + ", ".join(f"{name} {v:.2f}%" for name, v in k["player"].items()
                                                      if name not in contact)
                 + f", NPC contact {k['player']['npc']:.2f}% (NPC drove in {k['player']['npc_drove_in']:.2f}%, "
                   f"player drove in {k['player']['player_drove_in']:.2f}%)")
    for i, v in enumerate(m["npc_failure_pct"]):
        lo, hi = ci["npc_failure_pct"][i]
        kind = k["npc"][i]
        lines.append(f"  NPC {i + 1} failure    {v:6.2f}%  [{lo:.2f}, {hi:.2f}]   personal return "
                     f"{m['personal_return'][i]:8.3f}   end distance to goal {m['goal_distance'][i]:.3f}")
        lines.append(f"    touched player {kind['player']:.2f}% (drove in {kind['player_npc_drove_in']:.2f}%, "
                     f"was driven into {kind['player_player_drove_in']:.2f}%), another NPC {kind['npc']:.2f}%, "
                     + ", ".join(f"{name} {v:.2f}%" for name, v in kind.items()
                                 if name not in ("player", "npc", "player_npc_drove_in", "player_player_drove_in")))
    return "\n".join(lines)
