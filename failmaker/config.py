"""Training configuration: one dataclass, defaults that reproduce the paper, seven methods
(named configurations and the paper's values: presets.py)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, fields
from typing import Any

from failmaker.errors import ConfigError
from failmaker.knobs import AT_LEAST_1, NON_NEGATIVE, POSITIVE, UNIT, Range, check_number, field_type, knob
from failmaker.methods import METHODS, Method
from failmaker.presets import FALLBACK_TRAIN, PAPER_TRAIN, saved_train


# the knobs of fine-tuning a warm start: a world's train_defaults["warm"] gives their defaults
# for a warm-started run (a cold run keeps the plain defaults); warm_start "n1" trains its
# source with them at the cold defaults
WARM_KNOBS = ("actor_delay", "actor_anchor", "warm_candidates", "warm_restarts", "warm_subsets", "restarts")
WARM_CANDIDATES_KEPT = 8  # validated actors a run with select_every keeps for runs warm-started from it
WARM_N1 = "n1"  # warm_start: this configuration's one-NPC run, next to the run folder
MACHINE_RESOLVED = ("device", "precision")  # `auto` resolves them per machine (bf16 with AMX, cuda with a GPU)


_THE_WORLDS = "(default: the world's; paper: {})"


@dataclass
class TrainConfig:
    """Every option of a training run; each field's help text is also its `failmaker train` flag's."""

    world: str = knob("particle", help="World to train in: particle, driving, or a user's world as "
                      "module:Class or path/to/world.py:Class.")
    npcs: int = knob(1, help="Number of NPCs N.", range=AT_LEAST_1)
    method: str = knob("failmaker", help=f"Method (a Table 1 row), one of: {', '.join(METHODS)}.",
                       choices=tuple(METHODS))
    seed: int = knob(0, help="Seed of everything random in the run.", range=NON_NEGATIVE)
    restart: int = knob(0, help="An independent repeat of this configuration and seed: r > 0 draws the run's "
                        "random streams from (seed, r) (0: from the seed alone); warm_restarts trains "
                        "one-NPC restarts 1, 2, ...", range=NON_NEGATIVE)
    restarts: int | None = knob(
        None, help="With select_every: train this run and R-1 independent restarts of it (restarts 1 .. R-1, folders "
        "<run>-r<k>) and deliver the policy that scores best on the validation episodes (shared by all restarts): "
        "which attack a run settles on can differ by its random streams, and a user runs one seed (1: the run "
        "alone, the paper; R runs cost R times as long; default: the world's; driving: 3 for a run that starts "
        "cold, 1 for one warm-started from them, whose warm_restarts already chooses among them).",
        range=AT_LEAST_1)
    player: str | None = knob(None, help="Player under test: module:Class or path/to/file.py:Class "
                              "(default: the world's built-in player).")
    episodes: int = knob(0, help="Training episodes M; 0: the world's budget (its train_defaults), "
                         "that of its results/<world>/table1.md.", range=NON_NEGATIVE)
    parallel_episodes: int = knob(32, help="Episodes simulated at once; updates still count per episode.",
                                  range=AT_LEAST_1)
    updates_per_episode: float = knob(1.0, help="Network updates per training episode (Algorithm 1: one "
                                      "after every episode).", range=NON_NEGATIVE)
    alpha: float | None = knob(None, help="Scale of the adversarial reward (eq. 1) " + _THE_WORLDS.format(30) + ".",
                               range=NON_NEGATIVE)
    beta: float = knob(2.0, help="Contribution function exp(-beta d) (eq. 4).", range=POSITIVE)
    w_base: float = knob(0.9, help="w(k) = w_base^(k-1).", range=UNIT)
    K: int | None = knob(None, help="CI depth K, at most N (default: 1 for N=1, else 2).", range=AT_LEAST_1)
    ci_mode: str | None = knob(
        None, help="CI re-runs: 'replay' (the kept NPCs replay their recorded actions, open-loop) or 'closed-loop' "
        "(they act again by their policies with the episode's noise) (default: the world's; particle "
        "'closed-loop', driving 'replay').", choices=("replay", "closed-loop"))
    eta_before: float = knob(0.5, help="PS-RBP share of a minibatch from D+ before eta_switch episodes.", range=UNIT)
    eta_after: float = knob(0.25, help="PS-RBP share of a minibatch from D+ from eta_switch episodes on.", range=UNIT)
    eta_switch: int = knob(2500, help="Episode at which the PS-RBP share changes from eta_before to eta_after.",
                           range=NON_NEGATIVE)
    psrbp_mode: str | None = knob(
        None, help="PS-RBP's minibatch: 'paper' (a share eta of it from D+, the episodes the player survived, "
        "whatever the buffers hold) or 'toward_failures' (at most D+'s share of the stored rows: the partition "
        "only raises the share of failures, and once failures are the common case samples uniformly) "
        + _THE_WORLDS.format("paper") + ".", choices=("paper", "toward_failures"))
    lr: float = knob(0.01, help="Learning rate (Adam) of actors and critics.", range=POSITIVE)
    actor_lr: float = knob(0.0, help="The actors' learning rate when it differs from the critics' (0: lr, as in "
                           "the paper); a slower actor follows a critic that has caught up with it.",
                           range=NON_NEGATIVE)
    gamma: float = knob(0.95, help="Discount factor.", range=UNIT)
    tau: float = knob(0.01, help="Soft update of the target networks: theta' <- tau theta + (1 - tau) theta'.",
                      range=UNIT)
    grad_clip: float = knob(0.5, help="Gradient norm limit of each NPC's actor and critic per update (0: no clipping).",
                            range=NON_NEGATIVE)
    hidden: tuple[int, ...] = knob((), help="Hidden layer widths of actors and critics, e.g. 256,256,256 (default: "
                                   "the world's train_defaults; the paper's: 64,64 particle, 256,256,256 driving).", range=AT_LEAST_1)
    batch_size: int = knob(1024, help="Transitions per minibatch S.", range=AT_LEAST_1)
    buffer_size: int = knob(1_000_000, help="Replay buffer capacity in transitions, per buffer (D+ and D- each "
                            "under PS-RBP).", range=AT_LEAST_1)
    warmup: int = knob(1024, help="Transitions stored before the first update.", range=NON_NEGATIVE)
    noise_sigma: float | list[float] = knob(
        0.2, help="Gaussian exploration noise: one sigma for every action dimension, or one per dimension "
        "separated by commas (driving: acceleration,steering, e.g. 0.2,0.05); actions are clipped to [-1, 1] after.",
        range=NON_NEGATIVE)
    noise_hold_sigma: float | list[float] = knob(
        0.0, help="Sigma of a second exploration offset, drawn once per episode and NPC and held for the whole "
        "episode, on top of noise_sigma's per-step noise: one value or one per action dimension (0: none, the "
        "paper). It explores sustained deviations (a slower pace, a lateral offset) that per-step noise averages "
        "away.", range=NON_NEGATIVE)
    noise_hold_segments: int = knob(
        1, help="With noise_hold_sigma: the episode is cut into this many equal time segments and the held "
        "offset is redrawn at the start of each (1: one offset for the whole episode). Explores sequences "
        "(speed up, then move over) that one constant offset cannot.", range=AT_LEAST_1)
    noise_correlation: float | None = knob(
        None, help="Step-to-step correlation rho of the exploration noise (AR(1), stationary sigma kept): 0 "
        "independent draws, 0.9 deviations held for ~10 steps " + _THE_WORLDS.format(0) + ".",
        range=Range(0, 1, hi_open=True))
    player_failure_end: str | None = knob(
        None, help="At the player's failure: 'terminal' (done = 1, no bootstrap: Algorithm 1 as written) or "
        "'bootstrap' (the NPCs' value goes on as at a time limit; the episode still ends there) "
        + _THE_WORLDS.format("terminal") + ".", choices=("terminal", "bootstrap"))
    actor_zero_init: bool | None = knob(
        None, help="Actors' last layer starts at zero: every NPC begins with the zero action (with the driving "
        "world's npc_control=target/residual: the lane-keeping driver), learning only deviations "
        + _THE_WORLDS.format("off") + ".")
    failed_npc_credit: str | None = knob(
        None, help="An NPC that itself failed in a failure episode: 'keep' its adversarial reward or 'forfeit' it "
        "(r_bar = 0; i* is chosen among the contributors that did not fail), so that touching the player never "
        "pays; 'forfeit_all': a failure episode in which any NPC failed pays no NPC (only natural failures "
        "are rewarded, so no accomplice profits from another NPC's crash; with one NPC it is forfeit and saved so) "
        + _THE_WORLDS.format("keep") + ".",
        choices=("keep", "forfeit", "forfeit_all"))
    advra_timing: str | None = knob(
        None, help="When AdvRA pays a failure: 'spread' (eq. 3: step t its share w(k) g_i^t / sum_t g_i*^t, the "
        "paper) or 'at_failure' (each NPC's eq.-3 total paid at the episode's last step: the split among the NPCs "
        "kept, the spread over time dropped; with one NPC it is the unit reward at the failure, as without AdvRA) "
        + _THE_WORLDS.format("spread") + ".", choices=("spread", "at_failure"))
    actor_anchor: float | None = knob(
        None, help="lambda of an actor penalty lambda |Q| a^2 toward the zero action, or with warm_start lambda |Q| "
        "(a - the started policy's a)^2 (0: none); with a base "
        "driver under the zero action (npc_control=residual/target) it anchors the NPCs to driving, so that only "
        "deviations the critic values clearly get learned " + _THE_WORLDS.format(0) + ".", range=NON_NEGATIVE)
    share_actor: bool | None = knob(
        None, help="One actor network for every NPC, fed each NPC's own (egocentric) observation, instead of "
        "one per NPC (MADDPG's); critics stay one per NPC. NPCs then learn one driving style and take roles "
        "from what they see, with N times the data per network " + _THE_WORLDS.format("off") + ".")
    twin_critics: bool | None = knob(
        None, help="TD3's clipped double Q: two critics per NPC, TD targets from their minimum, the actor "
        "ascends the first (against the overestimation that makes DDPG policies rise and collapse) "
        + _THE_WORLDS.format("off") + ".")
    target_noise: float | None = knob(
        None, help="TD3's target-policy smoothing: sigma of Gaussian noise (each draw clipped to +-0.5) added "
        "to the target actors' actions in the TD target (0: none) " + _THE_WORLDS.format(0) + ".",
        range=NON_NEGATIVE)
    checkpoint_every: int = knob(1000, help="Write checkpoints/latest.pt every this many episodes.", range=AT_LEAST_1)
    select_every: int | None = knob(
        None, help="Every this many episodes, play the deterministic policy on select_episodes held-out initial "
        "states (not the test states) and deliver the best as checkpoints/final.pt: natural failure % for "
        "methods with an adversarial reward, r_hat summed over the played steps for Good Agent; 0: deliver the "
        "last policy (Algorithm 1) " + _THE_WORLDS.format(0) + ".", range=NON_NEGATIVE)
    select_npc_penalty: float | None = knob(
        None, help="With select_every, an adversarial method's validation score is natural failure % minus this "
        "times the % of validation episodes in which some NPC failed (0: natural failure % alone) "
        + _THE_WORLDS.format(0) + ".", range=NON_NEGATIVE)
    revert_below: float | None = knob(
        None, help="With select_every, a validation scoring more than this many points below the best one so far "
        "sends the learner back to that best policy (networks and optimizers; the replay buffers keep every "
        "episode), so a policy that collapses does not take the rest of the run with it (0: never) "
        + _THE_WORLDS.format(0) + ".", range=NON_NEGATIVE)
    warm_start: str | None = knob(
        None, help="Where this run's NPC actors start: a finished run folder of the same world, options and network "
        "sizes with no more NPCs (e.g. N = 1), NPC j as its NPC j mod n, the other NPCs' features at zero weight; "
        "'{seed}' and '{method}' in the path are this run's (a sweep: one source per cell); 'n1': this "
        "configuration's one-NPC run, the folder <world>-<method>-n1-s<seed> next to the run folder, trained "
        "first when missing (in a sweep: the grid's N=1 cell) and reused when it holds that configuration; with "
        "select_every the started policy is validated at episode 0 too; empty: none, the paper. Ignored with one "
        "NPC " + _THE_WORLDS.format("none") + "; a warm-started run's actor_delay and actor_anchor default to "
        "the world's train_defaults['warm'].")
    warm_candidates: int | None = knob(
        None, help="With warm_start and select_every: how many of the source run's best validated policies "
        f"(its delivered one first, at most {WARM_CANDIDATES_KEPT}) are played on this run's validation episodes "
        "at episode 0; the run starts from the one that scores best here, so an attack that works for one NPC but "
        "not for several is not the only one handed on (1: the delivered policy; default: the world's; paper: 1).", range=AT_LEAST_1)
    warm_restarts: int | None = knob(
        None, help="With warm_start 'n1' and select_every: train this many one-NPC runs (the source and its "
        "restarts 1 .. R-1, folders <source>-r<k>) and start from the best of all their candidates on this run's "
        "validation episodes: the attack a lone NPC settles on differs by run, and one that works alone may not "
        "work for several NPCs (1: the source alone; default: the world's; driving: 3 with a warm start, else "
        "1; paper: 1).", range=AT_LEAST_1)
    warm_subsets: bool | None = knob(
        None, help="With warm_start and select_every: also try each candidate with fewer of its NPCs warm, the "
        "others starting as in a cold run (with actor_zero_init: the lane-keeping driver), dropping one NPC at a "
        "time while that raises the validation score; in a crowd, copies of one lone attacker get in each other's "
        "way (off: every NPC warm; default: the world's, off in both built-in worlds: at driving N = 3 it raised "
        "the start's validation score on two seeds of three but the test natural failure on one, "
        "results/driving/ablation.md; paper: off).")
    warm_npcs: int = knob(
        0, help="With warm_start: how many NPCs start from the source (NPC j < warm_npcs as its NPC j mod n); the "
        "others start as in a cold run (0: all).", range=NON_NEGATIVE)
    actor_delay: int | None = knob(
        None, help="Network updates that train the critics only before the actors start learning "
        "(0: both from the first, the paper); with warm_start the critics first learn the started policy's value "
        "(default: the world's; driving: 1000 with a warm start, else 0).", range=NON_NEGATIVE)
    select_episodes: int = knob(200, help="Held-out initial states of each select_every validation.",
                                range=NON_NEGATIVE)
    confirm_episodes: int | None = knob(
        None, help="With select_every: at the end, play every policy the run could deliver (its kept validated "
        "ones, its restarts', with a warm start its sources') on this many further held-out initial states and "
        "deliver the best there (ties: the validation pick), since the best of many 200-episode validations is "
        "mostly the luckiest; 0: the validation pick (failmaker/confirm.py; default: the world's; driving and "
        "particle: 1000; paper: 0).", range=NON_NEGATIVE)
    device: str = knob("auto", help="Where the networks run: cpu, cuda or auto (a GPU when torch sees one); saved "
                       "resolved in config.json.")
    precision: str = knob("auto", help="fp32, bf16 (mixed: bf16 matmuls, float32 weights, optimizer and TD "
                          "targets) or auto (bf16 where the CPU has AMX / AVX-512-bf16 units or the GPU supports "
                          "bf16, and the networks are >= 128 wide; else fp32); saved resolved in config.json.")
    world_config: dict[str, Any] = knob(help="Overrides of the world's options (train: --world-opt KEY=VALUE).",
                                        flag=False, default_factory=dict)

    def __post_init__(self) -> None:
        from failmaker.envs.registry import canonical, world_spec

        self.world = canonical(self.world)  # a user's world file is saved by its absolute path
        defaults = {**FALLBACK_TRAIN, **world_spec(self.world).train_defaults}
        if self.warm_start is None:
            self.warm_start = defaults.get("warm_start", "")
        own_source = self.warm_start == WARM_N1 and self.npcs == 1
        if own_source:
            self.warm_start = ""  # a one-NPC run is its own source (so its warm knobs mean nothing)
        if not self.warm_start:
            self.warm_npcs = 0
            self.warm_subsets = False
        asked_candidates, asked_restarts, asked_subsets = self.warm_candidates, self.warm_restarts, self.warm_subsets
        asked_runs, asked_confirm = self.restarts, self.confirm_episodes
        if self.restart and self.restarts is None:
            self.restarts = 1  # a restart is one run
        if self.warm_start:  # a warm-started run: its fine-tuning knobs' defaults
            defaults = {**defaults, **{k: v for k, v in defaults.get("warm", {}).items() if k in WARM_KNOBS}}
        for name, paper in PAPER_TRAIN.items():
            if getattr(self, name) is None:
                setattr(self, name, defaults.get(name, paper))
        if self.episodes == 0:
            self.episodes = defaults["episodes"]
        if not self.hidden:
            self.hidden = defaults["hidden"]
        if self.K is None:
            self.K = 1 if self.npcs == 1 else 2
        if self.npcs == 1 and self.failed_npc_credit == "forfeit_all":
            self.failed_npc_credit = "forfeit"  # one NPC: the same rule, so one config (and one warm source)
        for f in fields(self):  # every choice and every number against its field's metadata
            value, choices, rng = getattr(self, f.name), f.metadata.get("choices"), f.metadata.get("range")
            if choices is not None and value not in choices:
                raise ConfigError(f"unknown {f.name} {value!r}; choose one of {', '.join(choices)}")
            if rng is not None:
                check_number(TrainConfig, f.name, value, rng)
                if field_type(TrainConfig, f.name)[0] is float:  # 1 and 1.0 of a float knob: one value, one config hash
                    setattr(self, f.name, [float(v) for v in value] if isinstance(value, (list, tuple))
                            else float(value))
        if self.K > self.npcs:
            raise ConfigError(f"K must be in [1, npcs={self.npcs}], got {self.K}")
        if self.select_every and not self.select_episodes:
            raise ConfigError("select_every needs select_episodes >= 1")
        if self.warm_candidates > WARM_CANDIDATES_KEPT:
            raise ConfigError(f"warm_candidates {self.warm_candidates}: a run keeps its {WARM_CANDIDATES_KEPT} best "
                              "validated policies, choose at most that many")
        # candidates are chosen on validation episodes: without them a world default quietly means 1
        for name, asked, usable, needs in (
                ("warm_candidates", asked_candidates, bool(self.warm_start), "warm_start"),
                ("warm_restarts", asked_restarts, self.warm_start == WARM_N1, "warm_start 'n1'")):
            if getattr(self, name) > 1 and not (usable and self.select_every):
                if asked is not None and not own_source:
                    raise ConfigError(f"{name} {getattr(self, name)} needs {needs} and select_every >= 1 "
                                      "(the candidates are chosen on validation episodes)")
                setattr(self, name, 1)
        if self.warm_subsets and not self.select_every:
            if asked_subsets:
                raise ConfigError("warm_subsets needs select_every >= 1 (the NPCs kept warm are chosen on "
                                  "validation episodes)")
            self.warm_subsets = False
        if self.restarts > 1 and not self.select_every and asked_runs is None:
            self.restarts = 1  # a world default without validation episodes to choose on
        if self.restarts > 1 and not self.select_every:
            raise ConfigError(f"restarts {self.restarts} needs select_every >= 1 (the delivered run is chosen on "
                              "validation episodes)")
        if self.restarts > 1 and self.restart:
            raise ConfigError(f"restart {self.restart} with restarts {self.restarts}: a restart is one run; "
                              "restarts belongs to restart 0")
        if self.confirm_episodes and not self.select_every:
            if asked_confirm is not None:
                raise ConfigError(f"confirm_episodes {self.confirm_episodes} needs select_every >= 1 (it confirms "
                                  "the validated policies)")
            self.confirm_episodes = 0  # a world default without validated policies to confirm
        if self.revert_below and not self.select_every:
            raise ConfigError("revert_below needs select_every >= 1 (it goes back to the best validated policy)")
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
        train = saved_train(meta["train"])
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
        from pathlib import Path

        from failmaker.envs.registry import world_spec
        from failmaker.restarts import restart_path

        run = Path("runs") / f"{world_spec(self.world).name}-{self.method}-n{self.npcs}-s{self.seed}"
        return str(restart_path(run, self.restart) if self.restart else run)

    @property
    def stream_seed(self) -> int:
        """What the run's random streams are drawn from: the seed, or (seed, restart) for a restart."""
        import numpy as np

        if not self.restart:
            return self.seed
        return int(np.random.SeedSequence([self.seed, self.restart]).generate_state(1, np.uint64)[0] >> 1)


def knob_type(name: str) -> tuple[type, str]:
    """A TrainConfig field's value type and shape (knobs.field_type)."""
    return field_type(TrainConfig, name)
