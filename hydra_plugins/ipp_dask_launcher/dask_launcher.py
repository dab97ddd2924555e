"""A Hydra launcher that runs a sweep's jobs on a Dask distributed cluster (``hydra/launcher=dask``).

``python -m ipp.sweep hydra/launcher=dask hydra.launcher.scheduler=tcp://head:8786 ...`` connects a
``distributed.Client`` to the running scheduler and submits one task per Hydra job; a task runs its job in a child
process of the worker with Hydra's public :func:`hydra.core.utils.run_job`, exactly as the joblib launcher's (loky)
worker process does, so a job is one trial (``ipp.sweep``: one BLAS thread, the same records, a complete trial
skipped on a rerun). Setup and the comparison with SLURM: docs/cluster.md.

What a lost worker does: the scheduler reschedules the tasks it was running on the other workers (a killed
trial leaves at most temporaries, which the next sweep removes, never a partial record), so the sweep completes
by itself. A task whose workers keep dying (``distributed.scheduler.allowed-failures`` times, default 3:
e.g. out of memory) is given up with ``KilledWorker``; the launcher still waits for every other job, then prints
one line per lost job and exits 1. Rerunning the same command runs what is missing.
"""

# No `from __future__ import annotations`: Hydra's plug-in scan runs this module before it is in sys.modules,
# where dataclasses cannot resolve string annotations.
import logging
import multiprocessing
import os
import pickle
import sys
import threading
import time
import uuid
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path

from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.core.singleton import Singleton
from hydra.core.utils import JobReturn, configure_log, filter_overrides, run_job, setup_globals
from hydra.plugins.launcher import Launcher
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig, open_dict

log = logging.getLogger(__name__)

FORWARDED = ("IPP_SWEEP_PROGRESS", "IPP_PLUGINS")
"""Environment variables a job needs from the launching process (Dask workers are started on their own and
inherit nothing from it): the sweep's progress file (``ipp.sweep``) and the plug-in folders (``ipp.plugins``)."""
PATHS = ("results_dir", "cache_dir")  # where the trials write and cache: the same folder for every worker
EXIT_BAD_INPUT, EXIT_FAILED = 2, 1  # as ipp.sweep: bad input (nothing ran) | some job did not finish


@dataclass
class DaskLauncherConf:
    """``hydra.launcher`` of ``hydra/launcher=dask`` (conf/hydra/launcher/dask.yaml)."""

    _target_: str = "hydra_plugins.ipp_dask_launcher.dask_launcher.DaskLauncher"
    scheduler: str | None = None  # tcp://host:8786; None: Dask's own `scheduler-address` ($DASK_SCHEDULER_ADDRESS)
    connect_timeout_s: float = 30.0  # for the scheduler to answer and for its first worker to be there
    env: list[str] = field(default_factory=lambda: list(FORWARDED))  # copied from this process into every job


ConfigStore.instance().store(group="hydra/launcher", name="dask_distributed", node=DaskLauncherConf, provider="ipp")


_CHILDREN: dict = {}  # in a Dask worker: {"pool": the ProcessPoolExecutor of its jobs' child processes}
_LOCK = threading.Lock()
WATCH_S = 0.2  # s between a child's looks at its worker


class LaunchError(Exception):
    """A cluster that cannot run the sweep (no address, unreachable, no worker, a daemonic worker, other code): one
    line, exit 2."""


def apply_env(env: dict[str, str | None]) -> None:
    """Set this process's environment to ``env`` (name: value, None: unset): a variable unset in the launching
    process is unset here too, so a previous sweep's value, left in a long-lived worker, does not leak."""
    for name, value in env.items():
        if value is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = value


def run_on_worker(idx: int, overrides: Sequence[str], payload: bytes, env: dict[str, str | None]) -> bytes:
    """One Hydra job, run by a Dask worker in a child process of its own (:func:`run_job_here`), as the joblib
    launcher runs a job in a loky worker process. So process-wide state is the job's alone (Hydra's job config,
    the environment, BLAS limits, the global RNGs that ``ipp.guard`` checks: a worker's event loop thread draws
    from ``random``). One child per worker thread, spawned on the first job and reused; a child dies with its
    worker (:func:`_exit_with`); a child that dies fails its job (``BrokenProcessPool``) and is replaced. Returns
    the pickled JobReturn: only the launcher unpickles it (the worker lacks the jobs' environment, see below)."""
    with _LOCK:
        if "pool" not in _CHILDREN:
            from distributed import get_worker

            _CHILDREN["pool"] = ProcessPoolExecutor(max_workers=get_worker().state.nthreads,
                                                    mp_context=multiprocessing.get_context("spawn"),
                                                    initializer=_exit_with, initargs=(os.getpid(),))
        pool = _CHILDREN["pool"]
    try:
        return pool.submit(run_job_here, idx, list(overrides), payload, env).result()
    except BrokenProcessPool:
        with _LOCK:
            if _CHILDREN.get("pool") is pool:
                del _CHILDREN["pool"]
        raise


def run_job_here(idx: int, overrides: list[str], payload: bytes, env: dict[str, str | None]) -> bytes:
    """The job in this process, as the joblib launcher's worker runs it, after the launcher's ``env``
    (:func:`apply_env`). ``payload`` (:meth:`DaskLauncher.run`) is unpickled only after ``env`` is set: the
    composed config refers to schema classes made for the plug-in folders of ``IPP_PLUGINS`` (``ipp.schema``),
    which a fresh process makes on unpickling, from its environment. Returns the pickled JobReturn."""
    apply_env(env)
    hydra_context, config, task_function, singleton_state = pickle.loads(payload)
    setup_globals()
    Singleton.set_state(singleton_state)
    sweep_config = hydra_context.config_loader.load_sweep_config(config, overrides)
    with open_dict(sweep_config):
        sweep_config.hydra.job.id = f"{sweep_config.hydra.job.name}_{idx}"
        sweep_config.hydra.job.num = idx
    HydraConfig.instance().set_config(sweep_config)
    import cloudpickle  # a dependency of distributed (imported here: Hydra imports this module at every start)

    return cloudpickle.dumps(run_job(hydra_context=hydra_context, config=sweep_config, task_function=task_function,
                                     job_dir_key="hydra.sweep.dir", job_subdir_key="hydra.sweep.subdir"))


def _exit_with(worker: int) -> None:
    """In a child (the pool's initializer): exit at once when its Dask worker is gone. A SIGKILLed worker cannot
    stop its children, and an orphan would go on with a trial that the scheduler runs again elsewhere."""

    def watch() -> None:
        while os.getppid() == worker:
            time.sleep(WATCH_S)
        os._exit(EXIT_FAILED)

    threading.Thread(target=watch, name="ipp-exit-with-worker", daemon=True).start()


def show_progress(workers: int | None = None) -> None:
    """The sweep's progress line on the launching terminal (:func:`ipp.progress.show_progress`; the jobs print
    theirs in the workers' output), with ``workers`` jobs at a time for the ETA."""
    from ipp.progress import show_progress

    show_progress(workers)


def is_daemonic() -> bool:
    """Whether this process is daemonic (multiprocessing refuses children to those: a nanny's worker by default)."""
    return multiprocessing.current_process().daemon


def ipp_code_version() -> str:
    """The ipp code this process runs trials with (:func:`ipp.provenance.code_version`), to compare workers."""
    from ipp.provenance import code_version

    return code_version()


class DaskLauncher(Launcher):
    """Submits every job of the sweep to the scheduler at ``scheduler`` and waits for all of them."""

    def __init__(self, scheduler: str | None = None, connect_timeout_s: float = 30.0,
                 env: Sequence[str] = FORWARDED) -> None:
        self.scheduler, self.connect_timeout_s, self.env = scheduler, float(connect_timeout_s), list(env)
        self.config: DictConfig | None = None
        self.task_function: TaskFunction | None = None
        self.hydra_context: HydraContext | None = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction, config: DictConfig) -> None:
        self.config, self.task_function, self.hydra_context = config, task_function, hydra_context

    def launch(self, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> Sequence[JobReturn]:
        setup_globals()
        assert self.config is not None and self.task_function is not None and self.hydra_context is not None
        try:
            address = self.address()  # settings first: nothing is set up for a command that cannot run
            self.check_paths()
            configure_log(self.config.hydra.hydra_logging, self.config.hydra.verbose)
            Path(str(self.config.hydra.sweep.dir)).mkdir(parents=True, exist_ok=True)
            with self.connect(address) as client:
                log.info(f"Dask launcher: {len(job_overrides)} jobs on {address}")
                for idx, overrides in enumerate(job_overrides):
                    log.info(f"\t#{initial_job_idx + idx} : {' '.join(filter_overrides(overrides))}")
                return self.run(client, job_overrides, initial_job_idx)
        except LaunchError as error:
            print(f"error: {error}", file=sys.stderr, flush=True)
            raise SystemExit(EXIT_BAD_INPUT) from None

    def address(self) -> str:
        """``scheduler``, else Dask's ``scheduler-address`` setting (``$DASK_SCHEDULER_ADDRESS``); checks the
        settings (:class:`LaunchError`)."""
        import dask

        if not 0 < self.connect_timeout_s < float("inf"):
            raise LaunchError(f"hydra.launcher.connect_timeout_s={self.connect_timeout_s:g}, expected a positive "
                              "number of seconds")

        address = self.scheduler or dask.config.get("scheduler-address", None)
        if not address:
            raise LaunchError("hydra.launcher.scheduler=null and DASK_SCHEDULER_ADDRESS is unset, expected the "
                              "address of a running Dask scheduler, e.g. hydra.launcher.scheduler=tcp://head:8786")
        return str(address)

    def check_paths(self) -> None:
        """``results_dir`` and ``cache_dir`` (if set) must be absolute: a worker would resolve a relative path
        against its own working folder, on its own node (records scattered over the workers, never resumed)."""
        for key in PATHS:
            value = self.config.get(key)
            if value is not None and not Path(str(value)).is_absolute():
                raise LaunchError(f"{key}={value} is a relative path, expected an absolute path that every Dask "
                                  "worker sees (a worker resolves a relative one against its own working folder)")

    def connect(self, address: str):
        """A client of the scheduler at ``address`` with at least one worker, every worker running this
        process's ipp code (else :class:`LaunchError`)."""
        from distributed import Client

        try:
            client = Client(address, timeout=self.connect_timeout_s, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as error:
            raise LaunchError(f"hydra.launcher.scheduler={address}: no Dask scheduler answered "
                              f"({type(error).__name__}: {error})") from None
        try:
            self.check_workers(client, address)
        except BaseException:
            client.close()
            raise
        return client

    def check_workers(self, client, address: str) -> None:
        """Every worker present must be able to start child processes (not daemonic) and run this process's ipp
        code (trials record the code that ran them). A worker joining later is not checked."""
        try:
            client.wait_for_workers(1, timeout=self.connect_timeout_s)
        except TimeoutError:
            raise LaunchError(f"hydra.launcher.scheduler={address}: no Dask worker joined within "
                              f"{self.connect_timeout_s:g} s (hydra.launcher.connect_timeout_s)") from None
        daemonic = sorted(name for name, flag in client.run(is_daemonic).items() if flag)
        if daemonic:
            raise LaunchError(f"Dask worker {daemonic[0]} is a daemonic process (a nanny's default), which cannot "
                              "start the trials' child processes: start the workers with "
                              "DASK_DISTRIBUTED__WORKER__DAEMON=False (Dask's distributed.worker.daemon setting)")
        mine = ipp_code_version()
        other = {name: code for name, code in client.run(ipp_code_version).items() if code != mine}
        if other:
            name = sorted(other)[0]
            raise LaunchError(f"Dask worker {name} runs other ipp code ({other[name][:12]}) than this command "
                              f"({mine[:12]}): install the same ipp on every node")

    def run(self, client, job_overrides: Sequence[Sequence[str]], initial_job_idx: int) -> list[JobReturn]:
        """Submit one task per job, wait for all, and return their JobReturns; a job that never finished
        (its workers died, see the module's docstring) is reported in one line each after the others, exit 1."""
        import cloudpickle
        from distributed import as_completed

        env = {name: os.environ.get(name) for name in self.env}
        # pickled once for every job; cloudpickle: the task function is __main__'s under `python -m ipp.sweep`
        payload = cloudpickle.dumps((self.hydra_context, self.config, self.task_function, Singleton.get_state()))
        token = uuid.uuid4().hex[:8]
        show_progress(workers=sum(client.nthreads().values()))
        futures = [client.submit(run_on_worker, initial_job_idx + k, list(overrides), payload, env,
                                 key=f"ipp-job-{initial_job_idx + k}-{token}", pure=False, retries=0)
                   for k, overrides in enumerate(job_overrides)]
        index = {future.key: k for k, future in enumerate(futures)}
        returns, lost = {}, {}
        for future in as_completed(futures, loop=client.loop):  # every job to its end, lost ones included
            k = index[future.key]
            if future.status == "finished":
                returns[k] = pickle.loads(future.result())
            else:
                lost[k] = future.exception() if future.status == "error" else RuntimeError(future.status)
            # a result left on its worker would be computed again (the whole trial) if that worker died later
            future.release()
            show_progress()
        for k, error in sorted(lost.items()):
            print(f"[ipp] job #{initial_job_idx + k} ({' '.join(filter_overrides(job_overrides[k]))}) did not finish "
                  f"on the Dask cluster: {type(error).__name__}: {error}", file=sys.stderr, flush=True)
        if lost:
            print(f"[ipp] {len(lost)} of {len(futures)} jobs lost; the others are recorded: rerun the same command "
                  "to run the lost ones", file=sys.stderr, flush=True)
            raise SystemExit(EXIT_FAILED)
        return [returns[k] for k in range(len(futures))]
