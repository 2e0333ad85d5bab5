"""Starting or joining Ray, for the two things that use it: a grid's jobs (job_backends.RayJobs)
and a PettingZoo world's environment hosts (envs/pettingzoo_workers.py)."""

from __future__ import annotations


def start_ray(ray, address: str, num_cpus: int | None = None, runtime_env: dict | None = None) -> bool:
    """Start Ray here (address "local", with `num_cpus` CPUs or all) or join the cluster at `address`,
    unless this process already has Ray. True when this call started it: the caller shuts it down."""
    if ray.is_initialized():
        return False
    opts = {"include_dashboard": False, "log_to_driver": False}
    if runtime_env is not None:
        opts["runtime_env"] = runtime_env
    if address == "local":
        ray.init(num_cpus=num_cpus, **opts)
    else:
        ray.init(address=address, **opts)
    return True
