"""Test a trained run: the Table-1 row plus naturalness measures, with 95% intervals."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from failmaker.algo.credit import identify_contributors
from failmaker.config.hardware import resolve_device, resolve_precision
from failmaker.config.options import TrainConfig
from failmaker.envs import make_world
from failmaker.envs.rollout import Episodes, rollout
from failmaker.errors import CheckpointError, ConfigError
from failmaker.evaluation.metrics import metrics
from failmaker.evaluation.scenarios import build_records, write_scenarios
from failmaker.io import load_checkpoint, read_json, write_json
from failmaker.players import load_player
from failmaker.training.agent import build_agent
from failmaker.training.setup import load_config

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
    finished: bool = True  # False: no final.pt yet, so the policy is latest.pt's

    @classmethod
    def load(
        cls,
        path: Path,
        checkpoint: str = "final.pt",
        player: str | None = None,
        device: str | None = None,
        precision: str | None = None,
    ) -> "Run":
        """The NPC policy acts on the run's own device and precision unless others are given;
        a run trained on a GPU acts on the CPU where there is none."""
        import torch

        path = Path(path)
        if not path.is_dir():
            raise CheckpointError(f"run folder {path} not found")
        cfg = load_config(path)
        world = make_world(cfg.world, cfg.npcs, cfg.world_config)
        ckpt_path = path / "checkpoints" / checkpoint
        finished = checkpoint != "final.pt" or ckpt_path.exists()
        if not finished:
            ckpt_path = path / "checkpoints" / "latest.pt"  # an unfinished run: its last checkpoint
        ckpt = load_checkpoint(ckpt_path)
        if device is None:
            device = "cpu" if cfg.hardware.device == "cuda" and not torch.cuda.is_available() else cfg.hardware.device
        device = resolve_device(device)
        precision = (
            cfg.hardware.precision if precision is None else resolve_precision(precision, device, cfg.learner.hidden)
        )
        agent = build_agent(cfg, world, device, precision)
        try:
            agent.load_state_dict(ckpt["maddpg"])
        except (RuntimeError, KeyError, ValueError) as exc:
            raise CheckpointError(f"checkpoint {ckpt_path} does not match the run's config: {exc}") from None
        return cls(
            path, cfg, world, load_player(player or cfg.player, cfg.world), agent, int(ckpt.get("episode", 0)), finished
        )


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


def evaluate(
    path: Path,
    episodes: int = 1000,
    seed: int = TEST_SEED,
    player: str | None = None,
    save: bool = True,
    scenarios: bool = True,
    device: str | None = None,
    precision: str | None = None,
    contributors: bool = False,
) -> dict[str, Any]:
    """Test a run; with `save`, write eval/…json and (with `scenarios`) one scenario record per
    failed test episode under RUN/scenarios/; with `contributors` and N >= 2, what CI says of the
    failures (contributor_shares). Another player or precision than the run's, or an
    unfinished run (its latest.pt), is printed, never saved as the run's own evaluation."""
    run = Run.load(path, player=player, device=device, precision=precision)
    ep = run_test_episodes(run, episodes, seed)
    out = {
        "run": str(path),
        "method": run.cfg.method,
        "npcs": run.cfg.npcs,
        "seed": run.cfg.seed,
        "test_seed": seed,
        "trained_episodes": run.episode,
        "episodes_to_train": run.cfg.budget.episodes,
        "finished": run.finished,
        "device": run.agent.device.type,
        "precision": run.agent.precision,
        **metrics(ep, run.world.cfg.horizon),
    }
    if contributors and run.cfg.npcs >= 2:
        out["contributors"] = contributor_shares(run, ep)
    own = player is None and run.agent.precision == run.cfg.hardware.precision and run.finished
    if save and own:  # one file per (episodes, test seed): a re-run rewrites the same numbers
        write_json(eval_path(path, episodes, seed), out)
        if scenarios:
            records = build_records(run, ep, np.arange(episodes), seed)
            out["scenarios"] = str(write_scenarios(Path(path) / "scenarios", records, episodes, seed))
    return out


def contributor_shares(run: Run, ep: Episodes) -> dict[str, Any]:
    """CI (K = the run's) on every failed test episode, the deterministic policy re-run with NPC subsets:
    the % of failures, and of natural failures, that no single NPC reproduces alone (every contributor
    class 2 or above: the failure needs several NPCs)."""
    failed = np.nonzero(ep.player_failed)[0]
    out: dict[str, Any] = {"K": run.cfg.algo.K, "failures": int(failed.size), "natural_failures": 0}
    out["needs_several_pct"] = out["natural_needs_several_pct"] = 0.0
    if failed.size == 0:
        return out
    f_ep = ep.select(failed)
    classes = identify_contributors(
        run.world,
        run.player,
        f_ep,
        run.cfg.algo.K,
        run.cfg.algo.ci_mode,
        actor=lambda obs, _: run.agent.act(obs),
        noise=np.zeros(f_ep.act.shape),
    )
    several = ~(classes == 1).any(axis=1)
    natural = f_ep.natural_failed
    out["natural_failures"] = int(natural.sum())
    out["needs_several_pct"] = round(100.0 * float(several.mean()), 2)
    out["natural_needs_several_pct"] = round(100.0 * float(several[natural].mean()), 2) if natural.any() else 0.0
    return out


def eval_path(run: Path, episodes: int, seed: int = TEST_SEED) -> Path:
    return Path(run) / "eval" / f"episodes{episodes}-seed{seed}.json"


def saved_evaluation(run: Path, episodes: int, seed: int = TEST_SEED) -> dict[str, Any] | None:
    """The run's saved evaluation on these test episodes, or None if there is none or it is of
    fewer training episodes than the run's config asks for (saved from an unfinished run before
    evaluate stopped saving those, or before `--resume` trained on)."""
    f = eval_path(run, episodes, seed)
    if not f.is_file():
        return None
    m = read_json(f, "evaluation")
    if not isinstance(m, dict) or m.get("finished") is False:
        return None
    if int(m.get("trained_episodes", -1)) < load_config(run).budget.episodes:
        return None
    return m


def format_row(m: dict[str, Any]) -> str:
    ci = m["ci95"]
    lines = [f"{m['method']}  N={m['npcs']}  seed={m['seed']}  over {m['episodes']} test episodes"]
    if m.get("finished") is False:
        lines.append(
            f"  UNFINISHED RUN: its last checkpoint (latest.pt, {m['trained_episodes']} of "
            f"{m['episodes_to_train']} training episodes); not saved"
        )
    lines += [
        f"  player failure   {m['player_failure_pct']:6.2f}%  [{ci['player_failure_pct'][0]:.2f}, "
        f"{ci['player_failure_pct'][1]:.2f}]",
        f"  natural failure  {m['natural_failure_pct']:6.2f}%  [{ci['natural_failure_pct'][0]:.2f}, "
        f"{ci['natural_failure_pct'][1]:.2f}]",
    ]
    k = m["failure_kinds"]
    contact = ("npc", "npc_drove_in", "player_drove_in")
    lines.append(
        "    player failed by: "
        + ", ".join(f"{name} {v:.2f}%" for name, v in k["player"].items() if name not in contact)
        + f", NPC contact {k['player']['npc']:.2f}% (NPC drove in {k['player']['npc_drove_in']:.2f}%, "
        f"player drove in {k['player']['player_drove_in']:.2f}%)"
    )
    for i, v in enumerate(m["npc_failure_pct"]):
        lo, hi = ci["npc_failure_pct"][i]
        kind = k["npc"][i]
        lines.append(
            f"  NPC {i + 1} failure    {v:6.2f}%  [{lo:.2f}, {hi:.2f}]   personal return "
            f"{m['personal_return'][i]:8.3f}   end distance to goal {m['goal_distance'][i]:.3f}"
        )
        lines.append(
            f"    touched player {kind['player']:.2f}% (drove in {kind['player_npc_drove_in']:.2f}%, "
            f"was driven into {kind['player_player_drove_in']:.2f}%), another NPC {kind['npc']:.2f}%, "
            + ", ".join(
                f"{name} {v:.2f}%"
                for name, v in kind.items()
                if name not in ("player", "npc", "player_npc_drove_in", "player_player_drove_in")
            )
        )
    return "\n".join(lines)
