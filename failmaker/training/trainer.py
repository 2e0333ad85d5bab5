"""Algorithm 1 of the paper for one run: FailMaker-AdvRL and its six baselines as configurations.
A Trainer plays and learns from episodes and validates its policy; what it delivers, its restarts
and its warm start are chosen by training/pipeline.py."""

from __future__ import annotations

import copy
from functools import partial
from pathlib import Path

import numpy as np
import torch

from failmaker.algo.buffers import BaseBuffer, PartitionedBuffer, ReplayBuffer, eta
from failmaker.algo.credit import allocate_adversarial_reward, terminal_adversarial_reward
from failmaker.config.hardware import warn_if_emulated
from failmaker.config.options import TrainConfig
from failmaker.envs import make_world
from failmaker.envs.rollout import Episodes, rollout
from failmaker.errors import ConfigError
from failmaker.players import load_player
from failmaker.training.agent import build_agent
from failmaker.training.batch import play_round, train_batch
from failmaker.training.profile import Profile
from failmaker.training.run_folder import CURVE_WINDOW, RunFolder
from failmaker.training.warm_start import keep_candidate


def _as_npc_action(world, a0: np.ndarray) -> np.ndarray:
    """The player's action zero-padded to the NPCs' action size: the critic sees every agent's
    action in one (N + 1, action_dim) block (World contract: player_action_dim <= action_dim)."""
    pad = world.action_dim - a0.shape[-1]
    return a0 if pad == 0 else np.concatenate([a0, np.zeros(a0.shape[:-1] + (pad,))], axis=-1)


def transitions(world, player, ep: Episodes, reward: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Flatten the played steps of `ep` into buffer rows; also returns each row's episode index."""
    b, t = np.nonzero(ep.active)
    x = world.joint_state(ep.obs0[b, t], ep.obs[b, t])
    x_next = world.joint_state(ep.obs0[b, t + 1], ep.obs[b, t + 1])
    a = np.concatenate([_as_npc_action(world, ep.act0[b, t])[:, None], ep.act[b, t]], axis=1)
    rows = {
        "x": x,
        "a": a,
        "r": reward[b, t],
        "x_next": x_next,
        "obs": ep.obs[b, t],
        "obs_next": ep.obs[b, t + 1],
        "a0_next": _as_npc_action(world, player.act_batch(ep.obs0[b, t + 1])),
        # the player's failure is a real end only when it ends the episode (Algorithm 1: terminal)
        "done": (ep.terminated[b, t] & world.end_on_player_failure).astype(np.float32),
    }
    return rows, b


class Trainer(RunFolder):
    """Trains the NPCs of one run: `train()` plays and learns from M episodes, validating every
    select_every, and keeps the run folder (RunFolder: config, checkpoints, resume). It delivers
    nothing and starts no other run: training/pipeline.py does."""

    def __init__(self, cfg: TrainConfig, out: Path | None, progress: bool = True):
        self.cfg = cfg
        self.out = Path(out) if out is not None else None
        self.progress = progress
        self.profile = Profile()  # enabled by `train --profile`
        self.world = make_world(cfg.world, cfg.npcs, cfg.world_config)
        self.player = load_player(cfg.player, cfg.world)
        ss = np.random.SeedSequence(cfg.stream_seed)
        env_ss, noise_ss, sample_ss = ss.spawn(3)
        self.rng_env = np.random.default_rng(env_ss)
        self.rng_noise = np.random.default_rng(noise_ss)
        self.rng_sample = np.random.default_rng(sample_ss)
        torch.manual_seed(cfg.stream_seed)
        self.agent = build_agent(cfg, self.world)
        warn_if_emulated(cfg.hardware.device, cfg.hardware.precision)
        sig = np.atleast_1d(np.asarray(cfg.learner.noise_sigma, dtype=float))
        if sig.size not in (1, self.world.action_dim):
            raise ConfigError(
                f"noise_sigma has {sig.size} values; the {cfg.world} world's actions have "
                f"{self.world.action_dim} dimensions"
            )
        self.noise_scale = sig if sig.size > 1 else float(sig[0])
        T = self.world.cfg.horizon
        cap = min(cfg.learner.buffer_size, cfg.budget.episodes * T)  # no point allocating more than M T rows
        dims = (self.world.state_dim, self.world.n, self.world.npc_obs_dim, self.world.action_dim)
        # the one place that knows which buffer the method uses; the rest calls BaseBuffer
        a = cfg.algo
        self.buffer: BaseBuffer = (
            PartitionedBuffer(
                cap, *dims, share_plus=partial(eta, before=a.eta_before, after=a.eta_after, switch=a.eta_switch)
            )
            if cfg.spec.psrbp
            else ReplayBuffer(cap, *dims)
        )
        self.episode = 0
        self.updates = 0
        self._update_credit = 0.0
        self.curve: list[dict] = []
        self.history: list[tuple[dict, np.ndarray, np.ndarray]] = []  # per round: init, NPC actions, classes
        self._resumed = False
        self._wall_before = 0.0
        self.wall = 0.0  # seconds trained, over every session of the run
        # checkpoint selection: held-out initial states from their own stream (training draws unchanged)
        self.selected: dict | None = None  # {"episode", "score", "maddpg"} of the best policy so far
        self.validations: list[list[float]] = []  # [episode, score] of every validation, for the summary
        self.candidates: list[dict] = []  # the best validated actors, for runs warm-started from this one
        self.validated: dict | None = None  # with confirm_episodes: what validation alone delivered (confirm.py)
        self.warm_choice: list[list] = []  # ["<source folder>@<episode>", score here] of each warm-start candidate
        self._val_init = (
            self.world.sample_initial_states(np.random.default_rng([cfg.seed, 7919]), cfg.selection.episodes)
            if cfg.selection.every
            else None
        )

    # ------------------------------------------------------------ one round
    def exploration_noise(self, n_episodes: int, T: int) -> np.ndarray:
        """(n_episodes, T, N, action_dim) Gaussian noise, sigma per dimension."""
        world = self.world
        noise = self.rng_noise.normal(0.0, 1.0, size=(n_episodes, T, world.n, world.action_dim))
        return noise * self.noise_scale

    def run_round(self, n_episodes: int) -> Episodes:
        """Lines 2-21 of Algorithm 1 for n_episodes episodes simulated at once (a batch of one run)."""
        return play_round([self], n_episodes)[0]

    def adversarial_reward(self, ep: Episodes, classes: np.ndarray) -> np.ndarray:
        """r_bar (B, T, N) of the failed episodes: eq. 3 (AdvRA) or 1 at the failure step."""
        cfg, spec = self.cfg, self.cfg.spec
        failed = np.nonzero(ep.player_failed)[0]
        r_bar = np.zeros(ep.r_hat.shape)
        if failed.size and spec.adversarial:
            f_ep = ep.select(failed)
            credited = classes[failed]
            if cfg.algo.failed_npc_credit == "forfeit":  # an NPC that failed earns no r_bar (documented departure)
                credited = np.where(f_ep.npc_failed, 0, credited)
            elif cfg.algo.failed_npc_credit == "forfeit_all":  # a failure with any NPC failure pays no NPC
                credited = np.where(f_ep.npc_failed.any(axis=1, keepdims=True), 0, credited)
            if spec.advra:
                r_bar[failed] = allocate_adversarial_reward(
                    credited, f_ep.dist, f_ep.active, cfg.algo.beta, cfg.algo.w_base
                )
            else:
                r_bar[failed] = terminal_adversarial_reward(credited, f_ep.active)
        return r_bar

    def store(self, ep: Episodes, classes: np.ndarray) -> None:
        """Reward r = r_hat + alpha r_bar (eq. 1), then D_tmp -> the buffer (PS-RBP: rows of the
        episodes the player failed to D-, the others to D+)."""
        cfg, spec = self.cfg, self.cfg.spec
        r_bar = self.adversarial_reward(ep, classes)
        reward = (ep.r_hat if spec.personal else 0.0) + cfg.algo.alpha * r_bar  # eq. 1
        rows, owner = transitions(self.world, self.player, ep, reward)
        self.buffer.add(rows, failed=ep.player_failed[owner])

    def sample(self) -> dict[str, np.ndarray]:
        """One minibatch of S per NPC (Algorithm 1 samples inside the loop over NPCs); PS-RBP's
        eta(e) follows the episodes trained so far."""
        S, N = self.cfg.learner.batch_size, self.world.n
        return self.buffer.sample(self.rng_sample, S, batches=N, episode=self.episode)

    def _log(self, ep: Episodes, classes: np.ndarray) -> None:
        npc_failed = ep.npc_failed
        for b in range(ep.player_fail_step.shape[0]):
            self.curve.append(
                {
                    "episode": self.episode + b + 1,
                    "player_failed": int(ep.player_failed[b]),
                    **{f"npc{i + 1}_failed": int(npc_failed[b, i]) for i in range(self.world.n)},
                    "contributor_classes": " ".join(str(int(k)) for k in classes[b]),
                }
            )

    def recent_rates(self) -> tuple[float, float]:
        last = self.curve[-CURVE_WINDOW:]
        if not last:
            return 0.0, 0.0
        p = np.mean([r["player_failed"] for r in last])
        n = np.mean([max(r[f"npc{i + 1}_failed"] for i in range(self.world.n)) for r in last])
        return 100 * float(p), 100 * float(n)

    # ------------------------------------------------------------- full run
    def train(self, warm: list | None = None) -> dict:
        """Train the run's M episodes (going on from where a resumed run stopped); `warm`: the
        warm-start candidates to start from (warm_start.start_warm). Returns the summary's entries
        of the training itself; checkpoints/latest.pt holds it all. (A batch of one run: batch.py.)"""
        return train_batch([self], [warm])[0]

    def summary(self) -> dict:
        """The summary's entries of the training itself."""
        p, q = self.recent_rates()
        summary = {
            "episodes": self.episode,
            "updates": self.updates,
            "wall_time_s": round(self.wall, 2),
            "final_player_fail_rate_100": p,
            "final_npc_fail_rate_100": q,
        }
        if self.selected is not None:
            summary["selected_episode"] = self.selected["episode"]
            summary["selected_score"] = self.selected["score"]
            summary["validation_scores"] = self.validations
        if self.warm_choice:
            summary["warm_candidates"] = self.warm_choice  # ["<source>@<episode>", score here], delivered first
            summary["warm_started_from"] = max(self.warm_choice, key=lambda c: c[1])[0]  # ties: the earlier listed
        return summary

    def validate(self, score: float | None = None) -> float:
        """Score the deterministic policy on the held-out initial states (or take `score`, its score
        played in a batch); keep it if best so far."""
        if score is None:
            with self.profile("validation"):
                score = self.validation_score()
        self.validations.append([self.episode, round(score, 4)])
        keep_candidate(self.candidates, self.episode, round(score, 4), self.agent.actors.state_dict())
        if self.selected is None or score >= self.selected["score"]:  # ties: the later, more trained policy
            self.selected = {
                "episode": self.episode,
                "score": round(score, 4),
                "maddpg": copy.deepcopy(self.agent.state_dict()),
            }
        return score

    def validation_score(self) -> float:
        """The deterministic policy's score on the held-out initial states (higher is better)."""
        return self.score_episodes(rollout(self.world, self.player, self._val_init, lambda obs, t: self.agent.act(obs)))

    def score_episodes(self, ep) -> float:
        """validation_score of played episodes."""
        if self.cfg.spec.attacks_only:  # the Attacker's own aim: the player's failure, natural or not
            return float(100.0 * ep.player_failed.mean())
        if self.cfg.spec.adversarial:
            # natural failure %, less a price on validation episodes in which an NPC failed
            npc_failed = ep.npc_failed.any(axis=1).mean()
            return float(100.0 * (ep.natural_failed.mean() - self.cfg.selection.npc_penalty * npc_failed))
        return float((ep.r_hat * ep.active[:, :, None]).sum(axis=1).mean())  # Good Agent: r_hat summed
