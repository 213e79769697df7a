"""A process interrupted with a real Ctrl-C twice while it builds and compiles, and what it
printed: for the tests of every entry point's stop (``edocs_jax.stopping``)."""

import signal
import subprocess
import time
from pathlib import Path


def ctrl_c_twice(argv: list[str], env: dict[str, str], cwd: Path, after_s: float,
                 after_line: str | None = None) -> tuple[int, str, float]:
    """Starts ``argv``, sends it SIGINT ``after_s`` seconds in (with ``after_line``: that many
    seconds after it first printed a line starting so, on a machine of any speed) and again 0.3 s
    later; returns its exit status, its stderr and the seconds from the first SIGINT to its exit."""
    env = {**env, "PYTHONUNBUFFERED": "1"} if after_line is not None else env
    child = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=cwd)
    try:
        if after_line is not None:
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline:
                line = child.stdout.readline()
                if not line or line.startswith(after_line):
                    break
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
