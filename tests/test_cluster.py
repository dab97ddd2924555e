"""The sweep on a real Dask distributed cluster (``hydra/launcher=dask``, hydra_plugins/ipp_dask_launcher).

The slow tests start a scheduler and two one-thread workers on 127.0.0.1 as subprocesses (the ``dask scheduler`` /
``dask worker`` CLIs, ports chosen by the OS), run a smoke sweep through them, SIGKILL a worker while it runs a
trial (after at least one trial is written, before all are), and check that rerunning the same command completes
the sweep with records bit-equal to an uninterrupted run of the default joblib launcher. With Dask's defaults
the killed worker's trial runs again on the other worker and the first invocation completes by itself (the second
is a no-op); with ``allowed-failures`` 0 the first invocation exits 1 naming the lost jobs and the second runs
exactly the missing trials. The sweep includes the example's plug-in planner.

What is compared: every Parquet file under results_dir except ``_hydra/`` (Hydra's and the sweep's logs, with
timestamps), the trial files and every ``_aux/`` file, the same set of names; per file every column bit for bit
(numpy bytes, so NaN payloads and signed zeros count) except :data:`WALL_COLUMNS`, and the file's metadata except
:data:`WALL_META` (the trial's wall time and how the run went: its start, the command line that launched it,
its own overrides and its cache state; e4f944a, f77260a) and :data:`DIGEST` (a digest over that metadata, which
covers them). Both runs write to the same results_dir path (the reference is moved aside), so even the recorded
``results_dir`` is compared. Nothing else is excluded: code version, package versions, numeric environment and
config hash must be equal too.
"""

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import psutil  # a dependency of distributed
import pyarrow.parquet as pq
import pytest
from distributed import Client
from hydra import compose, initialize_config_module
from hydra.utils import instantiate

# Names are read from the module at call time: Hydra's plug-in scan executes the module again in place whenever
# Hydra starts, so a class imported by name before that is not the one the launcher raises.
from hydra_plugins.ipp_dask_launcher import dask_launcher as plugin
from ipp import plugins, progress

ROOT = Path(__file__).resolve().parents[1]
# 6 trials of a few seconds each: a built-in planner and the example's plug-in planner (examples/custom_planner,
# through IPP_PLUGINS), which reaches the workers only through the launcher (they are started without it)
SWEEP = ("experiment=smoke", "planner=coverage,nearest", "trials=3")
PLUGINS = ROOT / "examples" / "custom_planner"
TRIALS = 6
WALL_COLUMNS = ("plan_s", "learn_s")  # seconds the planner / the learner took: wall times
WALL_META = ("wall_s", "started_utc", "command", "job_overrides", "cache", "load")
"""Metadata of the run, not of the result: the reference ran uninterrupted from one command into a cold cache, the
resumed run from two commands into a warm one (ipp.trial records them, unhashed)."""
DIGEST = b"ipp_sha256"
NO_ADDRESS = "hydra.launcher.scheduler=null and DASK_SCHEDULER_ADDRESS is unset, expected the address of"
TIMEOUT = 900  # s for one sweep on a loaded 2-core machine


def composed(*overrides):
    with initialize_config_module(config_module="ipp.conf", version_base="1.3"):
        return compose(config_name="config", overrides=list(overrides), return_hydra_config=True)


# -- fast: the config and the launcher's checks ---------------------------------------------------------------


def test_dask_config_composes_into_the_plugin_with_the_environment_a_job_needs():
    launcher = composed("hydra/launcher=dask", "hydra.launcher.scheduler=tcp://head:8786").hydra.launcher
    assert launcher._target_ == "hydra_plugins.ipp_dask_launcher.dask_launcher.DaskLauncher"
    assert "n_jobs" not in launcher and launcher.connect_timeout_s == 30.0
    # the names ipp reads in a trial, from their own modules: a rename there must reach the workers too
    assert set(launcher.env) == {progress.PROGRESS_ENV, plugins.ENV}
    built = instantiate(launcher)
    assert type(built).__name__ == "DaskLauncher" and built.scheduler == "tcp://head:8786"


def test_a_regular_install_ships_the_plugin_and_its_config():
    """CI and users install a wheel, not this checkout: the plug-in package must be in it."""
    tomllib = pytest.importorskip("tomllib", reason="Python >= 3.11 reads pyproject.toml")
    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "hydra_plugins.ipp_dask_launcher" in setup["packages"]
    assert not (ROOT / "hydra_plugins" / "__init__.py").exists()  # Hydra's namespace, shared with other plug-ins


def test_the_address_comes_from_the_override_else_from_dask_config(monkeypatch):
    import dask

    with dask.config.set({"scheduler-address": None}):
        with pytest.raises(plugin.LaunchError, match="^" + re.escape(NO_ADDRESS)):
            plugin.DaskLauncher().address()
    with dask.config.set({"scheduler-address": "tcp://from-config:1"}):
        assert plugin.DaskLauncher().address() == "tcp://from-config:1"
        assert plugin.DaskLauncher(scheduler="tcp://given:2").address() == "tcp://given:2"
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://from-env:3")  # Dask's own variable, read by its config
    dask.config.refresh()
    try:
        assert plugin.DaskLauncher().address() == "tcp://from-env:3"
    finally:
        monkeypatch.delenv("DASK_SCHEDULER_ADDRESS")
        dask.config.refresh()


def test_bad_launcher_settings_end_the_command_in_one_line_with_status_2(tmp_path, capsys):
    import dask

    cfg = composed("hydra/launcher=dask", f"results_dir={tmp_path}")
    given = plugin.DaskLauncher(scheduler="tcp://head:8786")
    bad = ((plugin.DaskLauncher(connect_timeout_s=0), cfg, "hydra.launcher.connect_timeout_s=0, expected a positive"),
           (plugin.DaskLauncher(), cfg, NO_ADDRESS),
           (given, composed("hydra/launcher=dask", "results_dir=results"),
            "results_dir=results is a relative path, expected an absolute path that every Dask worker sees"),
           (given, composed("hydra/launcher=dask", f"results_dir={tmp_path}", "cache_dir=cache"),
            "cache_dir=cache is a relative path"))
    for launcher, config, expected in bad:
        launcher.setup(hydra_context=object(), task_function=print, config=config)
        with dask.config.set({"scheduler-address": None}), pytest.raises(SystemExit) as stop:
            launcher.launch([["trial=0"]], initial_job_idx=0)
        assert stop.value.code == 2
        err = capsys.readouterr().err.strip()
        assert err.startswith(f"error: {expected}") and "\n" not in err


def in_python(code: str) -> str:
    """``code`` run by a fresh Python with this checkout first on the path; its stdout. Dask clients and in-process
    clusters run here, not in the test process: a failed connection leaves an event-loop thread behind, and a
    thread that draws from ``random`` would make ipp.guard's check fail in a later test of the same process."""
    done = subprocess.run([sys.executable, "-c", code], env=child_env(), capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, said(done)
    return done.stdout


def test_no_scheduler_at_the_address_is_one_line(free_port):
    out = in_python(f"""
from hydra_plugins.ipp_dask_launcher import dask_launcher as plugin
try:
    plugin.DaskLauncher(connect_timeout_s=1).connect("tcp://127.0.0.1:{free_port}")
except plugin.LaunchError as error:
    print(error)
""")
    assert out.startswith(f"hydra.launcher.scheduler=tcp://127.0.0.1:{free_port}: no Dask scheduler answered (")
    assert out.count("\n") == 1


def test_workers_with_other_ipp_code_are_refused():
    """A worker with other ipp code would record results of another code version in the same folder."""
    out = in_python("""
import threading
import ipp.provenance
from distributed import LocalCluster
from hydra_plugins.ipp_dask_launcher import dask_launcher as plugin
with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
    plugin.DaskLauncher(connect_timeout_s=10).connect(cluster.scheduler_address).close()  # the same code
    # this command's ipp in the main thread, another one in the (in-process) worker's threads
    main = threading.main_thread()
    ipp.provenance.code_version = lambda: "a" * 64 if threading.current_thread() is main else "b" * 64
    try:
        plugin.DaskLauncher(connect_timeout_s=10).connect(cluster.scheduler_address)
    except plugin.LaunchError as error:
        print(error)
""")
    assert re.fullmatch(r"Dask worker \S+ runs other ipp code \(bbbbbbbbbbbb\) than this command \(aaaaaaaaaaaa\): "
                        r"install the same ipp on every node\n", out), out


def test_daemonic_workers_are_refused_in_one_line():
    """A nanny starts its worker as a daemonic process by default, and multiprocessing refuses children to those
    (the trials' child processes); Dask's distributed.worker.daemon=False makes them ordinary."""
    out = in_python("""
import dask
from distributed import LocalCluster
from hydra_plugins.ipp_dask_launcher import dask_launcher as plugin
for daemon in (True, False):
    with dask.config.set({"distributed.worker.daemon": daemon}):
        with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
            try:
                plugin.DaskLauncher(connect_timeout_s=60).connect(cluster.scheduler_address).close()
                print("accepted")
            except plugin.LaunchError as error:
                print(error)
""").splitlines()
    assert len(out) == 2 and out[1] == "accepted", out
    assert re.fullmatch(r"Dask worker \S+ is a daemonic process \(a nanny's default\), which cannot start the trials' "
                        r"child processes: start the workers with DASK_DISTRIBUTED__WORKER__DAEMON=False .*", out[0])


def test_a_job_gets_the_launchers_environment_and_nothing_left_from_another_sweep(monkeypatch):
    monkeypatch.setenv("IPP_TEST_LEFT_OVER", "from a previous sweep")
    monkeypatch.delenv("IPP_TEST_SET", raising=False)
    plugin.apply_env({"IPP_TEST_LEFT_OVER": None, "IPP_TEST_SET": "/shared/sweep/progress.json"})
    assert "IPP_TEST_LEFT_OVER" not in os.environ and os.environ["IPP_TEST_SET"] == "/shared/sweep/progress.json"
    monkeypatch.delenv("IPP_TEST_SET")


# -- slow: a real cluster, a killed worker, a resumed sweep ------------------------------------------------------


@pytest.fixture
def free_port():
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def child_env(sweep: bool = False, **extra) -> dict:
    """The environment of a subprocess: this checkout's code first (the workers must run what the sweep command
    runs; the launcher checks it); the example's plug-in folder for a sweep command only."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, (str(ROOT), os.environ.get("PYTHONPATH")))),
           **extra}
    env.pop(plugins.ENV, None)
    return {**env, plugins.ENV: str(PLUGINS)} if sweep else env


class Cluster:
    """A scheduler and ``workers`` one-thread workers without nannies (a killed worker stays dead) on 127.0.0.1,
    as subprocesses in their own sessions; :meth:`stop` kills every one of them."""

    def __init__(self, folder: Path, workers: int = 2, **scheduler_env):
        self.folder, self.processes, self.logs = folder, {}, {}
        folder.mkdir(parents=True)
        scheduler_file = folder / "scheduler.json"
        self.start("scheduler", ["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
                                 "--no-dashboard", "--scheduler-file", str(scheduler_file)], **scheduler_env)
        deadline = time.monotonic() + 120
        while not scheduler_file.exists() or not scheduler_file.read_text().strip():
            assert time.monotonic() < deadline, f"no scheduler after 120 s:\n{self.tail('scheduler')}"
            assert self.processes["scheduler"].poll() is None, f"scheduler died:\n{self.tail('scheduler')}"
            time.sleep(0.2)
        self.address = json.loads(scheduler_file.read_text())["address"]
        for k in range(workers):
            self.start(f"worker{k}", ["distributed.cli.dask_worker", self.address, "--nthreads", "1", "--no-nanny",
                                      "--no-dashboard", "--host", "127.0.0.1", "--name", f"worker{k}",
                                      "--local-directory", str(folder / f"worker{k}")])
        with self.client() as client:
            client.wait_for_workers(workers, timeout=120)

    def start(self, name: str, module_and_args: list[str], **env) -> None:
        self.logs[name] = self.folder / f"{name}.log"
        with open(self.logs[name], "w") as log:
            self.processes[name] = subprocess.Popen([sys.executable, "-m", *module_and_args], cwd=self.folder,
                                                    env=child_env(**env), stdout=log, stderr=subprocess.STDOUT,
                                                    start_new_session=True)

    def client(self) -> Client:
        return Client(self.address, timeout=60, set_as_default=False)

    def tail(self, name: str, characters: int = 3000) -> str:
        return self.logs[name].read_text()[-characters:] if self.logs[name].exists() else ""

    def stop(self) -> None:
        for process in self.processes.values():
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=30)


@pytest.fixture
def cluster_factory(tmp_path):
    started = []

    def make(**scheduler_env) -> Cluster:
        started.append(None)  # a placeholder first: a half-started cluster is stopped too
        try:
            started[-1] = Cluster(tmp_path / f"cluster{len(started)}", **scheduler_env)
        except BaseException:
            started.pop()
            raise
        return started[-1]

    yield make
    for cluster in started:
        cluster.stop()


def sweep_command(results: Path, cache: Path, *launcher: str) -> list[str]:
    return [sys.executable, "-m", "ipp.sweep", *launcher, *SWEEP, f"results_dir={results}", f"cache_dir={cache}"]


def run(command: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(command, cwd=cwd, env=child_env(sweep=True), capture_output=True, text=True,
                          timeout=TIMEOUT)


def said(done) -> str:
    return f"exit {done.returncode}\n--- stdout\n{done.stdout[-4000:]}\n--- stderr\n{done.stderr[-4000:]}"


def records(folder: Path) -> dict[str, tuple[dict, dict]]:
    """``{path under folder: (columns as bytes, metadata)}`` of every Parquet file outside ``_hydra/``, with the
    wall times left out (the module's docstring)."""
    found = {}
    for path in sorted(folder.rglob("*.parquet")):
        name = path.relative_to(folder).as_posix()
        if name.startswith("_hydra/"):
            continue
        table = pq.read_table(path)
        columns = {column: (str(table.schema.field(column).type), _bytes(table[column].to_numpy()))
                   for column in table.column_names if column not in WALL_COLUMNS}
        meta = {key: value for key, value in (table.schema.metadata or {}).items() if key != DIGEST}
        if b"ipp" in meta:
            meta[b"ipp"] = {k: v for k, v in json.loads(meta[b"ipp"]).items() if k not in WALL_META}
        found[name] = (columns, meta)
    return found


def _bytes(values: np.ndarray) -> bytes | list:
    return values.tobytes() if values.dtype != object else [repr(v) for v in values]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted run of the same sweep with the default joblib launcher (n_jobs=2), written to
    ``<work>/results`` and moved to ``<work>/reference``, so that the cluster's run writes to the same path."""
    work = tmp_path_factory.mktemp("cluster_reference")
    done = run(sweep_command(work / "results", work / "cache"), cwd=work)
    assert done.returncode == 0, said(done)
    assert f"{TRIALS} trials: {TRIALS} ran, 0 already complete, 0 failed" in done.stdout, said(done)
    (work / "results").rename(work / "reference")
    return work


def assert_gone(processes, timeout: float = 30) -> None:
    """Every process ended (a zombie counts: an orphan is reaped by whoever adopted it, maybe never)."""
    deadline = time.monotonic() + timeout
    for process in processes:
        while True:
            try:
                if process.status() == psutil.STATUS_ZOMBIE:
                    break
            except psutil.NoSuchProcess:
                break
            assert time.monotonic() < deadline, f"process {process.pid} outlived its Dask worker"
            time.sleep(0.1)


def kill_a_busy_worker(cluster: Cluster, sweep: subprocess.Popen, results: Path) -> tuple[str, int]:
    """Once at least one trial is written and before all are, SIGKILL a worker in the middle of a trial: its
    job started after the newest record was written (so that record is not its own, which a job writes at its
    very end); returns the worker's address and how many trials were written then."""

    def started(dask_worker) -> list[float]:  # in the worker (Client.run); nested, so it is pickled by value
        return [task.start_time for task in dask_worker.state.tasks.values() if task.state == "executing"]

    deadline = time.monotonic() + TIMEOUT
    with cluster.client() as client:
        while time.monotonic() < deadline:
            assert sweep.poll() is None, "the sweep ended before a worker could be killed"
            written = sorted(path.stat().st_mtime for path in results.glob("*.parquet"))
            busy = [address for address, times in client.run(started).items()
                    if written and any(start > written[-1] for start in times)]
            if busy:
                assert len(written) < TRIALS, "every trial was written before a worker could be killed"
                written = len(written)
                pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                (name,) = [name for name, process in cluster.processes.items() if process.pid == pid]
                children = psutil.Process(pid).children()  # the job's child process (ipp_dask_launcher)
                assert children, "the worker runs its job in no child process"
                os.kill(pid, signal.SIGKILL)
                cluster.processes[name].wait(timeout=30)
                assert_gone(children)  # the trial stops with its worker: no orphan finishes it
                return busy[0], written
            time.sleep(0.1)
    raise AssertionError("no trial written within the timeout")


def interrupted_then_resumed(cluster: Cluster, work: Path, results: Path, cache: Path):
    """The sweep through the cluster with a worker killed mid-sweep (first invocation), then the same command
    again (second invocation); returns both outcomes and the trials written by the first."""
    command = sweep_command(results, cache, "hydra/launcher=dask", f"hydra.launcher.scheduler={cluster.address}")
    with open(work / "first.out", "w") as out, open(work / "first.err", "w") as err:
        sweep = subprocess.Popen(command, cwd=work, env=child_env(sweep=True), stdout=out, stderr=err, text=True)
        try:
            victim, written = kill_a_busy_worker(cluster, sweep, results)
            sweep.wait(timeout=TIMEOUT)
        finally:
            if sweep.poll() is None:
                sweep.kill()
                sweep.wait()
    first = subprocess.CompletedProcess(command, sweep.returncode, (work / "first.out").read_text(),
                                        (work / "first.err").read_text())
    with cluster.client() as client:  # the scheduler lost the victim; the sweep ran on
        assert victim not in client.nthreads() and len(client.nthreads()) == 1
    assert 1 <= written < TRIALS
    return first, len(list(results.glob("*.parquet"))), run(command, cwd=work)


def assert_bit_equal_to(reference: Path, results: Path) -> None:
    expected, found = records(reference), records(results)
    assert sorted(found) == sorted(expected)
    assert sum(name.endswith(".parquet") and "/" not in name for name in found) == TRIALS
    for name in expected:
        assert found[name][1] == expected[name][1], f"{name}: metadata differs"
        assert found[name][0] == expected[name][0], f"{name}: columns differ"
    assert not (results / "_failed").exists() or not list((results / "_failed").iterdir())
    assert not list(results.rglob(".*.tmp")), "temporaries left after the resumed sweep"


@pytest.mark.slow  # about 3-4 minutes on a loaded 2-core machine (two sweeps, a reference run, a cluster)
def test_a_killed_worker_is_rescheduled_and_a_rerun_is_a_no_op_with_the_same_records(reference, cluster_factory):
    """Dask's default (``allowed-failures`` 3): the killed worker's trial runs again on the other worker, so the
    first invocation completes by itself (exit 0, every trial); the second finds every trial complete."""
    cluster = cluster_factory()
    work = reference
    shutil.rmtree(work / "cache")  # the cluster's run starts from an empty cache too
    first, recorded, second = interrupted_then_resumed(cluster, work, work / "results", work / "cache")
    assert first.returncode == 0, said(first) + cluster.tail("scheduler")
    assert f"[ipp] sweep of {TRIALS} trials on dask (DaskLauncher)" in first.stdout, said(first)
    # every job counted by its own trial (so the progress file reached the workers); a job whose result was lost
    # with the killed worker before the launcher fetched it (a few ms at its end) runs again and is counted again
    total, ran, complete = map(int, re.search(r"\[ipp\] (\d+) trials: (\d+) ran, (\d+) already complete, 0 failed",
                                              first.stdout).groups())
    assert ran + complete == total and TRIALS <= total <= TRIALS + 1 and ran >= TRIALS - 1, said(first)
    assert recorded == TRIALS
    # the launching terminal shows the progress, its ETA dividing by the two workers there were at the start
    assert re.search(rf"\[ipp\] {total}/{TRIALS} trials done, 0 failed, .*ETA", first.stdout), said(first)
    progress_file = sorted((work / "results" / "_hydra").glob("*/progress.json"))[0]
    assert json.loads(progress_file.read_text())["workers"] == 2
    assert second.returncode == 0, said(second)
    assert f"{TRIALS} trials: 0 ran, {TRIALS} already complete, 0 failed" in second.stdout, said(second)
    assert_bit_equal_to(work / "reference", work / "results")


@pytest.mark.slow  # about 3 minutes
def test_a_trial_lost_with_its_worker_fails_the_first_run_and_the_rerun_completes_it(reference, cluster_factory):
    """With ``allowed-failures`` 0 the scheduler gives up a killed worker's jobs at once (KilledWorker): the first
    invocation still waits for every other job, names each lost one in one line and exits 1; the second
    invocation runs exactly the trials that are missing."""
    cluster = cluster_factory(DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES="0")
    work = reference
    results = work / "results"
    if results.exists():
        shutil.rmtree(results)
    first, recorded, second = interrupted_then_resumed(cluster, work, results, work / "cache")
    assert first.returncode == 1, said(first)
    lost = [line for line in first.stderr.splitlines() if " did not finish on the Dask cluster: KilledWorker" in line]
    assert lost and f"[ipp] {len(lost)} of {TRIALS} jobs lost; the others are recorded" in first.stderr, said(first)
    # the killed worker's running job and the one queued behind it are lost; a job killed after its record was
    # renamed into place (a few ms at its end) is lost but recorded, so the missing trials are at most the lost ones
    missing = TRIALS - recorded
    assert 1 <= missing <= len(lost), said(first)
    assert second.returncode == 0, said(second)
    assert f"{TRIALS} trials: {missing} ran, {recorded} already complete, 0 failed" in second.stdout, said(second)
    assert_bit_equal_to(work / "reference", results)
