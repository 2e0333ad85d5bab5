"""A run folder: config.json, checkpoints that continue a run exactly, curve.csv; and the
config checks a grid re-run makes before it reuses or resumes a folder."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import torch

from failmaker.config.options import TrainConfig
from failmaker.config.retired import check_not_retired
from failmaker.envs import make_world
from failmaker.envs.rollout import replay_policy, rollout
from failmaker.errors import CheckpointError, ConfigError
from failmaker.io import load_checkpoint, save_checkpoint, write_json, write_text
from failmaker.training.setup import load_config, saved_config

CURVE_WINDOW = 100  # Figure 3: failure rate over the previous 100 episodes


def _train_options(cfg: TrainConfig) -> dict:
    """A training config's options by their flat names, without its world overrides (the world is
    compared as resolved), with the retired options a saved run holds."""
    return {**{k: v for k, v in cfg.flat().items() if k != "world_config"}, **cfg.retired}


class RunFolder:
    """The Trainer's persistence (a mixin: it reads and sets the Trainer's state)."""

    def _prepare_out(self) -> None:
        out = self.out
        if (out / "config.json").exists():
            raise ConfigError(
                f"run folder {out} already holds a run; pass another --out or --resume it (nothing was overwritten)"
            )
        out.mkdir(parents=True, exist_ok=True)
        write_json(
            out / "config.json",
            {"train": self.cfg.to_dict(), "world": self.world.cfg.to_dict(), "config_hash": self.cfg.digest()},
        )

    def save(self, name: str, wall_s: float = 0.0) -> None:
        """Everything needed to continue exactly: networks, optimizers, RNG states, counters,
        the learning curve and the episode history the replay buffers are rebuilt from."""
        with self.profile("checkpoints"):
            hist = self._history_tensors()
            save_checkpoint(
                self.out / "checkpoints" / name,
                {
                    "maddpg": self.agent.state_dict(),
                    "episode": self.episode,
                    "updates": self.updates,
                    "update_credit": self._update_credit,
                    "wall_time_s": float(wall_s),
                    "rng": json.dumps([g.bit_generator.state for g in (self.rng_env, self.rng_noise, self.rng_sample)]),
                    "curve": json.dumps(self.curve),
                    "history": hist,
                    "validations": json.dumps(self.validations),
                    "candidates": self.candidates,
                    "warm_choice": json.dumps(self.warm_choice),
                    "config": json.dumps(self.cfg.to_dict(), sort_keys=True),
                    **({"selected": self.selected} if self.selected is not None else {}),
                    **({"validated": self.validated} if self.validated is not None else {}),
                },
            )
            write_text(self.out / "curve.csv", curve_csv(self.curve, self.world.n))

    def _history_tensors(self) -> dict[str, torch.Tensor]:
        if not self.history:
            return {}
        cat = lambda xs: torch.from_numpy(np.concatenate(xs))
        out = {k: cat([h[0][k] for h in self.history]) for k in self.history[0][0]}
        out["act"] = cat([h[1] for h in self.history])
        out["classes"] = cat([h[2] for h in self.history])
        out["round_sizes"] = torch.tensor([len(h[2]) for h in self.history])
        return out

    @classmethod
    def resume(cls, out: Path, progress: bool = True):
        """Continue a run from checkpoints/latest.pt with its saved config; the replay buffers
        are rebuilt by replaying the logged episodes, so the run goes on exactly as if it had
        never stopped. A run trained with a retired option cannot go on (ConfigError naming it)."""
        out = Path(out)
        cfg = load_config(out)
        check_not_retired(cfg.retired, f"resuming {out}")
        trainer = cls(cfg, out, progress)
        trainer._resumed = True
        ckpt_path = out / "checkpoints" / "latest.pt"
        if not ckpt_path.exists():  # killed before the first checkpoint: start over, same config
            return trainer
        ck = load_checkpoint(ckpt_path)
        try:  # as config.json is read, so that an option added since the checkpoint was written reads the same
            saved = saved_config(json.loads(ck["config"]))
        except (ConfigError, TypeError, ValueError) as exc:
            raise CheckpointError(f"{ckpt_path}: its config does not load ({exc})") from None
        if _train_options(saved) != _train_options(cfg):  # the world: by replay below
            raise CheckpointError(f"{ckpt_path} was written by another config than {out / 'config.json'}")
        try:
            trainer.agent.load_state_dict(ck["maddpg"])
            states = json.loads(ck["rng"])
            for g, st in zip((trainer.rng_env, trainer.rng_noise, trainer.rng_sample), states):
                g.bit_generator.state = st
            trainer.curve = json.loads(ck["curve"])
            trainer.episode, trainer.updates = int(ck["episode"]), int(ck["updates"])
            trainer._update_credit = float(ck["update_credit"])
            trainer._wall_before = float(ck.get("wall_time_s", 0.0))
            trainer._rebuild(ck["history"])
            trainer.selected = ck.get("selected")
            trainer.validations = json.loads(ck.get("validations", "[]"))
            trainer.candidates = list(ck.get("candidates", []))
            trainer.warm_choice = json.loads(ck.get("warm_choice", "[]"))
        except (KeyError, ValueError, TypeError, RuntimeError) as exc:
            raise CheckpointError(f"{ckpt_path} is incomplete or corrupted: {type(exc).__name__}: {exc}") from None
        return trainer

    def _rebuild(self, hist: dict[str, torch.Tensor]) -> None:
        if not hist:
            return
        sizes = hist["round_sizes"].tolist()
        state_keys = [k for k in hist if k not in ("act", "classes", "round_sizes")]
        start = 0
        for n in sizes:
            init = {k: hist[k][start : start + n].numpy() for k in state_keys}
            act, classes = hist["act"][start : start + n].numpy(), hist["classes"][start : start + n].numpy()
            ep = rollout(self.world, self.player, init, replay_policy(act))
            logged = [r["player_failed"] for r in self.curve[start : start + n]]
            if ep.player_failed.astype(int).tolist() != logged:
                raise CheckpointError(
                    "replaying the logged episodes does not give the logged failures: "
                    "the player or the world changed since the checkpoint"
                )
            self.store(ep, classes)
            self.history.append((init, act, classes))
            start += n
        if start != self.episode:
            raise CheckpointError(f"checkpoint history holds {start} episodes, its counter says {self.episode}")


def curve_csv(curve: list[dict], n: int) -> str:
    """Per-episode learning curve with the rolling 100-episode failure rates of Figure 3."""
    buf = io.StringIO()
    cols = [
        "episode",
        "player_failed",
        *[f"npc{i + 1}_failed" for i in range(n)],
        "player_fail_rate_100",
        "npc_fail_rate_100",
        "contributor_classes",
    ]
    w = csv.DictWriter(buf, fieldnames=cols)
    w.writeheader()
    p = np.array([r["player_failed"] for r in curve], dtype=float)
    q = np.array([max(r[f"npc{i + 1}_failed"] for i in range(n)) for r in curve], dtype=float)
    cp, cq = np.concatenate([[0], np.cumsum(p)]), np.concatenate([[0], np.cumsum(q)])
    for j, r in enumerate(curve):
        lo = max(0, j + 1 - CURVE_WINDOW)
        span = j + 1 - lo
        w.writerow(
            {
                **r,
                "player_fail_rate_100": f"{100 * (cp[j + 1] - cp[lo]) / span:.2f}",
                "npc_fail_rate_100": f"{100 * (cq[j + 1] - cq[lo]) / span:.2f}",
            }
        )
    return buf.getvalue()


def config_differences(have: TrainConfig, want: TrainConfig) -> list[str]:
    """The training options, then the world options ("world.KEY", as resolved), on which two configs differ."""
    world = lambda c: make_world(c.world, c.npcs, c.world_config).cfg.to_dict()
    a, b = _train_options(have), _train_options(want)
    diff = sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))
    wa, wb = world(have), world(want)
    return diff + sorted(f"world.{k}" for k in set(wa) | set(wb) if wa.get(k) != wb.get(k))


def check_same_config(out: Path, diff: list[str]) -> None:
    """A grid re-run reuses or resumes a cell only if it holds the same training config and world:
    ConfigError unless `diff` (config_differences of the run in `out` and the wanted one) is empty."""
    if diff:
        raise ConfigError(
            f"{out} holds a run of another configuration ({', '.join(diff[:6])}"
            f"{', ...' if len(diff) > 6 else ''} differ); pass another --out (nothing was overwritten)"
        )
