"""Executors: the same flight function flown serially, on a local process pool, or on Ray.

Each executor takes the task dicts and two callbacks from the driver (``on_start`` once the
workers are up, ``on_result`` per finished flight), and a :class:`_Stop` flag for Ctrl-C. Pool
workers are started with "spawn" and import this module and :mod:`uav_mj.campaign.flight` by
path; they exit when the driver dies (:func:`_exit_with_parent`).
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from uav_mj.campaign.flight import _error_result, run_flight
from uav_mj.errors import ConfigError
from uav_mj.scenario import scenario_from_dict


class _Stop:
    """Ctrl-C during a campaign, handled between flights rather than wherever it lands.

    First press: stop starting flights, record the ones in progress (seconds), write the table.
    Second press: abandon the flights in progress. Third: raise :class:`KeyboardInterrupt` at
    once. A flag and not an exception, so a result is never lost between the moment it arrives
    and the moment its row is written.
    """

    def __init__(self) -> None:
        self.requests = 0
        self._previous: Any = None

    def __enter__(self) -> _Stop:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)

    def _handler(self, signum: int, frame: Any) -> None:
        self.requests += 1
        if self.requests >= 3:
            raise KeyboardInterrupt
        print(
            "\ninterrupted: finishing the flights in progress (Ctrl-C again to abandon them)"
            if self.requests == 1
            else "\nabandoning the flights in progress",
            file=sys.stderr,
        )


#: ``prctl`` option (linux/prctl.h): signal this process when the thread that started it exits.
_PR_SET_PDEATHSIG = 1


def _exit_with_parent(parent_pid: int, *, use_prctl: bool = True, poll_s: float = 0.5) -> None:
    """End this process soon after ``parent_pid`` (the campaign driver) is gone.

    Why: a pool worker whose driver was killed (SIGKILL, the OOM killer, a lost terminal) waits
    on its task queue forever (it holds both ends of that pipe, so it never reads EOF), ≈ 320 MB
    each, and multiprocessing's resource tracker lives until the last worker lets go of its
    pipe. Linux: the kernel sends SIGTERM the moment the driver's thread that started the
    worker exits (``PR_SET_PDEATHSIG``; the pool starts its workers from the thread that runs
    the campaign, which outlives the pool). Everywhere, and as a backstop: a daemon thread sees
    ``os.getppid()`` change (an orphan is re-parented to init or a subreaper) within ``poll_s``.
    """
    if use_prctl and sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # no prctl: the watchdog below still ends the orphan
    if os.getppid() != parent_pid:  # the driver died before prctl took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent_pid:
                os._exit(1)  # nothing to flush: a worker's results go only to the driver

    threading.Thread(target=watch, name="uav-mj-driver-watchdog", daemon=True).start()


def _worker_init(driver_pid: int | None = None, warm_tasks: tuple[dict, ...] = ()) -> None:
    # before the seconds of imports and compilation below: the driver may die during them
    if driver_pid is not None:
        _exit_with_parent(driver_pid)
    # Ctrl-C goes to the whole process group: the driver handles it (stop, record, consolidate)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # import the heavy modules once per worker, before its first flight is timed
    import uav_mj.metrics
    import uav_mj.simulation  # noqa: F401

    _warm_kernels(warm_tasks)


def _warm_tasks(tasks: list[dict]) -> tuple[dict, ...]:
    """One task per distinct controller/observer pair (what the compiled callback depends on)."""
    seen: dict[tuple, dict] = {}
    for t in tasks:
        sc = t["scenario"]
        ctrl = sc.get("controller", {}).get("name", "pid")
        obs = sc.get("observer", {})
        key = (ctrl, bool(obs.get("enabled", False)), obs.get("name", ""))
        seen.setdefault(key, t)
    return tuple(seen.values())


def _warm_kernels(warm_tasks: tuple[dict, ...]) -> None:
    """Compile the compiled-path callbacks before the clock starts (≈ 2 s per pair, once)."""
    from uav_mj.fastpath import warm
    from uav_mj.simulation import Simulation

    for t in warm_tasks:
        try:
            warm(Simulation(scenario_from_dict(t["scenario"], source=t["scenario_path"])))
        except Exception:  # the flight itself reports its error in its row
            continue


def _warm(_: int) -> int:
    time.sleep(0.02)  # long enough that an idle worker takes the next one, not this one again
    return os.getpid()


_BROKEN = (
    "the worker process died while this flight (or one flying beside it) ran: a segfault or "
    "out of memory; --resume flies it again"
)
#: How often (s) an executor loop looks at the Ctrl-C flag while flights are in progress.
_POLL_S = 0.2


def _run_serial(tasks: list[dict], on_result, on_start, jobs: int, stop: _Stop) -> None:
    _warm_kernels(_warm_tasks(tasks))
    on_start()
    for t in tasks:
        if stop.requests:
            return
        on_result(run_flight(t))


def _terminate(ex: ProcessPoolExecutor) -> None:
    """Stop the workers now (they ignore SIGINT; interpreter exit would wait for them)."""
    kill = getattr(ex, "terminate_workers", None)  # Python ≥ 3.14
    if kill is not None:
        kill()
        return
    procs = getattr(ex, "_processes", None) or {}
    for p in list(procs.values()):
        p.terminate()


def _run_pool(tasks: list[dict], on_result, on_start, jobs: int, stop: _Stop) -> None:
    """Local process pool ("spawn": no state inherited from the driver, same on every OS)."""
    ctx = multiprocessing.get_context("spawn")
    pending = deque(tasks)
    while pending and not stop.requests:
        ex = ProcessPoolExecutor(
            max_workers=jobs,
            mp_context=ctx,
            initializer=_worker_init,
            initargs=(os.getpid(), _warm_tasks(list(pending))),
        )
        inflight: dict[Future, dict] = {}
        abandon = False
        try:
            # the clock starts once every worker is up (and has compiled its kernels)
            seen: set[int] = set()
            for _ in range(10_000):
                seen |= {f.result() for f in [ex.submit(_warm, i) for i in range(jobs)]}
                if len(seen) >= jobs:
                    break
            on_start()
            broken = False
            while pending or inflight:
                if stop.requests >= 2:
                    abandon = True
                    _terminate(ex)
                    return
                if stop.requests:
                    pending.clear()
                    inflight = {f: t for f, t in inflight.items() if not f.cancel()}
                    if not inflight:
                        return
                # a bounded window: memory stays flat for 10 000 flights, and a broken pool
                # costs at most these flights
                while pending and len(inflight) < 2 * jobs:
                    t = pending.popleft()
                    inflight[ex.submit(run_flight, t)] = t
                done, _ = wait(inflight, timeout=_POLL_S, return_when=FIRST_COMPLETED)
                for fut in done:
                    t = inflight.pop(fut)
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        result = _error_result(t, _BROKEN)
                    on_result(result)
                if broken:
                    for t in inflight.values():
                        on_result(_error_result(t, _BROKEN))
                    break  # a fresh pool for what is left
        finally:
            ex.shutdown(wait=not abandon, cancel_futures=True)


def _run_ray(
    tasks: list[dict], on_result, on_start, jobs: int, stop: _Stop, address: str | None
) -> None:
    try:
        import ray
    except ImportError:
        raise ConfigError(
            "--executor ray needs Ray: pip install 'uav-mj[ray]'", key="--executor"
        ) from None
    started = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=jobs, include_dashboard=False, log_to_driver=False)
        started = True
    try:
        cpus = int(ray.cluster_resources().get("CPU", jobs)) if address else jobs
        remote = ray.remote(num_cpus=1)(run_flight)
        pending = deque(tasks)
        inflight: dict[Any, dict] = {}
        on_start()
        while pending or inflight:
            if stop.requests:
                pending.clear()
                if stop.requests >= 2 or not inflight:
                    for ref in inflight:
                        ray.cancel(ref, force=True)
                    return
            while pending and len(inflight) < 2 * max(cpus, 1):
                t = pending.popleft()
                inflight[remote.remote(t)] = t
            done, _ = ray.wait(list(inflight), num_returns=1, timeout=_POLL_S)
            for ref in done:
                t = inflight.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # a worker or node died (run_flight never raises)
                    result = _error_result(t, f"Ray task failed: {type(exc).__name__}: {exc}")
                on_result(result)
    finally:
        if started:
            ray.shutdown()
