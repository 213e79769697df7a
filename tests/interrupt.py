"""A process interrupted with a real Ctrl-C twice while it builds and compiles, and what it
printed: for the tests of every entry point's stop (``edocs_jax.stopping``)."""

import signal
import subprocess
import time
from pathlib import Path


def ctrl_c_twice(argv: list[str], env: dict[str, str], cwd: Path, after_s: float) -> tuple[int, str, float]:
    """Starts ``argv``, sends it SIGINT ``after_s`` seconds in and again 0.3 s later; returns its
    exit status, its stderr and the seconds from the first SIGINT to its exit."""
    child = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd)
    try:
        time.sleep(after_s)
        assert child.poll() is None, "ended before the Ctrl-C"
        child.send_signal(signal.SIGINT)
        sent = time.monotonic()
        time.sleep(0.3)
        child.send_signal(signal.SIGINT)
        _, err = child.communicate(timeout=60)
        return child.returncode, err, time.monotonic() - sent
    finally:
        if child.poll() is None:
            child.kill()


def assert_one_clean_stop(code: int, err: str, took: float) -> str:
    """Exit 130 within 3 s, no traceback nor abort, one ``Stopped by SIGINT`` line: returned."""
    assert code == 130, err[-2000:]
    assert "Traceback" not in err and "terminate called" not in err and "FATAL" not in err, err[-2000:]
    stops = [line for line in err.splitlines() if line.startswith("Stopped by")]
    assert len(stops) == 1 and stops[0].startswith("Stopped by SIGINT"), err[-2000:]
    assert took < 3.0, f"{took:.1f} s from Ctrl-C to exit"
    return stops[0]
