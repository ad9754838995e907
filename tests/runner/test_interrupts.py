"""A Ctrl-C during in-process trials stops the run even where Python swallowed its KeyboardInterrupt (cpod_common.
runner.interrupts, and run_tasks in this process)."""

import os
import signal
import time

import pytest

from cpod_common.runner.evaluation import run_tasks
from cpod_common.runner.interrupts import StopRequests


class SwallowsOnCollect:
    """An object whose __del__ runs while the SIGINT lands: Python prints "Exception ignored" and goes on."""

    def __del__(self):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.05)  # the handler runs here, inside __del__


@pytest.fixture(autouse=True)
def ctrl_c_raises():
    """Python's own SIGINT handler for each test, even where the tests run with SIGINT ignored (a shell's
    background job inherits SIG_IGN, and Python then leaves it so)."""
    old = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, old)


def trial_where_ctrl_c_is_swallowed(x):
    SwallowsOnCollect()  # collected at once: its __del__ swallows the KeyboardInterrupt
    return x * 10


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the __del__'s, on purpose
def test_a_swallowed_ctrl_c_still_stops_the_run_after_the_trial_it_landed_in():
    seen = []
    with pytest.raises(KeyboardInterrupt):
        run_tasks([1, 2, 3], 1, fn=trial_where_ctrl_c_is_swallowed, on_result=lambda i, r: seen.append(r))
    assert seen == [10]  # the trial that was running reported; none after it ran
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # and Python's own handler is back


def test_without_a_ctrl_c_nothing_changes_and_a_plain_one_raises_at_once():
    assert run_tasks([1, 2], 1, fn=lambda x: x + 1) == [2, 3]
    with StopRequests() as stop:
        stop.check()  # none came
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(0.5)
        with pytest.raises(KeyboardInterrupt):
            stop.check()  # and it is remembered
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
