"""core.interrupt: a signal only asks; the run stops where it checks."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

import pytest

from multires_q.core import interrupt


@pytest.fixture(autouse=True)
def python_s_own_sigint_handler():
    """Python's default SIGINT handler, as an interactive start gives it: a process started in
    the background by a non-interactive shell begins with SIGINT ignored, and these tests are
    about restoring what was there."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_without_the_handlers_nothing_is_ever_requested():
    assert interrupt.requested() is None
    interrupt.check()  # a no-op
    with interrupt.phase("anything"):
        pass


def test_a_signal_inside_the_block_raises_only_at_the_next_check_naming_the_phase():
    with interrupt.stop_on_signals():
        with pytest.raises(interrupt.Interrupted) as info, interrupt.phase("learning level 2"):
            os.kill(os.getpid(), signal.SIGTERM)  # handled: no KeyboardInterrupt, no exit
            reached = True
            interrupt.check()
        assert reached
        assert (info.value.signum, info.value.phase) == (signal.SIGTERM, "learning level 2")
        assert interrupt.current_phase() == "starting"  # the phase ended with its block
    # Handlers and the request are gone with the block.
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
    assert interrupt.requested() is None


def test_phase_checks_on_entry_and_on_exit():
    with interrupt.stop_on_signals():
        interrupt.request(signal.SIGINT)
        with pytest.raises(interrupt.Interrupted) as info, interrupt.phase("the tables"):
            pytest.fail("the phase's body ran after a stop was requested")
        assert info.value.phase == "the tables"
    with interrupt.stop_on_signals():
        with pytest.raises(interrupt.Interrupted) as info, interrupt.phase("the figures"):
            interrupt.request(signal.SIGINT)  # during the phase, no check inside it
        assert info.value.phase == "the figures"


def test_off_the_main_thread_the_block_leaves_the_handlers_alone():
    seen = []

    def body():
        with interrupt.stop_on_signals():
            seen.append(signal.getsignal(signal.SIGINT))

    thread = threading.Thread(target=body)
    thread.start()
    thread.join()
    assert seen == [signal.default_int_handler]


def test_a_second_signal_ends_the_process_at_once_with_128_plus_the_signal():
    code = ("import os, signal, time\n"
            "from multires_q.core import interrupt\n"
            "with interrupt.stop_on_signals():\n"
            "    os.kill(os.getpid(), signal.SIGINT)\n"
            "    os.kill(os.getpid(), signal.SIGINT)\n"
            "    time.sleep(5)\n"
            "print('not reached')\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 130
    assert "not reached" not in proc.stdout and "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        "multires_q: SIGINT again: stopping now (finished levels' checkpoints are kept)"]
