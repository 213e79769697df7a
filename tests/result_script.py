"""Running a script in a fresh Python and reading back the one result it prints, for the tests
whose settings must be fixed before JAX starts (forced devices, the user's XLA flags)."""

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

MARK = "RESULT "  # the script prints its result as one line: MARK + JSON


def run_result_script(script: str, args: list[str], env: dict[str, str], cwd: Path, timeout: float) -> Any:
    """The JSON the script printed last behind :data:`MARK`; fails the test with its stderr
    if it exited non-zero or printed none."""
    proc = subprocess.run([sys.executable, "-c", script, *args], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)
    lines = [line for line in proc.stdout.splitlines() if line.startswith(MARK)]
    assert proc.returncode == 0 and lines, proc.stderr[-4000:]
    return json.loads(lines[-1][len(MARK):])
