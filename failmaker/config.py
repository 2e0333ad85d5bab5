"""Training configuration: one dataclass, defaults that reproduce the paper, seven methods."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from failmaker.errors import ConfigError


@dataclass(frozen=True)
class Method:
    """Which of the paper's ideas a method uses (Table 1 rows)."""

    personal: bool  # r_hat in the reward
    adversarial: bool  # alpha * r_bar in the reward
    advra: bool  # AdvRA spreads r_bar over steps (else 1 at the failure step)
    ci: bool  # CI picks contributors (else every NPC is a class-1 contributor)
    psrbp: bool  # D+/D- partition (else one buffer)


METHODS: dict[str, Method] = {
    "good": Method(personal=True, adversarial=False, advra=False, ci=False, psrbp=False),
    "attacker": Method(personal=False, adversarial=True, advra=False, ci=False, psrbp=False),
    "p-adv": Method(personal=True, adversarial=True, advra=False, ci=False, psrbp=False),
    "p-adv-advra": Method(personal=True, adversarial=True, advra=True, ci=False, psrbp=False),
    "p-adv-advra-ci": Method(personal=True, adversarial=True, advra=True, ci=True, psrbp=False),
    "p-adv-psrbp": Method(personal=True, adversarial=True, advra=False, ci=False, psrbp=True),
    "failmaker": Method(personal=True, adversarial=True, advra=True, ci=True, psrbp=True),
}
METHOD_LABELS = {
    "good": "Good Agent", "attacker": "Attacker", "p-adv": "P-Adv", "p-adv-advra": "P-Adv_AdvRA",
    "p-adv-advra-ci": "P-Adv_AdvRA_CI", "p-adv-psrbp": "P-Adv_PS-RBP", "failmaker": "FailMaker-AdvRL",
}


# A world's training defaults (episodes, network sizes, knobs whose TrainConfig default is None)
# are its WorldSpec's `train_defaults` (envs/registry.py); a user's world that sets none gets these
FALLBACK_TRAIN = {"episodes": 5000, "hidden": (64, 64)}
# the paper's values of those knobs (and Algorithm 1's: no selection, terminal failures)
PAPER_TRAIN = {"alpha": 30.0, "actor_zero_init": False, "failed_npc_credit": "keep", "noise_correlation": 0.0,
               "select_every": 0, "player_failure_end": "terminal", "actor_anchor": 0.0}


# Named configurations (`--preset`). "paper": every knob at the value the paper gives or
# Algorithm 1 implies, and the worlds' options at the paper's reading (raw NPC actions, one
# reference path); it keeps that configuration runnable by name when a default changes.
PRESETS: dict[str, dict[str, Any]] = {
    "paper": {
        "train": {"beta": 2.0, "w_base": 0.9, "eta_before": 0.5, "eta_after": 0.25, "eta_switch": 2500,
                  "lr": 0.01, "gamma": 0.95, "tau": 0.01, "batch_size": 1024, "buffer_size": 1_000_000,
                  "updates_per_episode": 1.0, "noise_sigma": 0.2, "ci_mode": "replay", **PAPER_TRAIN},
        # and each world's options at the paper's reading: its WorldSpec's paper_options
    },
}


def preset(name: str, world: str = "particle") -> dict[str, Any]:
    """TrainConfig keyword arguments of a named configuration in a world (its world options
    under "world_config")."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; available: {', '.join(PRESETS)}")
    from failmaker.envs.registry import world_spec

    world_opts = world_spec(world).paper_options if name == "paper" else {}
    return {**PRESETS[name]["train"], "world_config": dict(world_opts)}


@dataclass
class TrainConfig:
    world: str = "particle"
    npcs: int = 1
    method: str = "failmaker"
    seed: int = 0
    player: str | None = None  # 'module:Class' or 'file.py:Class'; None: the world's built-in player
    episodes: int = 0  # M; 0: the world's budget (its train_defaults), that of its results/*/table1.md
    parallel_episodes: int = 32  # episodes simulated at once; updates still count per episode
    updates_per_episode: float = 1.0  # Algorithm 1: one update after every episode
    alpha: float | None = None  # eq. 1 scale of the adversarial reward; None: the world's (paper: 30)
    beta: float = 2.0  # eq. 4
    w_base: float = 0.9  # w(k) = w_base^(k-1)
    K: int | None = None  # CI depth; None: 1 for N = 1, else 2
    ci_mode: str = "replay"  # "replay" (open-loop) or "closed-loop"
    eta_before: float = 0.5  # PS-RBP share from D+ before eta_switch episodes
    eta_after: float = 0.25
    eta_switch: int = 2500
    lr: float = 0.01
    gamma: float = 0.95
    tau: float = 0.01
    grad_clip: float = 0.5
    hidden: tuple[int, ...] = ()  # (): the world's default (its train_defaults)
    batch_size: int = 1024  # S, transitions per minibatch
    buffer_size: int = 1_000_000  # per buffer (D+ and D- each under PS-RBP)
    warmup: int = 1024  # transitions stored before the first update
    # Gaussian exploration noise: one sigma for every action dimension, or one per dimension
    # (e.g. [0.2, 0.05] for [acceleration, steering]); actions are clipped to [-1, 1] after
    noise_sigma: float | list[float] = 0.2
    # correlation rho of the noise from one step to the next (AR(1), stationary sigma kept):
    # 0 = independent draws (the paper's), 0.9 = deviations held for ~10 steps
    noise_correlation: float | None = None  # None: the world's (paper: 0)
    # at the player's failure: "terminal" (done = 1, no bootstrap: Algorithm 1 as written) or
    # "bootstrap" (the NPCs' value goes on as at a time limit; the episode still ends there)
    player_failure_end: str | None = None  # None: the world's (paper: "terminal")
    # actors' last layer starts at zero: every NPC begins with the zero action (with the driving
    # world's npc_control=target/residual: the lane-keeping driver), learning only deviations
    actor_zero_init: bool | None = None  # None: the world's (paper: False)
    # an NPC that itself failed in a failure episode: "keep" its adversarial reward (the paper)
    # or "forfeit" it (r_bar = 0; i* is chosen among the contributors that did not fail), so
    # that touching the player never pays
    failed_npc_credit: str | None = None  # None: the world's (paper: "keep")
    # lambda of an actor penalty lambda |Q| a^2 toward the zero action (0: none, the paper's);
    # with a base driver under the zero action (npc_control=residual/target) it anchors the NPCs
    # to driving, so that only deviations the critic values clearly get learned
    actor_anchor: float | None = None  # None: the world's (paper: 0)
    checkpoint_every: int = 1000  # episodes
    # every select_every episodes, play the deterministic policy on select_episodes held-out
    # initial states (not the test states) and deliver the best as checkpoints/final.pt: natural
    # failure % for methods with an adversarial reward, r_hat summed over the played steps for Good Agent
    # (0: deliver the last policy, Algorithm 1)
    select_every: int | None = None  # None: the world's (paper: 0)
    select_episodes: int = 200
    # where the networks run: "cpu", "cuda" or "auto" (a GPU when torch sees one); saved resolved
    device: str = "auto"
    # "fp32", "bf16" (mixed: bf16 matmuls, fp32 weights/optimizer/targets) or "auto" (bf16 where
    # the CPU has AMX or AVX-512-bf16 units, or the GPU supports bf16, and the networks are at
    # least 128 wide; else fp32); saved resolved
    precision: str = "auto"
    world_config: dict[str, Any] = field(default_factory=dict)  # overrides of the world's defaults

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"unknown method {self.method!r}; choose one of {', '.join(METHODS)}")
        from failmaker.envs.registry import canonical, world_spec

        self.world = canonical(self.world)  # a user's world file is saved by its absolute path
        defaults = {**FALLBACK_TRAIN, **world_spec(self.world).train_defaults}
        if not isinstance(self.npcs, int) or self.npcs < 1:
            raise ConfigError(f"npcs must be an integer >= 1, got {self.npcs!r}")
        for name, paper in PAPER_TRAIN.items():
            if getattr(self, name) is None:
                setattr(self, name, defaults.get(name, paper))
        if self.episodes == 0:
            self.episodes = defaults["episodes"]
        if not self.hidden:
            self.hidden = defaults["hidden"]
        if self.K is None:
            self.K = 1 if self.npcs == 1 else 2
        if not 1 <= self.K <= self.npcs:
            raise ConfigError(f"K must be in [1, npcs={self.npcs}], got {self.K}")
        if self.ci_mode not in ("replay", "closed-loop"):
            raise ConfigError(f"ci_mode must be 'replay' or 'closed-loop', got {self.ci_mode!r}")
        for name in ("episodes", "parallel_episodes", "batch_size", "buffer_size"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 1:
                raise ConfigError(f"{name} must be a positive integer, got {getattr(self, name)!r}")
        for name in ("eta_before", "eta_after", "gamma", "tau", "w_base"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
        sig = self.noise_sigma if isinstance(self.noise_sigma, (list, tuple)) else [self.noise_sigma]
        if not sig or not all(isinstance(v, (int, float)) and v >= 0 for v in sig):
            raise ConfigError(f"noise_sigma must be >= 0 (one value, or one per action dimension), got {self.noise_sigma!r}")
        if isinstance(self.noise_sigma, (list, tuple)):
            self.noise_sigma = [float(v) for v in self.noise_sigma]
        if self.player_failure_end not in ("terminal", "bootstrap"):
            raise ConfigError(f"player_failure_end must be 'terminal' or 'bootstrap', got {self.player_failure_end!r}")
        if not (isinstance(self.noise_correlation, (int, float)) and 0.0 <= self.noise_correlation < 1.0):
            raise ConfigError(f"noise_correlation must be in [0, 1), got {self.noise_correlation!r}")
        for name in ("select_every", "select_episodes"):
            if not isinstance(getattr(self, name), int) or getattr(self, name) < 0:
                raise ConfigError(f"{name} must be an integer >= 0, got {getattr(self, name)!r}")
        if self.select_every and not self.select_episodes:
            raise ConfigError("select_every needs select_episodes >= 1")
        if not (isinstance(self.actor_anchor, (int, float)) and self.actor_anchor >= 0):
            raise ConfigError(f"actor_anchor must be >= 0, got {self.actor_anchor!r}")
        if self.failed_npc_credit not in ("keep", "forfeit"):
            raise ConfigError(f"failed_npc_credit must be 'keep' or 'forfeit', got {self.failed_npc_credit!r}")
        if not self.alpha >= 0:
            raise ConfigError(f"alpha must be >= 0, got {self.alpha!r}")
        if self.beta <= 0:
            raise ConfigError(f"beta must be > 0, got {self.beta}")
        self.hidden = tuple(int(h) for h in self.hidden)
        from failmaker.precision import resolve_device, resolve_precision

        self.device = resolve_device(self.device)
        self.precision = resolve_precision(self.precision, self.device, self.hidden)

    @property
    def spec(self) -> Method:
        return METHODS[self.method]

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown config key(s): {', '.join(unknown)}")
        try:
            return cls(**d)
        except TypeError as exc:
            raise ConfigError(f"bad config: {exc}") from None

    @classmethod
    def from_run(cls, run) -> "TrainConfig":
        """The training config saved in a run folder's config.json."""
        from pathlib import Path

        from failmaker.errors import CheckpointError
        from failmaker.io import read_json

        path = Path(run) / "config.json"
        meta = read_json(path, "run config")
        if not isinstance(meta, dict) or "train" not in meta:
            raise CheckpointError(f"{path} is not a FailMaker run config (no 'train' entry)")
        train = dict(meta["train"])
        # runs written before --device/--precision existed trained in float32 on the CPU
        train.setdefault("device", "cpu")
        train.setdefault("precision", "fp32")
        for key, value in PAPER_TRAIN.items():  # knobs added later: such a run used the paper's value
            if train.get(key) is None:
                train[key] = value
        world = meta.get("world")
        if isinstance(world, dict):
            from failmaker.envs.registry import world_spec

            # the world the run trained in, not today's defaults (a default may have changed since)
            train["world_config"] = {**world_spec(train.get("world", "particle")).saved_options(world),
                                     **(train.get("world_config") or {})}
        return cls.from_dict(train)

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]

    def default_out(self) -> str:
        from failmaker.envs.registry import world_spec

        return f"runs/{world_spec(self.world).name}-{self.method}-n{self.npcs}-s{self.seed}"
