"""Where a grid's jobs run (`failmaker sweep` / `reproduce`): one after another, on a local
process pool, or as Ray tasks. Each backend takes (job, fn, args), runs fn(*args) and hands back
(job, result) as jobs finish."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, as_completed

from failmaker.config.hardware import start_ray
from failmaker.errors import ConfigError


class SerialJobs:
    """Jobs run one after another, in this process."""

    def __init__(self):
        self.running: list = []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def submit(self, job, fn, args) -> None:
        self.running.append((job, fn, args))

    def next_done(self):
        job, fn, args = self.running.pop(0)
        return job, fn(*args)


class PoolJobs(SerialJobs):
    """Jobs on a local process pool, one core per worker."""

    def __init__(self, workers: int):
        self.pool = ProcessPoolExecutor(max_workers=workers)
        self.futures: dict = {}

    @property
    def running(self):
        return self.futures

    def __exit__(self, *exc):
        self.pool.shutdown(cancel_futures=True)
        return False

    def submit(self, job, fn, args) -> None:
        self.futures[self.pool.submit(fn, *args)] = job

    def next_done(self):
        f = next(as_completed(self.futures))
        return self.futures.pop(f), f.result()


class RayJobs(PoolJobs):
    """Ray tasks, one CPU each. On a cluster the run folders must be on a shared filesystem."""

    def __init__(self, workers: int, address: str):
        try:
            import ray
        except ImportError:
            raise ConfigError("--ray needs Ray: pip install -e '.[ray]'") from None
        self.ray, self.futures = ray, {}
        self.started = start_ray(ray, address, num_cpus=workers)
        self.tasks: dict = {}

    def __exit__(self, *exc):
        if self.started:
            self.ray.shutdown()
        return False

    def submit(self, job, fn, args) -> None:
        if fn not in self.tasks:
            self.tasks[fn] = self.ray.remote(num_cpus=1)(fn)
        self.futures[self.tasks[fn].remote(*args)] = job

    def next_done(self):
        ready, _ = self.ray.wait(list(self.futures), num_returns=1)
        return self.futures.pop(ready[0]), self.ray.get(ready[0])
