"""Every option of a training run, in groups: the run's identity at the top, then its budget, the
paper's algorithm, the learner (MADDPG), the selection of the delivered policy, the warm start and
the hardware. A field's `knob` carries its help text (also its `failmaker train` flag's), its range
or its choices. The flag of a field is its flat name (OPTIONS), the same in every command and in
`--config KEY=VALUE`. Fields left at None take the world's default or the paper's (resolve.py)."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from failmaker.config.hardware import Hardware
from failmaker.config.knobs import AT_LEAST_1, NON_NEGATIVE, POSITIVE, UNIT, check_number, field_type, knob
from failmaker.config.methods import METHODS, Method
from failmaker.config.retired import split_retired
from failmaker.errors import ConfigError

WARM_CANDIDATES_KEPT = 8  # validated actors a run with select_every keeps for runs warm-started from it
WARM_N1 = "n1"  # warm start: this configuration's one-NPC run, next to the run folder
_THE_WORLDS = "(default: the world's; paper: {})"


@dataclass
class Budget:
    """How much a run trains."""

    episodes: int = knob(0, help="Training episodes M; 0: the world's budget (its train_defaults).", range=NON_NEGATIVE)
    parallel_episodes: int = knob(
        32, help="Episodes simulated at once; updates still count per episode.", range=AT_LEAST_1
    )
    updates_per_episode: float = knob(
        1.0, help="Network updates per training episode (Algorithm 1: one after every episode).", range=NON_NEGATIVE
    )
    checkpoint_every: int = knob(1000, help="Write checkpoints/latest.pt every this many episodes.", range=AT_LEAST_1)


@dataclass
class Algorithm:
    """The paper's four ideas: the reward (eq. 1), CI, AdvRA (eqs. 3, 4) and PS-RBP."""

    alpha: float | None = knob(
        None, help="Scale of the adversarial reward (eq. 1) " + _THE_WORLDS.format(30) + ".", range=NON_NEGATIVE
    )
    beta: float = knob(2.0, help="Contribution function exp(-beta d) (eq. 4).", range=POSITIVE)
    w_base: float = knob(0.9, help="w(k) = w_base^(k-1).", range=UNIT)
    K: int | None = knob(None, help="CI depth K, at most N (default: 1 for N=1, else 2).", range=AT_LEAST_1)
    ci_mode: str | None = knob(
        None,
        help="CI re-runs: 'replay' (the kept NPCs replay their recorded actions, open-loop) or 'closed-loop' "
        "(they act again by their policies with the episode's noise) (default: the world's; particle "
        "'closed-loop', driving 'replay').",
        choices=("replay", "closed-loop"),
    )
    eta_before: float = knob(0.5, help="PS-RBP share of a minibatch from D+ before eta_switch episodes.", range=UNIT)
    eta_after: float = knob(0.25, help="PS-RBP share of a minibatch from D+ from eta_switch episodes on.", range=UNIT)
    eta_switch: int = knob(
        2500, help="Episode at which the PS-RBP share changes from eta_before to eta_after.", range=NON_NEGATIVE
    )
    failed_npc_credit: str | None = knob(
        None,
        help="An NPC that itself failed in a failure episode: 'keep' its adversarial reward or 'forfeit' it "
        "(r_bar = 0; i* is chosen among the contributors that did not fail), so that touching the player never "
        "pays; 'forfeit_all': a failure episode in which any NPC failed pays no NPC (only natural failures "
        "are rewarded, so no accomplice profits from another NPC's crash; with one NPC it is forfeit and saved so) "
        + _THE_WORLDS.format("keep")
        + "; the Attacker: keep, as in the paper.",
        choices=("keep", "forfeit", "forfeit_all"),
    )


@dataclass
class Learner:
    """MADDPG: the networks, their updates and the exploration noise."""

    lr: float = knob(0.01, help="Learning rate (Adam) of actors and critics.", range=POSITIVE)
    gamma: float = knob(0.95, help="Discount factor.", range=UNIT)
    tau: float = knob(
        0.01, help="Soft update of the target networks: theta' <- tau theta + (1 - tau) theta'.", range=UNIT
    )
    grad_clip: float = knob(
        0.5, help="Gradient norm limit of each NPC's actor and critic per update (0: no clipping).", range=NON_NEGATIVE
    )
    hidden: tuple[int, ...] = knob(
        (),
        help="Hidden layer widths of actors and critics, e.g. 256,256,256 (default: "
        "the world's train_defaults; the paper's: 64,64 particle, 256,256,256 driving).",
        range=AT_LEAST_1,
    )
    batch_size: int = knob(1024, help="Transitions per minibatch S.", range=AT_LEAST_1)
    buffer_size: int = knob(
        1_000_000,
        help="Replay buffer capacity in transitions, per buffer (D+ and D- each under PS-RBP).",
        range=AT_LEAST_1,
    )
    warmup: int = knob(1024, help="Transitions stored before the first update.", range=NON_NEGATIVE)
    noise_sigma: float | list[float] = knob(
        0.2,
        help="Gaussian exploration noise: one sigma for every action dimension, or one per dimension "
        "separated by commas (driving: acceleration,steering, e.g. 0.2,0.05); actions are clipped to [-1, 1] after.",
        range=NON_NEGATIVE,
    )
    actor_zero_init: bool | None = knob(
        None,
        help="Actors' last layer starts at zero: every NPC begins with the zero action (with the driving "
        "world's npc_control=target/residual: the lane-keeping driver), learning only deviations "
        + _THE_WORLDS.format("off")
        + ".",
    )
    actor_anchor: float | None = knob(
        None,
        help="lambda of an actor penalty lambda |Q| a^2 toward the zero action, or with a warm start lambda |Q| "
        "(a - the started policy's a)^2 (0: none); with a base driver under the zero action "
        "(npc_control=residual/target) it anchors the NPCs to driving, so that only deviations the critic values "
        "clearly get learned " + _THE_WORLDS.format(0) + ".",
        range=NON_NEGATIVE,
    )
    actor_delay: int | None = knob(
        None,
        help="Network updates that train the critics only before the actors start learning "
        "(0: both from the first, the paper); with a warm start the critics first learn the started policy's value "
        "(default: the world's; driving: 1000 with a warm start, else 0).",
        range=NON_NEGATIVE,
    )


@dataclass
class Selection:
    """Which policy a run delivers: validation, restarts, confirmation."""

    every: int | None = knob(
        None,
        help="Every this many episodes, play the deterministic policy on select_episodes held-out initial "
        "states (not the test states) and deliver the best as checkpoints/final.pt: natural failure % for "
        "methods with a personal and an adversarial reward, player failure % for the Attacker, r_hat summed over the "
        "played steps for Good Agent; 0: deliver the last policy (Algorithm 1) " + _THE_WORLDS.format(0) + ".",
        range=NON_NEGATIVE,
    )
    episodes: int = knob(200, help="Held-out initial states of each select_every validation.", range=NON_NEGATIVE)
    npc_penalty: float | None = knob(
        None,
        help="With select_every, an adversarial method's validation score is natural failure % minus this "
        "times the % of validation episodes in which some NPC failed (0: natural failure % alone) "
        + _THE_WORLDS.format(0)
        + ".",
        range=NON_NEGATIVE,
    )
    restarts: int | None = knob(
        None,
        help="With select_every: train this run and R-1 independent restarts of it (restarts 1 .. R-1, folders "
        "<run>-r<k>) and deliver the policy that scores best on the validation episodes (shared by all restarts): "
        "which attack a run settles on can differ by its random streams, and a user runs one seed (1: the run "
        "alone, the paper; R runs cost R times as long; default: the world's; driving: 3 for a run that starts "
        "cold, 1 for one warm-started from them, whose warm_restarts already chooses among them).",
        range=AT_LEAST_1,
    )
    confirm_episodes: int | None = knob(
        None,
        help="With select_every: at the end, play every policy the run could deliver (its kept validated "
        "ones, its restarts', with a warm start its sources') on this many further held-out initial states and "
        "deliver the best there (ties: the validation pick), since the best of many 200-episode validations is "
        "mostly the luckiest; 0: the validation pick (failmaker/training/confirm.py; default: the world's; driving "
        "and particle: 1000; paper: 0).",
        range=NON_NEGATIVE,
    )


@dataclass
class WarmStart:
    """Where a run's NPC actors start (None on TrainConfig: from scratch, the paper)."""

    source: str = knob(
        "",
        help="Where this run's NPC actors start: a finished run folder of the same world, options and network "
        "sizes with no more NPCs (e.g. N = 1), NPC j as its NPC j mod n, the other NPCs' features at zero weight; "
        "'{seed}' and '{method}' in the path are this run's (a sweep: one source per cell); 'n1': this "
        "configuration's one-NPC run, the folder <world>-<method>-n1-s<seed> next to the run folder, trained "
        "first when missing (in a sweep: the grid's N=1 cell) and reused when it holds that configuration; with "
        "select_every the started policy is validated at episode 0 too; empty: none, the paper. Ignored with one "
        "NPC " + _THE_WORLDS.format("none") + "; a warm-started run's actor_delay and actor_anchor default to "
        "the world's train_defaults['warm'].",
    )
    restarts: int | None = knob(
        None,
        help="With warm_start 'n1' and select_every: train this many one-NPC runs (the source and its "
        "restarts 1 .. R-1, folders <source>-r<k>) and start from the best of all their candidates on this run's "
        "validation episodes: the attack a lone NPC settles on differs by run, and one that works alone may not "
        "work for several NPCs (1: the source alone; default: the world's; driving: 3 with a warm start, else "
        "1; paper: 1).",
        range=AT_LEAST_1,
    )


GROUPS: dict[str, type] = {
    "budget": Budget,
    "algo": Algorithm,
    "learner": Learner,
    "selection": Selection,
    "warm": WarmStart,
    "hardware": Hardware,
}
# flat name (the flag, --config KEY, a table's train_config) -> (group, field); the identity fields map to themselves
_RENAMED = {
    "select_every": ("selection", "every"),
    "select_episodes": ("selection", "episodes"),
    "select_npc_penalty": ("selection", "npc_penalty"),
    "warm_start": ("warm", "source"),
    "warm_restarts": ("warm", "restarts"),
}


def _options() -> dict[str, tuple[str | None, str]]:
    found: dict[str, tuple[str | None, str]] = {}
    named = {v: k for k, v in _RENAMED.items()}
    for group, cls in GROUPS.items():
        for f in fields(cls):
            found[named.get((group, f.name), f.name)] = (group, f.name)
    return found


@dataclass
class TrainConfig:
    """Every option of a training run, resolved (resolve.py makes one from the user's values)."""

    world: str = knob(
        "particle",
        help="World to train in: particle, driving, or a user's world as module:Class or path/to/world.py:Class.",
    )
    npcs: int = knob(1, help="Number of NPCs N.", range=AT_LEAST_1)
    method: str = knob(
        "failmaker", help=f"Method (a Table 1 row), one of: {', '.join(METHODS)}.", choices=tuple(METHODS)
    )
    seed: int = knob(0, help="Seed of everything random in the run.", range=NON_NEGATIVE)
    restart: int = knob(
        0,
        help="An independent repeat of this configuration and seed: r > 0 draws the run's "
        "random streams from (seed, r) (0: from the seed alone); warm_restarts trains "
        "one-NPC restarts 1, 2, ...",
        range=NON_NEGATIVE,
    )
    player: str | None = knob(
        None, help="Player under test: module:Class or path/to/file.py:Class (default: the world's built-in player)."
    )
    world_config: dict[str, Any] = knob(
        help="Overrides of the world's options (train: --world-opt KEY=VALUE).", flag=False, default_factory=dict
    )
    budget: Budget = field(default_factory=Budget)
    algo: Algorithm = field(default_factory=Algorithm)
    learner: Learner = field(default_factory=Learner)
    selection: Selection = field(default_factory=Selection)
    warm: WarmStart | None = None  # None: no warm start (its knobs cannot be written without one)
    hardware: Hardware = field(default_factory=Hardware)
    # options of a study that ended "not a default" that this (saved) run was trained with (retired.py)
    retired: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for group, cls in GROUPS.items():  # a group given as a dict (from_dict) becomes its dataclass
            value = getattr(self, group)
            if isinstance(value, dict):
                setattr(self, group, _group(cls, value, group))
        self.check()
        if isinstance(self.learner.hidden, (list, tuple)):
            self.learner.hidden = tuple(int(h) for h in self.learner.hidden)

    def check(self) -> None:
        """Every choice and every number against its field's metadata (ConfigError naming the option)."""
        for name, (group, attr) in OPTIONS.items():
            holder = self if group is None else getattr(self, group)
            if holder is None:
                continue
            f = _FIELDS[name]
            value, choices, rng = getattr(holder, attr), f.metadata.get("choices"), f.metadata.get("range")
            if value is None:
                continue
            if choices is not None and value not in choices:
                raise ConfigError(f"unknown {name} {value!r}; choose one of {', '.join(choices)}")
            if rng is not None:
                check_number(type(holder), attr, value, rng, name)
                if field_type(type(holder), attr)[0] is float:  # 1 and 1.0 of a float knob: one value, one hash
                    setattr(
                        holder, attr, [float(v) for v in value] if isinstance(value, (list, tuple)) else float(value)
                    )

    @property
    def spec(self) -> Method:
        return METHODS[self.method]

    def get(self, name: str) -> Any:
        """The value of the option with flat name `name` (None for a warm-start knob without a warm start)."""
        group, attr = OPTIONS[name]
        holder = self if group is None else getattr(self, group)
        return None if holder is None else getattr(holder, attr)

    def flat(self) -> dict[str, Any]:
        """Every option by its flat name (the flags' names): what tables record and comparisons name."""
        d = {name: self.get(name) for name in OPTIONS}
        d["hidden"] = list(self.learner.hidden)
        d["world_config"] = dict(self.world_config)
        if self.warm is None:  # no warm start: what a cold run's knobs resolved to before the groups
            d["warm_start"], d["warm_restarts"] = "", 1
        return d

    def to_dict(self) -> dict[str, Any]:
        """The grouped form config.json holds."""
        d = asdict(self)
        d["learner"]["hidden"] = list(self.learner.hidden)
        if not d["retired"]:
            del d["retired"]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "TrainConfig":
        """A saved config: the grouped form, or the flat one of a run folder written before the groups
        (its study options go to `retired`, retired.py)."""
        if not isinstance(d, dict):
            raise ConfigError(f"bad config: expected a mapping, got {type(d).__name__}")
        if not any(isinstance(d.get(g), dict) for g in GROUPS):
            d = nest(*split_retired(d))
        else:  # a grouped config saved with an option retired since: out of its group, as for the flat form
            d = dict(d)
            for g in GROUPS:
                if isinstance(d.get(g), dict):
                    d[g], gone = split_retired(d[g])
                    if gone:
                        d["retired"] = {**d.get("retired", {}), **gone}
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ConfigError(f"unknown config key(s): {', '.join(unknown)}")
        try:
            return cls(**d)
        except TypeError as exc:
            raise ConfigError(f"bad config: {exc}") from None

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:12]

    @property
    def stream_seed(self) -> int:
        """What the run's random streams are drawn from: the seed, or (seed, restart) for a restart."""
        import numpy as np

        if not self.restart:
            return self.seed
        return int(np.random.SeedSequence([self.seed, self.restart]).generate_state(1, np.uint64)[0] >> 1)


def _group(cls: type, values: dict[str, Any], group: str):
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"unknown {group} option(s): {', '.join(unknown)}")
    return cls(**values)


OPTIONS: dict[str, tuple[str | None, str]] = {
    **{f.name: (None, f.name) for f in fields(TrainConfig) if f.name not in (*GROUPS, "retired", "world_config")},
    **_options(),
}
_FIELDS = {
    name: next(f for f in fields(TrainConfig if group is None else GROUPS[group]) if f.name == attr)
    for name, (group, attr) in OPTIONS.items()
}
IDENTITY = ("world", "npcs", "method", "seed")  # a run's own, not options to override in --config


def option_field(name: str):
    """The dataclass field of the option with flat name `name` (its help, range, choices)."""
    return _FIELDS[name]


def knob_type(name: str) -> tuple[type, str]:
    """An option's value type and shape (knobs.field_type)."""
    group, attr = OPTIONS[name]
    return field_type(TrainConfig if group is None else GROUPS[group], attr)


def nest(flat: dict[str, Any], retired: dict[str, Any] | None = None) -> dict[str, Any]:
    """The grouped form of options given by their flat names (a group's fields stay unset where not
    given; a warm-start knob is kept only with a warm start)."""
    unknown = sorted(set(flat) - set(OPTIONS) - {"world_config"})
    if unknown:
        raise ConfigError(f"unknown training option(s): {', '.join(unknown)}")
    out: dict[str, Any] = {g: {} for g in GROUPS}
    for name, value in flat.items():
        group, attr = OPTIONS.get(name, (None, name))
        (out if group is None else out[group])[attr] = value
    out["warm"] = out["warm"] if out["warm"].get("source") else None
    if retired:
        out["retired"] = dict(retired)
    return out
