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
    """N deterministic actors mu_i(o_i) and critics Q_i(x, a_0, a_1..a_N); with share_actor one
    mu(o_i) for all (its gradient: the sum of every NPC's dQ_i/da_i)."""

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
        self._idx = torch.arange(n, device=self.device)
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

    @torch.no_grad()
    def td_target(self, t: dict[str, torch.Tensor]) -> torch.Tensor:
        """y = r_i + gamma Q'_i(x', mu_0(o'_0), mu'_1(o'_1)..mu'_N(o'_N)) with the target actors; (N, S)."""
        n, S = self.n, t["r"].shape[1]
        o_next = t["obs_next"].permute(2, 0, 1, 3).reshape(n, n * S, self.obs_dim)  # (actor l, batch i * S, D)
        a_next = self._policy(self.target_actors, o_next).reshape(n, n, S, self.act_dim).permute(1, 2, 0, 3)
        joint_next = torch.cat([t["a0_next"].unsqueeze(2), a_next], dim=2).reshape(n, S, -1)
        q_next = self._critic(self.target_critics, torch.cat([t["x_next"], joint_next], dim=2)).min(dim=0).values
        idx = self._idx
        return t["r"][idx, :, idx] + self.cfg.gamma * (1.0 - t["done"]) * q_next

    def _critic(self, net: StackedMLP, inp: torch.Tensor) -> torch.Tensor:
        """Critic values of inputs (N, S, in) -> (n_q, N, S): every NPC's critic, twice with twin critics."""
        n, S = inp.shape[0], inp.shape[1]
        if self.n_q > 1:
            inp = inp.repeat(self.n_q, 1, 1)
        return net(inp).reshape(self.n_q, n, S)

    def q_values(self, t: dict[str, torch.Tensor]) -> torch.Tensor:
        """Q_i(x, a_0, a_1..a_N) of each NPC's own minibatch; (n_q, N, S)."""
        n, S = self.n, t["r"].shape[1]
        return self._critic(self.critics, torch.cat([t["x"], t["a"].reshape(n, S, -1)], dim=2))

    def update(self, batch: dict[str, np.ndarray], actors: bool = True) -> dict[str, float]:
        """One MADDPG step. `batch` holds one minibatch per NPC: arrays shaped (N, S, ...);
        actors=False: the critics only (actor_delay)."""
        t = self._tensors(batch)
        n, cfg = self.n, self.cfg
        S = t["r"].shape[1]
        idx = self._idx
        # --- critic: minimise (Q_i(x, a_0:N) - y)^2
        with self._autocast():
            y = self.td_target(t)
            q = self.q_values(t)
        critic_loss = (q - y).pow(2).mean(dim=2).sum()
        self.critic_opt.zero_grad()
        critic_loss.backward()
        clip_grad_norm_per_agent(list(self.critics.parameters()), cfg.grad_clip)
        self.critic_opt.step()
        if not actors:
            with torch.no_grad():
                torch._foreach_lerp_(list(self.target_critics.parameters()), list(self.critics.parameters()), cfg.tau)
            return {"critic_loss": critic_loss.item() / n, "actor_loss": 0.0}
        # --- actor: ascend Q_i(x, a_0, .., a_i = mu_i(o_i), ..) with the others' actions from D
        o_own = t["obs"][idx, :, idx]  # (N, S, D): NPC i's own observation in its batch
        self.critics.requires_grad_(False)  # the actor step needs dQ/da only, not critic weight grads
        with self._autocast():
            logits = self._policy(self.actors, o_own, logits=True)
            new = torch.tanh(logits)
            mixed = t["a"] * (1 - self.own_slot) + new.unsqueeze(2) * self.own_slot
            q_pi = self._critic(self.critics, torch.cat([t["x"], mixed.reshape(n, S, -1)], dim=2))[0]  # TD3: Q1
        self.critics.requires_grad_(True)
        # openai/maddpg's penalty on the pre-activation: keeps tanh out of saturation, where the
        # actor's gradient vanishes and an NPC can stay pinned against a wall for good
        actor_loss = -q_pi.mean(dim=1).sum() + cfg.action_reg * logits.pow(2).mean(dim=(1, 2)).sum()
        if cfg.actor_anchor > 0:  # TD3+BC-style: scaled by |Q| so lambda does not depend on the reward's scale
            scale = q_pi.detach().abs().mean(dim=1)  # (N,)
            off = new.float()  # the zero action (the base driver), or a warm start's policy
            if self.anchor_actors is not None:
                with torch.no_grad(), self._autocast():
                    start = self._policy(self.anchor_actors, o_own).float()
                off = off - start
            actor_loss = actor_loss + cfg.actor_anchor * (scale * off.pow(2).mean(dim=(1, 2))).sum()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        clip_grad_norm_per_agent(list(self.actors.parameters()), cfg.grad_clip)
        self.actor_opt.step()
        # --- soft update theta' <- tau theta + (1 - tau) theta', all agents after all updates
        with torch.no_grad():
            for net, tgt in ((self.actors, self.target_actors), (self.critics, self.target_critics)):
                torch._foreach_lerp_(list(tgt.parameters()), list(net.parameters()), cfg.tau)
        return {"critic_loss": critic_loss.item() / n, "actor_loss": actor_loss.item() / n}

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
