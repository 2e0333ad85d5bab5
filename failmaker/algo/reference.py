"""A plain per-agent MADDPG update (one nn.Sequential per NPC, Python loops), written
the straightforward openai/maddpg way. Used to check the stacked version (tests) and to
time it against (benchmarks); training never uses it."""

from __future__ import annotations

import torch
from torch import nn


def per_agent_nets(stacked) -> list[nn.Sequential]:
    nets = []
    for i in range(stacked.weights[0].shape[0]):
        layers = []
        for k, (w, b) in enumerate(zip(stacked.weights, stacked.biases)):
            lin = nn.Linear(w.shape[1], w.shape[2]).to(w.dtype)
            with torch.no_grad():
                lin.weight.copy_(w[i].T)
                lin.bias.copy_(b[i, 0])
            layers.append(lin)
            if k < len(stacked.weights) - 1:
                layers.append(nn.ReLU())
        if stacked.out_act == "tanh":
            layers.append(nn.Tanh())
        nets.append(nn.Sequential(*layers))
    return nets


class ReferenceMADDPG:
    def __init__(self, stacked_agent):
        a = stacked_agent
        self.n, self.cfg = a.n, a.cfg
        self.actors = per_agent_nets(a.actors)
        self.critics = per_agent_nets(a.critics)
        self.target_actors = per_agent_nets(a.target_actors)
        self.target_critics = per_agent_nets(a.target_critics)
        self.actor_opts = [torch.optim.Adam(m.parameters(), lr=a.cfg.lr) for m in self.actors]
        self.critic_opts = [torch.optim.Adam(m.parameters(), lr=a.cfg.lr) for m in self.critics]

    def update(self, batch: dict[str, torch.Tensor]) -> None:
        cfg, n = self.cfg, self.n
        for i in range(n):
            x, a, r = batch["x"][i], batch["a"][i], batch["r"][i]
            x_next, obs, obs_next = batch["x_next"][i], batch["obs"][i], batch["obs_next"][i]
            a0_next, done = batch["a0_next"][i], batch["done"][i]
            S = x.shape[0]
            with torch.no_grad():
                next_actions = [a0_next] + [self.target_actors[j](obs_next[:, j]) for j in range(n)]
                q_next = self.target_critics[i](torch.cat([x_next] + next_actions, dim=1)).squeeze(1)
                y = r[:, i] + cfg.gamma * (1 - done) * q_next
            q = self.critics[i](torch.cat([x, a.reshape(S, -1)], dim=1)).squeeze(1)
            loss = ((q - y) ** 2).mean()
            self.critic_opts[i].zero_grad()
            loss.backward()
            nn.utils.clip_grad_norm_(self.critics[i].parameters(), cfg.grad_clip)
            self.critic_opts[i].step()

            logits = self.actors[i][:-1](obs[:, i])  # all layers but the final Tanh
            new = torch.tanh(logits)
            joint = [a[:, j] for j in range(n + 1)]
            joint[i + 1] = new
            q_pi = self.critics[i](torch.cat([x] + joint, dim=1)).squeeze(1)
            p_loss = -q_pi.mean() + cfg.action_reg * (logits**2).mean()
            self.actor_opts[i].zero_grad()
            p_loss.backward()
            nn.utils.clip_grad_norm_(self.actors[i].parameters(), cfg.grad_clip)
            self.actor_opts[i].step()
        with torch.no_grad():  # targets after all agents (Algorithm 1, line 22)
            for nets, tgts in ((self.actors, self.target_actors), (self.critics, self.target_critics)):
                for net, tgt in zip(nets, tgts):
                    for p, pt in zip(net.parameters(), tgt.parameters()):
                        pt.mul_(1 - cfg.tau).add_(cfg.tau * p)
