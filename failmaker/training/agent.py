"""A run's networks (MADDPG) from its configuration."""

from __future__ import annotations

from failmaker.algo.maddpg import MADDPG, MADDPGConfig
from failmaker.config.options import TrainConfig
from failmaker.config.retired import NETWORK_SHAPES


def build_agent(cfg: TrainConfig, world, device: str | None = None, precision: str | None = None) -> MADDPG:
    """The run's networks, on cfg's device and precision unless others are given (evaluation). A saved
    run trained with a retired option that shaped its networks gets those shapes back (evaluation only)."""
    ln = cfg.learner
    shapes = {k: bool(cfg.retired.get(k, False)) for k in NETWORK_SHAPES}
    mcfg = MADDPGConfig(
        hidden=ln.hidden,
        lr=ln.lr,
        gamma=ln.gamma,
        tau=ln.tau,
        grad_clip=ln.grad_clip,
        actor_zero_last=ln.actor_zero_init,
        actor_anchor=ln.actor_anchor,
        **shapes,
    )
    return MADDPG(
        world.n,
        world.npc_obs_dim,
        world.state_dim,
        world.action_dim,
        mcfg,
        seed=cfg.stream_seed,
        device=device or cfg.hardware.device,
        precision=precision or cfg.hardware.precision,
    )
