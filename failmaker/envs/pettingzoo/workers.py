"""How a PettingZooWorld (envs/pettingzoo_world.py) runs its B env copies: one after the other
in this process (`_InProcess`), in worker processes (`_Workers`, the world option
`env_workers=W`; copy b in worker b % W), or in Ray actors (`_RayActors`, the world option
`env_ray=ADDRESS`, for simulators that outgrow one machine; copy b in actor b % W). A worker is
`python -m failmaker.envs.pettingzoo.workers` (`_worker_main`), talking pickle over pipes. Every
runner answers `run(cmd, jobs)` with one result per job, from `_run_jobs`: ("ok", what the env
returned, env.agents after) or ("error", text).
"""

from __future__ import annotations

from typing import Any

from failmaker.config.hardware import start_ray
from failmaker.errors import WorldError
from failmaker.plugins import import_target


def _run_jobs(envs: dict, make, cmd: str, jobs: list) -> list:
    """Reset or step the env copies named by `jobs` ((b, seed, ids) or (b, actions)); per job
    ("ok", what the env returned, env.agents after) or ("error", text), stopping at an error."""
    out = []
    for job in jobs:
        b = job[0]
        try:
            if b not in envs:
                envs[b] = make()
            env = envs[b]
            res = env.reset(seed=job[1], options={"npcs_present": list(job[2])}) if cmd == "reset" else env.step(job[1])
            out.append(("ok", res, list(getattr(env, "agents", []))))
        except Exception as exc:
            out.append(("error", f"{type(exc).__name__}: {exc}"))
            break
    return out


class _InProcess:
    """The copies stepped one after the other in this process (copy b: envs[b])."""

    def __init__(self, env_class: type, kwargs: dict, first: Any = None):
        self.envs: dict[int, Any] = {} if first is None else {0: first}
        self.make = lambda: env_class(**kwargs)

    def run(self, cmd: str, jobs: list) -> list:
        return _run_jobs(self.envs, self.make, cmd, jobs)

    def close(self) -> None:
        pass


def _worker_main() -> None:
    """A worker process (`python -m failmaker.envs.pettingzoo.workers`): reads pickled messages on
    stdin (first (target, kwargs), then (cmd, jobs); None ends it), answers on stdout. Whatever the
    env prints goes to stderr, so it cannot corrupt the answers."""
    import os
    import pickle
    import sys

    answers = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    requests = sys.stdin.buffer
    target, kwargs = pickle.load(requests)
    envs: dict[int, Any] = {}
    try:
        env_class = import_target(target, "PettingZoo env", WorldError)
        make, err = (lambda: env_class(**kwargs)), None
    except Exception as exc:
        make, err = None, f"{type(exc).__name__}: {exc}"
    while True:
        try:
            msg = pickle.load(requests)
        except EOFError:
            return
        if msg is None:
            return
        cmd, jobs = msg
        pickle.dump(
            _run_jobs(envs, make, cmd, jobs) if make is not None else [("error", err)] * len(jobs),
            answers,
            protocol=pickle.HIGHEST_PROTOCOL,
        )
        answers.flush()


class _Workers:
    """The copies in `workers` worker processes: copy b lives in worker b % workers for the
    world's lifetime. Each call sends one message per worker, then reads the answers in worker
    order, so results come back in copy order whatever finishes first. The workers are plain
    `python -m` subprocesses talking pickle over pipes (not multiprocessing's spawn, which
    re-imports the caller's main script: scripts without a __main__ guard would break), with this
    process's sys.path, so they import the env by its 'module:Class' / file path themselves."""

    def __init__(self, target: str, kwargs: dict, workers: int, label: str):
        import os
        import pickle
        import subprocess
        import sys

        self.label, self.procs = label, []
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}
        try:
            for _ in range(workers):
                proc = subprocess.Popen(
                    [sys.executable, "-m", __name__], stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=env
                )
                self.procs.append(proc)
                pickle.dump((target, kwargs), proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
                proc.stdin.flush()
        except Exception as exc:
            self.close()
            raise WorldError(
                f"{label}: starting {workers} worker processes failed: {type(exc).__name__}: {exc}"
            ) from None

    def run(self, cmd: str, jobs: list) -> list:
        import pickle

        W = len(self.procs)
        parts = [[j for j in jobs if j[0] % W == w] for w in range(W)]
        answers = {}
        try:
            for proc, part in zip(self.procs, parts):
                if part:
                    pickle.dump((cmd, part), proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
                    proc.stdin.flush()
            for w, proc in enumerate(self.procs):
                if parts[w]:
                    answers[w] = pickle.load(proc.stdout)
        except (EOFError, OSError, pickle.UnpicklingError) as exc:
            codes = [p.poll() for p in self.procs]
            self.close()
            raise WorldError(
                f"{self.label}: a worker process died ({type(exc).__name__}: {exc}; exit codes "
                f"{codes}); its stderr above says why"
            ) from None
        return _route(jobs, answers, parts)

    def close(self) -> None:
        for proc in self.procs:
            try:
                proc.stdin.close()  # EOF: the worker returns
            except Exception:
                pass
        for proc in self.procs:
            try:
                proc.wait(timeout=5)
            except Exception:
                proc.kill()
                proc.wait()
            if proc.stdout is not None:
                proc.stdout.close()
        self.procs = []


def _route(jobs: list, answers: dict, parts: list) -> list:
    """Results in job order from per-worker answers; a worker stops at its first error, so the
    copies it did not run report that error."""
    by_copy = {}
    for w, ans in answers.items():
        for job, r in zip(parts[w], ans):
            by_copy[job[0]] = r
    first_error = next((r for w in sorted(answers) for r in answers[w] if r[0] == "error"), None)
    return [by_copy.get(j[0], first_error) for j in jobs]


class _EnvHost:
    """A Ray actor's state: the env copies routed to it (the same `_run_jobs` as the workers)."""

    def __init__(self, target: str, kwargs: dict):
        env_class = import_target(target, "PettingZoo env", WorldError)
        self.make = lambda: env_class(**kwargs)
        self.envs: dict[int, Any] = {}

    def run(self, cmd: str, jobs: list) -> list:
        return _run_jobs(self.envs, self.make, cmd, jobs)

    def ready(self) -> bool:
        return True


class _RayActors:
    """The copies in Ray actors: copy b lives in actor b % W for the world's lifetime, as with
    `_Workers`. `address`: "local" starts Ray on this machine, anything else is
    `ray.init(address=...)` ("auto", "ray://host:10001"); W = `env_workers`, or every CPU the
    cluster reports when that is 0. The actors reserve no CPU (a trainer holds several worlds, and
    reserved CPUs would leave a second world's actors waiting for the first's) and are spread over
    the nodes. They import the env by its target with this process's sys.path (on a cluster, the
    env's package must be installed on the nodes)."""

    START_TIMEOUT_S = 300

    def __init__(self, target: str, kwargs: dict, workers: int, address: str, label: str):
        import os
        import sys

        try:
            import ray
        except ImportError:
            raise WorldError(f"{label}: env_ray needs Ray: pip install 'failmaker[ray]'") from None
        self.label, self.ray, self.actors, self.started = label, ray, [], False
        try:
            # the hosts import the user's world module from wherever this process found it
            path = {"env_vars": {"PYTHONPATH": os.pathsep.join(p for p in sys.path if p)}}
            self.started = start_ray(ray, address, runtime_env=path)
            W = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
            host = ray.remote(num_cpus=0, scheduling_strategy="SPREAD")(_EnvHost)
            self.actors = [host.remote(target, kwargs) for _ in range(W)]
            ray.get([a.ready.remote() for a in self.actors], timeout=self.START_TIMEOUT_S)
        except WorldError:
            raise
        except ray.exceptions.GetTimeoutError:
            have = ray.cluster_resources()
            self.close()
            raise WorldError(
                f"{label}: Ray at {address!r} did not start {W} actors in {self.START_TIMEOUT_S} s "
                f"(cluster resources: {have})"
            ) from None
        except Exception as exc:
            self.close()
            raise WorldError(
                f"{label}: starting Ray actors at {address!r} failed: {type(exc).__name__}: {exc}"
            ) from None

    def run(self, cmd: str, jobs: list) -> list:
        W = len(self.actors)
        parts = [[j for j in jobs if j[0] % W == w] for w in range(W)]
        refs = {w: self.actors[w].run.remote(cmd, part) for w, part in enumerate(parts) if part}
        try:
            answers = {w: self.ray.get(ref) for w, ref in refs.items()}
        except Exception as exc:  # an actor that died or could not import the env
            self.close()
            raise WorldError(f"{self.label}: a Ray actor failed: {type(exc).__name__}: {exc}") from None
        return _route(jobs, answers, parts)

    def close(self) -> None:
        for a in self.actors:
            try:
                self.ray.kill(a)
            except Exception:
                pass
        self.actors = []
        if self.started and self.ray.is_initialized():
            self.ray.shutdown()
        self.started = False


if __name__ == "__main__":
    _worker_main()
