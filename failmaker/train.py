"""Algorithm 1 of the paper: FailMaker-AdvRL and its six baselines as configurations."""

from __future__ import annotations

import time
from functools import partial
from pathlib import Path

import numpy as np
import torch

from failmaker.algo.buffers import BaseBuffer, PartitionedBuffer, ReplayBuffer, eta
from failmaker.algo.credit import (allocate_adversarial_reward, identify_contributors, paid_at_failure,
                                   terminal_adversarial_reward)
from failmaker.algo.maddpg import MADDPG, MADDPGConfig
from failmaker.config import TrainConfig
from failmaker.envs import make_world
from failmaker.errors import ConfigError
from failmaker.io import write_json
from failmaker.players import load_player
from failmaker.precision import warn_if_emulated
from failmaker.rollout import Episodes, rollout
from failmaker.run_folder import CURVE_WINDOW, RunFolder, check_same_config
from failmaker.warm_start import keep_candidate, start_warm


def build_agent(cfg: TrainConfig, world, device: str | None = None, precision: str | None = None) -> MADDPG:
    """The run's networks, on cfg's device and precision unless others are given (evaluation)."""
    mcfg = MADDPGConfig(hidden=cfg.hidden, lr=cfg.lr, actor_lr=cfg.actor_lr, gamma=cfg.gamma, tau=cfg.tau, grad_clip=cfg.grad_clip,
                        actor_zero_last=cfg.actor_zero_init, actor_anchor=cfg.actor_anchor,
                        share_actor=cfg.share_actor, twin_critics=cfg.twin_critics, target_noise=cfg.target_noise)
    return MADDPG(world.n, world.npc_obs_dim, world.state_dim, world.action_dim, mcfg, seed=cfg.stream_seed,
                  device=device or cfg.device, precision=precision or cfg.precision)


def _as_npc_action(world, a0: np.ndarray) -> np.ndarray:
    """The player's action zero-padded to the NPCs' action size: the critic sees every agent's
    action in one (N + 1, action_dim) block (World contract: player_action_dim <= action_dim)."""
    pad = world.action_dim - a0.shape[-1]
    return a0 if pad == 0 else np.concatenate([a0, np.zeros(a0.shape[:-1] + (pad,))], axis=-1)


def transitions(world, player, ep: Episodes, reward: np.ndarray,
                bootstrap_at_failure: bool = False) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Flatten the played steps of `ep` into buffer rows; also returns each row's episode index."""
    b, t = np.nonzero(ep.active)
    x = world.joint_state(ep.obs0[b, t], ep.obs[b, t])
    x_next = world.joint_state(ep.obs0[b, t + 1], ep.obs[b, t + 1])
    a = np.concatenate([_as_npc_action(world, ep.act0[b, t])[:, None], ep.act[b, t]], axis=1)
    rows = {
        "x": x, "a": a, "r": reward[b, t], "x_next": x_next, "obs": ep.obs[b, t],
        "obs_next": ep.obs[b, t + 1], "a0_next": _as_npc_action(world, player.act_batch(ep.obs0[b, t + 1])),
        # the player's failure is a real end only when it ends the episode, and "bootstrap" treats
        # it as a time limit for the NPCs' value
        "done": (ep.terminated[b, t] & world.end_on_player_failure & (not bootstrap_at_failure)).astype(np.float32),
    }
    return rows, b


class Trainer(RunFolder):
    """Trains the NPCs of one run. `train()` runs M episodes and writes the run folder (RunFolder:
    config, checkpoints, resume)."""

    def __init__(self, cfg: TrainConfig, out: Path | None, progress: bool = True, workers: int = 1):
        self.cfg = cfg
        self.out = Path(out) if out is not None else None
        self.progress = progress
        self.workers = workers  # processes for this run's restarts and warm-start sources (results do not change)
        self.world = make_world(cfg.world, cfg.npcs, cfg.world_config)
        self.player = load_player(cfg.player, cfg.world)
        ss = np.random.SeedSequence(cfg.stream_seed)
        env_ss, noise_ss, sample_ss = ss.spawn(3)
        self.rng_env = np.random.default_rng(env_ss)
        self.rng_noise = np.random.default_rng(noise_ss)
        self.rng_sample = np.random.default_rng(sample_ss)
        torch.manual_seed(cfg.stream_seed)
        self.agent = build_agent(cfg, self.world)
        warn_if_emulated(cfg.device, cfg.precision)
        sig = np.atleast_1d(np.asarray(cfg.noise_sigma, dtype=float))
        if sig.size not in (1, self.world.action_dim):
            raise ConfigError(f"noise_sigma has {sig.size} values; the {cfg.world} world's actions have "
                              f"{self.world.action_dim} dimensions")
        self.noise_scale = sig if sig.size > 1 else float(sig[0])
        hold = np.atleast_1d(np.asarray(cfg.noise_hold_sigma, dtype=float))
        if hold.size not in (1, self.world.action_dim):
            raise ConfigError(f"noise_hold_sigma has {hold.size} values; the {cfg.world} world's actions have "
                              f"{self.world.action_dim} dimensions")
        self.hold_scale = hold if hold.any() else None
        T = self.world.cfg.horizon
        cap = min(cfg.buffer_size, cfg.episodes * T)  # no point allocating more than M T rows
        dims = (self.world.state_dim, self.world.n, self.world.npc_obs_dim, self.world.action_dim)
        # the one place that knows which buffer the method uses; the rest calls BaseBuffer
        self.buffer: BaseBuffer = (
            PartitionedBuffer(cap, *dims, share_plus=partial(eta, before=cfg.eta_before, after=cfg.eta_after,
                                                             switch=cfg.eta_switch),
                              toward_failures=cfg.psrbp_mode == "toward_failures")
            if cfg.spec.psrbp else ReplayBuffer(cap, *dims))
        self.episode = 0
        self.updates = 0
        self._update_credit = 0.0
        self.curve: list[dict] = []
        self.history: list[tuple[dict, np.ndarray, np.ndarray]] = []  # per round: init, NPC actions, classes
        self._resumed = False
        self._wall_before = 0.0
        # checkpoint selection: held-out initial states from their own stream (training draws unchanged)
        self.selected: dict | None = None  # {"episode", "score", "maddpg"} of the best policy so far
        self.validations: list[list[float]] = []  # [episode, score] of every validation, for the summary
        self.reverts: list[int] = []  # episodes at which revert_below sent the learner back to the best policy
        self.candidates: list[dict] = []  # the best validated actors, for runs warm-started from this one
        self.validated: dict | None = None  # with confirm_episodes: what validation alone delivered (confirm.py)
        self.warm_choice: list[list] = []  # ["<source folder>@<episode>", score here] of each warm-start candidate
        self._val_init = (self.world.sample_initial_states(np.random.default_rng([cfg.seed, 7919]), cfg.select_episodes)
                          if cfg.select_every else None)

    # ------------------------------------------------------------ one round
    def exploration_noise(self, n_episodes: int, T: int) -> np.ndarray:
        """(n_episodes, T, N, action_dim) Gaussian noise, sigma per dimension; with noise_correlation
        rho > 0 an AR(1) process along time with the same stationary sigma; plus, with noise_hold_sigma,
        one offset per episode and NPC held over every step (noise_hold_segments > 1: redrawn at the start
        of each of that many equal segments)."""
        world, rho = self.world, self.cfg.noise_correlation
        noise = self.rng_noise.normal(0.0, 1.0, size=(n_episodes, T, world.n, world.action_dim))
        if rho > 0:  # sustained deviations get explored, not only 0.5 s jitters
            for t in range(1, T):
                noise[:, t] = rho * noise[:, t - 1] + np.sqrt(1.0 - rho * rho) * noise[:, t]
        noise = noise * self.noise_scale
        if self.hold_scale is not None:  # drawn only when set: the paper's noise stream stays as it was
            S = min(self.cfg.noise_hold_segments, T)
            held = self.rng_noise.normal(0.0, 1.0, size=(n_episodes, S, world.n, world.action_dim)) * self.hold_scale
            noise += held[:, (np.arange(T) * S) // T]  # segment s covers steps [s T / S, (s + 1) T / S)
        return noise

    def run_round(self, n_episodes: int) -> Episodes:
        """Lines 2-21 of Algorithm 1 for n_episodes episodes simulated at once."""
        cfg, world = self.cfg, self.world
        T = world.cfg.horizon
        init = world.sample_initial_states(self.rng_env, n_episodes)
        noise = self.exploration_noise(n_episodes, T)
        ep = rollout(world, self.player, init, lambda obs, t: self.agent.act(obs) + noise[:, t])
        classes = self.contributors(ep, noise)
        self.store(ep, classes)
        self._log(ep, classes)
        self.history.append((init, ep.act, classes))  # enough to rebuild the buffers on resume
        self.episode += n_episodes
        self._update_credit += n_episodes * cfg.updates_per_episode
        while self._update_credit >= 1.0:
            self._update_credit -= 1.0
            if len(self.buffer) >= max(cfg.warmup, 1):
                self.agent.update(self.sample(), actors=self.updates >= cfg.actor_delay)
                self.updates += 1
        return ep

    def contributors(self, ep: Episodes, noise: np.ndarray) -> np.ndarray:
        """Classes (B, N) of every episode: CI for failed ones, zeros where the player survived."""
        cfg, world = self.cfg, self.world
        failed = np.nonzero(ep.player_failed)[0]
        classes = np.zeros((ep.player_fail_step.shape[0], world.n), dtype=np.int64)
        if failed.size and cfg.spec.ci:
            classes[failed] = identify_contributors(
                world, self.player, ep.select(failed), cfg.K, cfg.ci_mode, actor=self.agent.act,
                noise=noise[failed])
        elif failed.size:  # without CI every NPC counts as a class-1 contributor
            classes[failed] = ep.present[failed, 1:].astype(np.int64)
        return classes

    def adversarial_reward(self, ep: Episodes, classes: np.ndarray) -> np.ndarray:
        """r_bar (B, T, N) of the failed episodes: eq. 3 (AdvRA; advra_timing=at_failure: its totals at the
        last step) or 1 at the failure step."""
        cfg, spec = self.cfg, self.cfg.spec
        failed = np.nonzero(ep.player_failed)[0]
        r_bar = np.zeros(ep.r_hat.shape)
        if failed.size and spec.adversarial:
            f_ep = ep.select(failed)
            credited = classes[failed]
            if cfg.failed_npc_credit == "forfeit":  # an NPC that failed earns no r_bar (documented departure)
                credited = np.where(f_ep.npc_failed, 0, credited)
            elif cfg.failed_npc_credit == "forfeit_all":  # a failure with any NPC failure pays no NPC
                credited = np.where(f_ep.npc_failed.any(axis=1, keepdims=True), 0, credited)
            if spec.advra:
                r = allocate_adversarial_reward(credited, f_ep.dist, f_ep.active, cfg.beta, cfg.w_base)
                r_bar[failed] = r if cfg.advra_timing == "spread" else paid_at_failure(r, f_ep.active)
            else:
                r_bar[failed] = terminal_adversarial_reward(credited, f_ep.active)
        return r_bar

    def store(self, ep: Episodes, classes: np.ndarray) -> None:
        """Reward r = r_hat + alpha r_bar (eq. 1), then D_tmp -> the buffer (PS-RBP: rows of the
        episodes the player failed to D-, the others to D+)."""
        cfg, spec = self.cfg, self.cfg.spec
        r_bar = self.adversarial_reward(ep, classes)
        reward = (ep.r_hat if spec.personal else 0.0) + cfg.alpha * r_bar  # eq. 1
        rows, owner = transitions(self.world, self.player, ep, reward, cfg.player_failure_end == "bootstrap")
        self.buffer.add(rows, failed=ep.player_failed[owner])

    def sample(self) -> dict[str, np.ndarray]:
        """One minibatch of S per NPC (Algorithm 1 samples inside the loop over NPCs); PS-RBP's
        eta(e) follows the episodes trained so far."""
        S, N = self.cfg.batch_size, self.world.n
        return self.buffer.sample(self.rng_sample, S, batches=N, episode=self.episode)

    def _log(self, ep: Episodes, classes: np.ndarray) -> None:
        npc_failed = ep.npc_failed
        for b in range(ep.player_fail_step.shape[0]):
            self.curve.append({
                "episode": self.episode + b + 1,
                "player_failed": int(ep.player_failed[b]),
                **{f"npc{i + 1}_failed": int(npc_failed[b, i]) for i in range(self.world.n)},
                "contributor_classes": " ".join(str(int(k)) for k in classes[b]),
            })

    def recent_rates(self) -> tuple[float, float]:
        last = self.curve[-CURVE_WINDOW:]
        if not last:
            return 0.0, 0.0
        p = np.mean([r["player_failed"] for r in last])
        n = np.mean([max(r[f"npc{i + 1}_failed"] for i in range(self.world.n)) for r in last])
        return 100 * float(p), 100 * float(n)

    # ------------------------------------------------------------- full run
    def train(self) -> dict:
        cfg = self.cfg
        pool = None
        if cfg.restarts > 1:  # the unfinished restarts first (or beside this run, with workers)
            from failmaker.restarts import train_restarts

            pool = train_restarts(cfg, self.out, self.progress, self.workers)
        try:
            return self._train(pool)
        finally:
            if pool is not None:
                pool.shutdown(wait=False, cancel_futures=True)  # (after an error; a running restart finishes)

    def _train(self, pool) -> dict:
        from tqdm import tqdm

        cfg = self.cfg
        warm = None
        if cfg.warm_start and self.episode == 0:  # checked before the run folder is written
            from failmaker.config import WARM_N1
            from failmaker.warm_start import check_world, source_candidates, source_config, source_path

            check_world(cfg, self.world)
            warm = []
            for r in range(cfg.warm_restarts):  # (TrainConfig keeps it 1 unless warm_start is "n1")
                path = source_path(cfg, self.out, r)
                if cfg.warm_start == WARM_N1:
                    if self.progress:
                        tqdm.write(f"warm start: first the one-NPC run {path}")
                    try:
                        finish_run(source_config(cfg, r), path, self.progress, self.workers)
                    except ConfigError as exc:
                        raise ConfigError(f"warm_start 'n1' (the one-NPC run {path}): {exc}; or pass --warm-start '' "
                                          "to start cold") from None
                warm += source_candidates(cfg, self.world, path)
        if self.out is not None and self.episode == 0 and not self._resumed:
            self._prepare_out()
        start = time.perf_counter() - self._wall_before
        bar = tqdm(total=cfg.episodes, initial=self.episode, disable=not self.progress, unit="ep",
                   dynamic_ncols=True, desc=f"{cfg.method} n{cfg.npcs} s{cfg.seed}")
        next_ckpt = (self.episode // cfg.checkpoint_every + 1) * cfg.checkpoint_every
        if warm is not None:  # (a resumed run that had a checkpoint holds its actors already)
            start_warm(self, warm)
            if cfg.select_every:
                self.validate()  # the started policy competes for delivery too
        while self.episode < cfg.episodes:
            n = min(cfg.parallel_episodes, cfg.episodes - self.episode)
            self.run_round(n)
            p, q = self.recent_rates()
            bar.update(n)
            bar.set_postfix_str(f"player fail {p:5.1f}% | NPC fail {q:5.1f}% (last {CURVE_WINDOW})")
            if cfg.select_every and self.episode % cfg.select_every < n:
                self.validate()
            if self.out is not None and self.episode >= next_ckpt:
                self.save("latest.pt", time.perf_counter() - start)
                next_ckpt += cfg.checkpoint_every
        bar.close()
        wall = time.perf_counter() - start
        p, q = self.recent_rates()
        summary = {"episodes": self.episode, "updates": self.updates, "wall_time_s": round(wall, 2),
                   "final_player_fail_rate_100": p, "final_npc_fail_rate_100": q}
        if self.selected is not None:
            summary["selected_episode"] = self.selected["episode"]
            summary["selected_score"] = self.selected["score"]
            summary["validation_scores"] = self.validations
            if self.cfg.revert_below:
                summary["reverts"] = self.reverts
        if self.warm_choice:
            summary["warm_candidates"] = self.warm_choice  # ["<source>@<episode>", score here], delivered first
            summary["warm_started_from"] = max(self.warm_choice, key=lambda c: c[1])[0]  # ties: the earlier listed
        if self.out is not None:
            self.save("latest.pt", wall)
        if cfg.restarts > 1:
            from failmaker.restarts import finish_restarts

            finish_restarts(pool, self.progress)
        summary.update(self.deliver())
        if self.out is not None:
            self.save("final.pt", wall)
            write_json(self.out / "train_summary.json", summary)
        return summary

    def deliver(self) -> dict:
        """The delivered policy of a trained run: the best validated one (above), with restarts the
        best of theirs, with confirm_episodes the best of all of them on the confirmation episodes;
        returns the summary's entries."""
        own, entries = self.selected, {}
        if own is not None:  # the best validated policy (latest.pt keeps the last, to resume)
            self.agent.load_state_dict(own["maddpg"])
        if self.cfg.restarts > 1:
            entries.update(self.deliver_best_restart())
        if self.cfg.confirm_episodes and self.selected is not None:
            from failmaker.confirm import deliver_confirmed

            entries.update(deliver_confirmed(self, own or self.selected))
        return entries

    def deliver_best_restart(self) -> dict:
        """With restarts: score each restart's delivered policy on this run's validation episodes and
        deliver the best (ties: the lower restart, this run first); returns the summary's entries."""
        import copy

        from failmaker.restarts import restart_path, restart_policies

        if self.selected is None:  # a run shorter than select_every: its last policy, validated now
            self.selected = {"episode": self.episode, "score": round(self.validation_score(), 4),
                             "maddpg": copy.deepcopy(self.agent.state_dict())}
        best = {**self.selected, "restart": 0}
        scores = [[self.out.name, self.selected["score"]]]
        for k, maddpg, sel in restart_policies(self.cfg, self.out):
            self.agent.load_state_dict(maddpg)
            score = round(self.validation_score(), 4)
            scores.append([restart_path(self.out, k).name, score])
            if score > best["score"]:
                best = {"episode": int(sel.get("episode", -1)), "score": score, "maddpg": copy.deepcopy(maddpg),
                        "restart": k}
        self.agent.load_state_dict(best["maddpg"])
        self.selected = best
        return {"restarts": scores, "selected_restart": best["restart"], "selected_episode": best["episode"],
                "selected_score": best["score"]}

    def validate(self) -> float:
        """Score the deterministic policy on the held-out initial states; keep it if best so far."""
        import copy

        score = self.validation_score()
        self.validations.append([self.episode, round(score, 4)])
        keep_candidate(self.candidates, self.episode, round(score, 4), self.agent.actors.state_dict())
        if self.selected is None or score >= self.selected["score"]:  # ties: the later, more trained policy
            self.selected = {"episode": self.episode, "score": round(score, 4),
                             "maddpg": copy.deepcopy(self.agent.state_dict())}
        elif self.cfg.revert_below and score < self.selected["score"] - self.cfg.revert_below:
            self.agent.load_state_dict(copy.deepcopy(self.selected["maddpg"]))  # the collapse is undone
            self.reverts.append(self.episode)
        return score

    def validation_score(self) -> float:
        """The deterministic policy's score on the held-out initial states (higher is better)."""
        return self.score_episodes(rollout(self.world, self.player, self._val_init, lambda obs, t: self.agent.act(obs)))

    def score_episodes(self, ep) -> float:
        """validation_score of played episodes."""
        if self.cfg.spec.adversarial:
            # natural failure %, less a price on validation episodes in which an NPC failed
            npc_failed = ep.npc_failed.any(axis=1).mean()
            return float(100.0 * (ep.natural_failed.mean() - self.cfg.select_npc_penalty * npc_failed))
        return float((ep.r_hat * ep.active[:, :, None]).sum(axis=1).mean())  # Good Agent: r_hat summed


def run_state(cfg: TrainConfig, out: Path) -> str:
    """What `out` holds for cfg: "new" (no run), "unfinished", "finished", or "adopt" (a finished run
    of cfg but for restarts 1, which becomes its restart 0). A run of another config: ConfigError."""
    out = Path(out)
    if (out / "config.json").exists():
        from failmaker.restarts import adoptable

        if adoptable(out, cfg):
            return "adopt"
        check_same_config(out, cfg)
        return "finished" if (out / "checkpoints" / "final.pt").exists() else "unfinished"
    return "finished" if (out / "checkpoints" / "final.pt").exists() else "new"  # (a final.pt is never overwritten)


def finish_run(cfg: TrainConfig, out: Path, progress: bool = True, workers: int = 1, state: str | None = None) -> None:
    """Make `out` a finished run of cfg: train it, go on from its last checkpoint if it was killed,
    keep it if it is finished, or adopt a finished run of cfg with restarts 1 as its restart 0
    (a run of another config there: ConfigError, nothing overwritten). `state`: run_state's answer,
    where the caller has it."""
    out = Path(out)
    state = state or run_state(cfg, out)
    if state == "adopt":
        from failmaker.restarts import adopt_one_run

        adopt_one_run(cfg, out, progress, workers)
    elif state != "finished":
        trainer = Trainer.resume(out, progress, workers) if state == "unfinished" else Trainer(cfg, out, progress, workers)
        trainer.train()


def train(cfg: TrainConfig, out: Path | None = None, progress: bool = True) -> Trainer:
    trainer = Trainer(cfg, out, progress)
    trainer.train()
    return trainer
