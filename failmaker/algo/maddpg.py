"""MADDPG (Lowe et al. 2017) for N NPCs whose centralized critics also see the player.

The N actors and N critics are each one stacked module: weights shaped (N, in, out)
and one `baddbmm` per layer instead of a Python loop over agents. The networks live on
`device`; with precision "bf16" every forward pass runs under torch.autocast (bf16 matmuls,
float32 weights, optimizer state, losses and TD targets).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from failmaker.config.hardware import autocast


class StackedMLP(nn.Module):
    """N independent MLPs evaluated at once: input (N, B, in) -> (N, B, out)."""

    def __init__(
        self,
        n: int,
        in_dim: int,
        hidden: tuple[int, ...],
        out_dim: int,
        out_act: str | None = None,
        generator: torch.Generator | None = None,
        dtype: torch.dtype = torch.float32,
    ):
        super().__init__()
        dims = (in_dim, *hidden, out_dim)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for d_in, d_out in zip(dims[:-1], dims[1:]):
            bound = 1.0 / math.sqrt(d_in)  # nn.Linear's default init, per agent
            w = (torch.rand(n, d_in, d_out, generator=generator, dtype=dtype) * 2 - 1) * bound
            b = (torch.rand(n, 1, d_out, generator=generator, dtype=dtype) * 2 - 1) * bound
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))
        self.out_act = out_act

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """Output before the final activation."""
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = torch.baddbmm(b, x, w)
            if k < last:
                x = torch.relu_(x)
        # heads back in the weights' dtype: under bf16 autocast, tanh, losses and targets stay float32
        return x.to(self.weights[0].dtype)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.logits(x)
        return torch.tanh(x) if self.out_act == "tanh" else x


def clip_grad_norm_per_agent(params: list[nn.Parameter], max_norm: float) -> None:
    """Clip each agent's gradient norm separately (dim 0 of every stacked parameter)."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads or max_norm <= 0:
        return
    sq = sum(g.reshape(g.shape[0], -1).pow(2).sum(dim=1) for g in grads)
    scale = (max_norm / (sq.sqrt() + 1e-6)).clamp(max=1.0)
    for g in grads:
        g.mul_(scale.view(-1, *([1] * (g.dim() - 1))))


@dataclass
class MADDPGConfig:
    hidden: tuple[int, ...] = (64, 64)  # paper: two layers of 64 ReLU units
    lr: float = 0.01
    gamma: float = 0.95
    tau: float = 0.01
    grad_clip: float = 0.5
    action_reg: float = 1e-3  # openai/maddpg's penalty on the actor's pre-activation output
    actor_zero_last: bool = False  # actors start at the zero action (an anchor for residual control)
    actor_anchor: float = 0.0  # lambda of the penalty lambda |Q| a^2 that pulls actions toward zero
    # the network shapes of runs trained with two retired study options (config/retired.py): only
    # evaluating such a saved run builds them; training does not
    share_actor: bool = False  # one actor for every NPC (egocentric observations); critics stay per NPC
    twin_critics: bool = False  # TD3's clipped double Q: two critics per NPC, the target takes their minimum


class MADDPG:
    """N deterministic actors mu_i(o_i) and critics Q_i(x, a_0, a_1..a_N); with share_actor (a
    retired option's saved runs, evaluation only) one mu(o_i) for all."""

    def __init__(
        self,
        n: int,
        obs_dim: int,
        x_dim: int,
        act_dim: int,
        cfg: MADDPGConfig,
        seed: int = 0,
        dtype: torch.dtype = torch.float32,
        device: str = "cpu",
        precision: str = "fp32",
    ):
        self.n, self.obs_dim, self.x_dim, self.act_dim, self.cfg = n, obs_dim, x_dim, act_dim, cfg
        self.dtype, self.device, self.precision = dtype, torch.device(device), precision
        gen = torch.Generator().manual_seed(seed)  # weights drawn on the CPU: the same on every device
        self.actors = StackedMLP(1 if cfg.share_actor else n, obs_dim, cfg.hidden, act_dim, "tanh", gen, dtype)
        if cfg.actor_zero_last:
            with torch.no_grad():
                self.actors.weights[-1].zero_()
                self.actors.biases[-1].zero_()
        self.actors = self.actors.to(self.device)
        self.n_q = 2 if cfg.twin_critics else 1  # critics stacked as [Q1 of every NPC, Q2 of every NPC]
        self.critics = StackedMLP(n * self.n_q, x_dim + act_dim * (n + 1), cfg.hidden, 1, None, gen, dtype).to(
            self.device
        )
        self.target_actors = copy.deepcopy(self.actors)
        self.target_critics = copy.deepcopy(self.critics)
        for p in list(self.target_actors.parameters()) + list(self.target_critics.parameters()):
            p.requires_grad_(False)
        # fused Adam: one kernel over all parameters (torch's CPU default is a per-tensor loop)
        fused = dtype in (torch.float32, torch.float64)
        self.actor_opt = torch.optim.Adam(self.actors.parameters(), lr=cfg.lr, fused=fused)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=cfg.lr, fused=fused)
        # own_slot[i, 0, j, 0] = 1 where j is NPC i's slot in the joint action (player = slot 0)
        own = torch.zeros(n, 1, n + 1, 1, dtype=dtype)
        own[torch.arange(n), 0, torch.arange(n) + 1, 0] = 1.0
        self.own_slot = own.to(self.device)
        self.anchor_actors: StackedMLP | None = None  # a warm start's actors: what actor_anchor pulls toward

    def _autocast(self):
        return autocast(self.device.type, self.precision)

    def _policy(self, net: StackedMLP, o: torch.Tensor, logits: bool = False) -> torch.Tensor:
        """Actor outputs of observations o (N, M, D) -> (N, M, act_dim); a shared actor sees all N*M."""
        n, M = o.shape[0], o.shape[1]
        if self.cfg.share_actor:
            o = o.reshape(1, n * M, o.shape[2])
        out = net.logits(o) if logits else net(o)
        return out.reshape(n, M, out.shape[-1])

    # ---------------------------------------------------------------- acting
    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic actions mu_i(o_i): obs (B, N, D) -> (B, N, act_dim)."""
        o = torch.as_tensor(obs, dtype=self.dtype).transpose(0, 1).to(self.device)
        with self._autocast():
            a = self._policy(self.actors, o)
        return a.transpose(0, 1).cpu().numpy().astype(np.float64)

    # ---------------------------------------------------------------- update
    def _tensors(self, batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        # contiguous: a sampled minibatch is a set of column views of one gathered block
        return {
            k: torch.as_tensor(v, dtype=self.dtype).to(self.device, non_blocking=True).contiguous()
            for k, v in batch.items()
        }

    def td_target(self, t: dict[str, torch.Tensor]) -> torch.Tensor:
        """y = r_i + gamma Q'_i(x', mu_0(o'_0), mu'_1(o'_1)..mu'_N(o'_N)) with the target actors; (N, S)."""
        return RunStack([self]).td_target(t)

    def q_values(self, t: dict[str, torch.Tensor]) -> torch.Tensor:
        """Q_i(x, a_0, a_1..a_N) of each NPC's own minibatch; (1, N, S)."""
        return RunStack([self]).q_values(t)

    def update(self, batch: dict[str, np.ndarray], actors: bool = True) -> None:
        """One MADDPG step. `batch` holds one minibatch per NPC: arrays shaped (N, S, ...);
        actors=False: the critics only (actor_delay)."""
        update_runs([self], [batch], [actors])

    def warm_start_actors(self, weights: list[torch.Tensor], biases: list[torch.Tensor]) -> None:
        """Actors and target actors from another run's (layers stacked over its n_src NPCs): NPC j
        copies source j mod n_src; first-layer inputs beyond the source's start at zero weight."""
        with torch.no_grad():
            for net in (self.actors, self.target_actors):
                n = net.weights[0].shape[0]
                pick = torch.arange(n)
                src = pick % weights[0].shape[0]
                for k, (w, b) in enumerate(zip(net.weights, net.biases)):
                    sw, sb = weights[k][src].to(w), biases[k][src].to(b)
                    fits = (
                        sw.shape[2] == w.shape[2] and sw.shape[1] <= w.shape[1]
                        if k == 0
                        else sw.shape[1:] == w.shape[1:]
                    )
                    if not fits:
                        raise ValueError(f"layer {k}: source {tuple(sw.shape[1:])}, this actor {tuple(w.shape[1:])}")
                    w[pick] = 0.0
                    w[pick, : sw.shape[1]] = sw
                    b[pick] = sb
        self.anchor_actors = copy.deepcopy(self.target_actors)

    # ------------------------------------------------------------ persistence
    def state_dict(self) -> dict:
        return {
            "actors": self.actors.state_dict(),
            "critics": self.critics.state_dict(),
            "target_actors": self.target_actors.state_dict(),
            "target_critics": self.target_critics.state_dict(),
            "actor_opt": self.actor_opt.state_dict(),
            "critic_opt": self.critic_opt.state_dict(),
            **({"anchor_actors": self.anchor_actors.state_dict()} if self.anchor_actors is not None else {}),
        }

    def load_state_dict(self, sd: dict) -> None:
        self.actors.load_state_dict(sd["actors"])
        self.critics.load_state_dict(sd["critics"])
        self.target_actors.load_state_dict(sd["target_actors"])
        self.target_critics.load_state_dict(sd["target_critics"])
        self.actor_opt.load_state_dict(sd["actor_opt"])
        self.critic_opt.load_state_dict(sd["critic_opt"])
        if "anchor_actors" in sd:
            self.anchor_actors = copy.deepcopy(self.target_actors)
            self.anchor_actors.load_state_dict(sd["anchor_actors"])


def _cat(parts: list[torch.Tensor]) -> torch.Tensor:
    return parts[0] if len(parts) == 1 else torch.cat(parts)


class RunStack:
    """R independent runs of N NPCs as one stack of R N agents (run r's NPC i at row r N + i): each
    network's layers are concatenated along the agent axis for the pass, so one baddbmm per layer
    serves every run, and autograd hands each run's parameters their own gradient. A run alone is a
    stack of one (its own tensors, nothing concatenated)."""

    def __init__(self, agents: list[MADDPG]):
        a0 = agents[0]
        same = lambda a: (a.n, a.obs_dim, a.x_dim, a.act_dim, a.dtype, a.device, a.precision, a.cfg)
        for a in agents:
            if a.cfg.share_actor or a.n_q > 1:  # (retired study options: such runs evaluate, never train)
                raise ValueError("a shared actor or twin critics (retired options) cannot be trained")
            if same(a) != same(a0):
                raise ValueError("runs stacked together must have the same networks, device and precision")
        self.agents, self.R, self.n, self.cfg = agents, len(agents), a0.n, a0.cfg
        self.rows = torch.arange(self.R * self.n, device=a0.device)
        self.cols = self.rows % self.n  # row r N + i: NPC i of its run
        self.own_slot = a0.own_slot.repeat(self.R, 1, 1, 1) if self.R > 1 else a0.own_slot
        self.autocast = a0._autocast

    def forward(self, net: str, x: torch.Tensor, logits: bool = False) -> torch.Tensor:
        """Every run's network `net` ("actors", "target_critics", ...) on x (R N, M, in)."""
        nets = [getattr(a, net) for a in self.agents]
        last = len(nets[0].weights) - 1
        for k in range(last + 1):
            ws, bs = [m.weights[k] for m in nets], [m.biases[k] for m in nets]
            if self.n == 1 and self.R > 1:
                # torch's CPU bmm takes other kernels for a batch of one matrix (a one-NPC run alone)
                # than for several, and some round differently (the one-wide critic head, some
                # backward products): one-NPC runs keep their own products, so each is bitwise itself
                # (at batch 1024 the products are compute-bound here: stacking them gained nothing)
                x = torch.cat([torch.baddbmm(b, xr, w) for b, xr, w in zip(bs, x.split(1), ws)])
            else:
                x = torch.baddbmm(_cat(bs), x, _cat(ws))
            if k < last:
                x = torch.relu_(x)
        x = x.to(nets[0].weights[0].dtype)  # (see StackedMLP.logits)
        return x if logits or nets[0].out_act != "tanh" else torch.tanh(x)

    @torch.no_grad()
    def td_target(self, t: dict[str, torch.Tensor]) -> torch.Tensor:
        """y = r_i + gamma Q'_i(x', mu_0(o'_0), mu'_1(o'_1)..mu'_N(o'_N)) with the target actors; (R N, S)."""
        R, n, S = self.R, self.n, t["r"].shape[1]
        D, A = t["obs_next"].shape[-1], self.agents[0].act_dim
        # (run, actor l, batch i * S, D): each run's actor l acts on every one of its NPCs' batches
        o_next = t["obs_next"].reshape(R, n, S, n, D).permute(0, 3, 1, 2, 4).reshape(R * n, n * S, D)
        a_next = self.forward("target_actors", o_next).reshape(R, n, n, S, A).permute(0, 2, 3, 1, 4)
        joint_next = torch.cat([t["a0_next"].unsqueeze(2), a_next.reshape(R * n, S, n, A)], dim=2).reshape(R * n, S, -1)
        q_next = self.forward("target_critics", torch.cat([t["x_next"], joint_next], dim=2)).reshape(R * n, S)
        return t["r"][self.rows, :, self.cols] + self.cfg.gamma * (1.0 - t["done"]) * q_next

    def q_values(self, t: dict[str, torch.Tensor]) -> torch.Tensor:
        """Q_i(x, a_0, a_1..a_N) of each NPC's own minibatch; (1, R N, S)."""
        S = t["r"].shape[1]
        return self.forward("critics", torch.cat([t["x"], t["a"].reshape(self.R * self.n, S, -1)], dim=2)).reshape(
            1, self.R * self.n, S
        )

    def actor_loss(self, t: dict[str, torch.Tensor]) -> torch.Tensor:
        """Each actor ascends Q_i(x, a_0, .., a_i = mu_i(o_i), ..), the others' actions from D."""
        cfg, RN, S = self.cfg, self.R * self.n, t["r"].shape[1]
        o_own = t["obs"][self.rows, :, self.cols]  # (R N, S, D): NPC i's own observation in its batch
        for a in self.agents:  # the actor step needs dQ/da only, not critic weight grads
            a.critics.requires_grad_(False)
        with self.autocast():
            logits = self.forward("actors", o_own, logits=True)
            new = torch.tanh(logits)
            mixed = t["a"] * (1 - self.own_slot) + new.unsqueeze(2) * self.own_slot
            q_pi = self.forward("critics", torch.cat([t["x"], mixed.reshape(RN, S, -1)], dim=2)).reshape(RN, S)
        for a in self.agents:
            a.critics.requires_grad_(True)
        # openai/maddpg's penalty on the pre-activation: keeps tanh out of saturation, where the
        # actor's gradient vanishes and an NPC can stay pinned against a wall for good
        loss = -q_pi.mean(dim=1).sum() + cfg.action_reg * logits.pow(2).mean(dim=(1, 2)).sum()
        if cfg.actor_anchor > 0:  # TD3+BC-style: scaled by |Q| so lambda does not depend on the reward's scale
            scale = q_pi.detach().abs().mean(dim=1)  # (R N,)
            off = new.float()  # the zero action (the base driver), or a warm start's policy
            if any(a.anchor_actors is not None for a in self.agents):
                off = off - self._anchor_actions(o_own)
            loss = loss + cfg.actor_anchor * (scale * off.pow(2).mean(dim=(1, 2))).sum()
        return loss

    @torch.no_grad()
    def _anchor_actions(self, o_own: torch.Tensor) -> torch.Tensor:
        """What actor_anchor pulls toward: each run's warm start's actions."""
        if not all(a.anchor_actors is not None for a in self.agents):  # (one config: all warm-started or none)
            raise ValueError("runs stacked together must all have a warm start to anchor to, or none")
        with self.autocast():
            return self.forward("anchor_actors", o_own).float()


def update_runs(agents: list[MADDPG], batches: list[dict[str, np.ndarray]], actors: list[bool]) -> None:
    """One MADDPG step of each of R runs in the same batched matmuls; batches[r]: run r's minibatch
    per NPC, arrays (N, S, ...); actors[r] False: run r's critics only (actor_delay). Each run's
    networks, optimizers and targets move exactly as they would alone (its own gradient, clip and
    Adam step)."""
    stack = RunStack(agents)
    R, n, cfg = stack.R, stack.n, stack.cfg
    ts = [a._tensors(b) for a, b in zip(agents, batches)]
    t = ts[0] if R == 1 else {k: torch.cat([x[k] for x in ts]) for k in ts[0]}
    # --- critic: minimise (Q_i(x, a_0:N) - y)^2
    with stack.autocast():
        y = stack.td_target(t)
        q = stack.q_values(t)
    critic_loss = (q - y).pow(2).mean(dim=2).sum()
    for a in agents:
        a.critic_opt.zero_grad()
    critic_loss.backward()
    for a in agents:
        clip_grad_norm_per_agent(list(a.critics.parameters()), cfg.grad_clip)
        a.critic_opt.step()
    moving = [r for r in range(R) if actors[r]]
    if moving:
        sub = stack if len(moving) == R else RunStack([agents[r] for r in moving])
        if len(moving) < R:
            keep = torch.cat([stack.rows[r * n : (r + 1) * n] for r in moving])
            t = {k: v[keep] for k, v in t.items()}
        actor_loss = sub.actor_loss(t)
        for r in moving:
            agents[r].actor_opt.zero_grad()
        actor_loss.backward()
        for r in moving:
            clip_grad_norm_per_agent(list(agents[r].actors.parameters()), cfg.grad_clip)
            agents[r].actor_opt.step()
    # --- soft update theta' <- tau theta + (1 - tau) theta', all agents after all updates
    targets, nets = [], []
    for r, a in enumerate(agents):
        pairs = (
            ((a.actors, a.target_actors), (a.critics, a.target_critics))
            if actors[r]
            else ((a.critics, a.target_critics),)
        )
        for net, tgt in pairs:
            targets += list(tgt.parameters())
            nets += list(net.parameters())
    with torch.no_grad():
        torch._foreach_lerp_(targets, nets, cfg.tau)


@torch.no_grad()
def act_runs(agents: list[MADDPG], obs: np.ndarray, counts: list[int] | None = None) -> np.ndarray:
    """Deterministic actions of R runs at once: obs (M, N, D) holds run r's counts[r] rows after run
    r - 1's (None: M / R each) -> (M, N, act_dim). Runs with fewer rows are padded for the pass."""
    if len(agents) == 1:
        return agents[0].act(obs)
    stack, a0 = RunStack(agents), agents[0]
    R, n, M = stack.R, stack.n, obs.shape[0]
    counts = [M // R] * R if counts is None else list(counts)
    width = max(counts)
    o = np.zeros((R, width, n, obs.shape[2]))
    starts = np.concatenate([[0], np.cumsum(counts)])
    for r in range(R):
        o[r, : counts[r]] = obs[starts[r] : starts[r + 1]]
    x = torch.as_tensor(o, dtype=a0.dtype).permute(0, 2, 1, 3).reshape(R * n, width, -1).to(a0.device)
    with stack.autocast():
        a = stack.forward("actors", x)
    a = a.reshape(R, n, width, -1).permute(0, 2, 1, 3).cpu().numpy().astype(np.float64)
    return np.concatenate([a[r, : counts[r]] for r in range(R)])
