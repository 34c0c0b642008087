"""Independent stages of one experiment run side by side in worker processes (``--jobs N``).

An experiment's stages form a small graph, declared once by
:func:`wlst.selftrain.stages.build_graph`: the ROS and SN pre-trained detectors, the
source-trained autolabeler and the oracle need nothing but the data; every method needs the
pre-trainings it starts from. :func:`run_stages` runs that graph on ``jobs`` worker processes
(each with ``threads`` torch / wlst threads), always starting the ready stage with the longest
remaining path of estimated work (critical-path list scheduling,
:func:`wlst.selftrain.stages.priorities`); each worker rebuilds the same graph from the
config and runs the stage of the key it is given. On a 2-core CPU two one-thread
workers train 1.5x faster in total than one two-thread process (small convolutions do not
scale over two threads; measured in the README), which is what makes ``wlst demo`` fit its
half hour.

Every stage is resumable and works in the shared run directory (state updates are locked,
see :class:`~wlst.selftrain.run_dir.RunDir`), so a stage's results do not depend on the
process or the order it runs in: ``--jobs 2`` ends with the results of ``--jobs 1`` at the same
thread count (tested), and a killed run resumes with either. Workers are started with
``spawn`` and die with their parent (``PR_SET_PDEATHSIG`` on Linux), so ``kill -9`` of the
command leaves no orphan still writing into the run directory.

Not combined with ``torchrun`` (DDP already uses every process; ``jobs`` must be 1 there).
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import TYPE_CHECKING

from wlst.errors import ConfigError, WorkerDiedError

if TYPE_CHECKING:
    from wlst.selftrain.context import RunContext
    from wlst.selftrain.methods import ExperimentConfig

__all__ = ["auto_jobs", "jobs_for", "run_stages", "threads_per_job"]


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def auto_jobs() -> int:
    """The default ``--jobs``: 2 on a CPU-only machine with at least 2 cores and outside
    ``torchrun``, else 1 (one GPU is best used by one process at a time)."""
    if int(os.environ.get("WORLD_SIZE", "1")) > 1:
        return 1
    from wlst.train import distributed as D

    if D.default_device().type == "cuda":
        return 1
    return 2 if _cpus() >= 2 else 1


def threads_per_job(jobs: int) -> int:
    """Torch / wlst threads of each of ``jobs`` workers: the cores shared out evenly."""
    return max(1, _cpus() // max(1, jobs))


# ---------------------------------------------------------------------------------------- workers
def _die_with_parent() -> None:
    """Ask Linux to SIGKILL this process when its parent dies (no orphans after kill -9)."""
    if not sys.platform.startswith("linux"):  # pragma: no cover
        return
    try:
        import ctypes
        import signal

        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - best effort
        pass
    if os.getppid() == 1:  # the parent died before the request took effect
        os._exit(1)


def _worker_init(threads: int, root: str | None) -> None:
    _die_with_parent()
    from wlst.selftrain.services import setup_run_logging

    setup_run_logging(root)
    # tqdm's default lock is a multiprocessing semaphore; a worker terminated after another
    # stage failed cannot release it ("leaked semaphore" warning at exit). Workers draw no
    # bars, so a thread lock does.
    import threading

    from tqdm import tqdm as _tqdm

    _tqdm.set_lock(threading.RLock())
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "WLST_NUM_THREADS"):
        os.environ[var] = str(threads)
    import torch

    import wlst

    torch.set_num_threads(threads)
    wlst.set_num_threads(threads)


def _worker_run(cfg: ExperimentConfig, root: str, key: str) -> str:
    from wlst.selftrain.context import RunContext
    from wlst.selftrain.run_dir import RunDir
    from wlst.selftrain.stages import build_graph

    ctx = RunContext(cfg, RunDir(root), progress=False)
    try:
        stage = {s.key: s for s in build_graph(cfg)}[key]
        stage.run(ctx)
    finally:
        if ctx.tensorboard is not None:
            ctx.tensorboard.close()
    return key


def _terminate(pool: ProcessPoolExecutor) -> None:
    procs = list(getattr(pool, "_processes", {}).values() or ())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=10)


def run_stages(ctx: RunContext, jobs: int, threads: int | None = None, progress: bool = True) -> None:
    """Run every stage of :func:`~wlst.selftrain.stages.build_graph` on ``jobs`` worker
    processes of ``threads`` threads each (default: :func:`threads_per_job`). Returns when all
    are done; a failing stage stops the others (they resume with ``--resume``) and its
    exception is raised here.
    """
    import multiprocessing as mp

    from tqdm.auto import tqdm

    from wlst.selftrain.stages import Stage, build_graph, frame_counts, priorities

    if jobs < 1:
        raise ConfigError(f"jobs must be >= 1, got {jobs}")
    if ctx.dist.world_size > 1:
        raise ConfigError("--jobs > 1 cannot be combined with torchrun (every rank is already a worker); use --jobs 1")
    threads = threads or threads_per_job(jobs)
    stages = build_graph(ctx.cfg, frame_counts(ctx))
    prio = priorities(stages)
    total = sum(s.train_records for s in stages)
    ctx.info(f"[jobs] {len(stages)} stages on {jobs} worker processes x {threads} thread(s): "
             + ", ".join(s.key.split("/", 1)[1] for s in stages))

    def epochs_done() -> int:
        logged = ctx.run.logged_keys()
        return sum(min(s.train_records, sum(1 for k in logged if k.startswith(s.train_prefix)))
                   for s in stages if s.train_records)

    done: set[str] = set()
    pending = list(stages)
    running: dict[Future[str], Stage] = {}
    bar = tqdm(total=total, desc="stages", unit="epoch", disable=not progress)
    pool = ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                               initargs=(threads, str(ctx.run.root)))
    t0 = time.perf_counter()
    try:
        while pending or running:
            ready = sorted((s for s in pending if all(d in done for d in s.deps)), key=lambda s: -prio[s.key])
            for s in ready[: jobs - len(running)]:
                pending.remove(s)
                running[pool.submit(_worker_run, ctx.cfg, str(ctx.run.root), s.key)] = s
            if not running:  # pragma: no cover - build_graph only names existing stages
                raise ConfigError(f"stages {[s.key for s in pending]} wait on stages that are not planned")
            finished, _ = wait(running, timeout=2.0, return_when=FIRST_COMPLETED)
            for f in finished:
                s = running.pop(f)
                try:
                    f.result()
                except BrokenProcessPool:
                    lost = ", ".join(sorted({s.key, *(r.key for r in running.values())}))
                    ctx.info(f"[jobs] a worker process died while running {lost}; stopping the other workers")
                    raise WorkerDiedError(
                        f"a worker process died while running {lost} (killed, out of memory?); finished steps "
                        f"are kept: continue with --resume (--jobs 1 needs less memory)") from None
                except BaseException:
                    ctx.info(f"[jobs] stage {s.key} failed; stopping the other workers (resume with --resume)")
                    raise
                done.add(s.key)
                ctx.info(f"[jobs] {s.key} done ({time.perf_counter() - t0:.0f} s)")
            bar.n = min(total, epochs_done())
            bar.set_postfix_str(", ".join(s.key.split("/", 1)[1] for s in running.values()), refresh=False)
            bar.refresh()
        bar.n = total
        bar.refresh()
    except BaseException:
        _terminate(pool)
        raise
    finally:
        bar.close()
    pool.shutdown(wait=True)


def jobs_for(jobs: int | None) -> int:
    """``jobs`` resolved: None -> :func:`auto_jobs`."""
    if jobs is None:
        return auto_jobs()
    if jobs < 1:
        raise ConfigError(f"--jobs must be >= 1, got {jobs}")
    return jobs
