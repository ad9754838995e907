"""Trials on a Dask cluster (``cpod sweep --scheduler tcp://HOST:8786``): the optional extra ``cpod[dask]``.

Each trial is one Dask task, independent of every other, and its result streams back as it finishes, to be
written at once by the caller. When a worker is lost, the scheduler runs the tasks it held again on the
others (Dask's own bookkeeping: a task that has brought down ``distributed.scheduler.allowed-failures``
workers in turn fails as KilledWorker); a task that raises is retried ``retries`` times. So a lost worker
costs its tasks only, and results are the same, because a trial depends only on its arguments.

The workers run the function by reference (it is pickled by module and name), so every worker host needs the
same cpod installed: :func:`run_on_cluster` compares each worker's versions with this process's first.
"""

from __future__ import annotations

from typing import Callable

from .evaluation import EvalError

CONNECT_TIMEOUT_S = 10.0  # a scheduler that has not answered by then is refused [s]
RETRIES = 2  # a task that raised is run again this many times before the sweep fails


def _distributed():
    try:
        import distributed
    except ImportError:
        raise EvalError("--scheduler needs dask.distributed, which is not installed: "
                        "pip install 'cpod[dask]'") from None
    return distributed


def check_workers(client) -> int:
    """The number of workers; EvalError naming a worker that runs other versions of cpod or its parts."""
    from .versions import version_line

    mine = version_line()
    theirs = client.run(version_line)
    for worker, line in sorted(theirs.items()):
        if line != mine:
            raise EvalError(f"--scheduler: worker {worker} runs {line}, this client {mine}: install the same "
                            f"cpod on every worker")
    return len(theirs)


def connect(address: str):
    """A client of the scheduler at ``address`` whose workers run this cpod; EvalError (one line) if there is none."""
    distributed = _distributed()
    try:
        client = distributed.Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as e:
        raise EvalError(f"--scheduler {address}: cannot connect: {' '.join(str(e).split()) or type(e).__name__}") from None
    try:
        check_workers(client)
    except BaseException:
        client.close()
        raise
    return client


def run_on_cluster(client, tasks: list, fn: Callable, on_result: Callable[[int, object], None],
                   on_done: Callable[[], None] = lambda: None, retries: int = RETRIES) -> None:
    """``fn`` of every task on the cluster of ``client`` (:func:`connect`); ``on_result(i, result)`` as each
    result comes back (in the order they finish), then ``on_done``. Raises EvalError (one line)."""
    distributed = _distributed()
    with client:
        # pure=False: every task gets a key of its own from Dask, apart from any other client's on the cluster
        futures = {client.submit(fn, t, pure=False, retries=retries): i
                   for i, t in enumerate(tasks)}
        try:
            for future in distributed.as_completed(list(futures), loop=client.loop):
                i = futures[future]
                try:
                    result = future.result()
                except distributed.KilledWorker as e:
                    raise EvalError(f"trial task {i} brought down one worker after another ({e})") from None
                except EvalError:
                    raise
                except Exception as e:  # the scheduler lost, a task cancelled
                    raise EvalError(f"trial task {i} failed on the cluster: {type(e).__name__}: {e}") from None
                future.release()
                on_result(i, result)
                on_done()
        except BaseException:
            client.cancel(list(futures))
            raise
