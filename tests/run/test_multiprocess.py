"""One run over several processes (``edocs_jax.distributed``), on the CPU.

JAX's CPU backend runs a multi-process program with gloo collectives; two processes of two
forced host devices each make the four global devices of a one-process run with four devices,
so the two runs must agree (within float tolerance: the sums over the batch may be added in
another order). Every process is a fresh Python started here and ended by the test.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from edocs_jax import distributed

ROOT = Path(__file__).resolve().parents[2]
MARK = "RESULT "

TINY = dict(env="point_maze", num_pairs=4, num_selected=2, archive_size=6, novelty_k=2, episode_length=10,
            hidden_sizes=(8,), num_generations=16, generations_per_iteration=2, log_every=2, quiet=True)

# One run of TINY (with the overrides in argv[2], JSON) whose folders are in argv[1]; it prints
# its result. Process i writes its metrics to m<i>.jsonl, so that a file of process 1 shows.
SCRIPT = textwrap.dedent(
    """
    import json, os, sys
    import numpy as np
    import edocs_jax
    from edocs_jax import Config
    folder, fields = sys.argv[1], json.loads(sys.argv[2])
    fields["hidden_sizes"] = tuple(fields["hidden_sizes"])
    me = os.environ.get("JAX_PROCESS_ID", "solo")
    config = Config(**fields, checkpoint_dir=f"{folder}/checkpoints", metrics_path=f"{folder}/m{me}.jsonl")
    result = edocs_jax.train(config, resume="auto")
    archive = result.archive
    print("RESULT " + json.dumps({
        "params": np.asarray(archive.params).tolist(), "rewards": np.asarray(archive.rewards).tolist(),
        "valid": np.asarray(archive.valid).tolist(), "best_reward": np.asarray(result.metrics["best_reward"]).tolist(),
        "resumed_from": result.resumed_from,
    }), flush=True)
    """
)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def environment(devices: int, process: int | None = None, port: int | None = None, **extra: str) -> dict[str, str]:
    env = {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONPATH": str(ROOT),
           "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}", **extra}
    for name in ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID", "EDOCS_DISTRIBUTED"):
        env.pop(name, None)
    if process is not None:
        env.update(JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES="2", JAX_PROCESS_ID=str(process))
    return env


def start(folder: Path, env: dict[str, str], fields: dict) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", SCRIPT, str(folder), json.dumps(fields)], env=env, cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def result_of(proc: subprocess.Popen, timeout: float) -> dict:
    out, err = proc.communicate(timeout=timeout)
    lines = [line for line in out.splitlines() if line.startswith(MARK)]
    assert proc.returncode == 0 and lines, err[-4000:]
    return json.loads(lines[-1][len(MARK):])


def run_two_processes(folder: Path, fields: dict, timeout: float = 400, **extra: str) -> list[dict]:
    port = free_port()
    procs = [start(folder, environment(2, i, port, **extra), fields) for i in (0, 1)]
    try:
        return [result_of(p, timeout) for p in procs]
    finally:
        for p in procs:
            p.kill()
            p.wait()


def assert_same_run(a: dict, b: dict) -> None:
    assert a["valid"] == b["valid"]
    for name in ("params", "rewards", "best_reward"):
        np.testing.assert_allclose(np.asarray(a[name]), np.asarray(b[name]), rtol=1e-4, atol=1e-5, err_msg=name)


@pytest.fixture(scope="module")
def four_devices_one_process(tmp_path_factory) -> dict:
    folder = tmp_path_factory.mktemp("one_process")
    proc = start(folder, environment(4), {**TINY, "devices": 4})
    try:
        return result_of(proc, 400)
    finally:
        proc.kill()
        proc.wait()


# -- the settings, in this process ------------------------------------------------------------


def test_settings_come_from_the_environment():
    settings = distributed.Distributed.from_environ({"JAX_COORDINATOR_ADDRESS": "10.0.0.1:1234",
                                                     "JAX_NUM_PROCESSES": "4", "JAX_PROCESS_ID": "3",
                                                     "EDOCS_HEARTBEAT_S": "7"})
    assert settings == distributed.Distributed("10.0.0.1:1234", 4, 3, timeout_s=300, heartbeat_s=7)
    assert distributed.Distributed.from_environ({}) == distributed.Distributed()


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (distributed.Distributed("h:1", 2, 2), r"process id = 2 is invalid: must be 0 or more and below the number of "
                                               r"processes \(2\)"),
        (distributed.Distributed("h:1", 2, -1), "process id = -1 is invalid"),
        (distributed.Distributed("h:1", 0, 0), "number of processes = 0 is invalid"),
        (distributed.Distributed("host-without-port", 2, 0), "coordinator address = 'host-without-port' is invalid"),
        (distributed.Distributed("h:1", 2, 0, timeout_s=0), "timeout_s = 0 is invalid"),
    ],
)
def test_bad_settings_are_one_line_each(settings, message):
    with pytest.raises(ValueError, match=message):
        distributed.initialize_distributed(settings=settings)


def test_a_coordinator_that_cannot_be_reached_is_one_line_after_the_timeout(tmp_path):
    script = "import edocs_jax.distributed as d; d.initialize_distributed()"
    env = environment(1, process=1, port=free_port(), EDOCS_DISTRIBUTED_TIMEOUT_S="3")
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", script], env=env, cwd=ROOT, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode != 0 and time.monotonic() - started < 60
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("RuntimeError: process 1 could not join the run of 2 processes at 127.0.0.1:")
    assert "within 3 s" in last


# -- two processes of two devices = one process of four ---------------------------------------


@pytest.mark.slow  # CI runs it (.ci/run): two processes compiling take a worker for about a minute
def test_two_processes_of_two_devices_equal_one_process_of_four(four_devices_one_process, tmp_path):
    results = run_two_processes(tmp_path, {**TINY, "devices": None})
    for result in results:
        assert_same_run(result, four_devices_one_process)
    # Only process 0 writes the metrics; both took part in the checkpoints.
    iterations = len(four_devices_one_process["best_reward"])
    assert len((tmp_path / "m0.jsonl").read_text().splitlines()) == iterations
    assert not (tmp_path / "m1.jsonl").exists()
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir() if p.name.isdigit())[-1] == str(iterations)


@pytest.mark.slow  # CI runs it (.ci/run)
def test_a_process_that_dies_ends_the_run_on_the_other_and_a_restart_resumes(four_devices_one_process, tmp_path):
    longer = {**TINY, "num_generations": 120, "devices": None, "checkpoint_every": 2}
    port = free_port()
    procs = [start(tmp_path, environment(2, i, port, EDOCS_HEARTBEAT_S="5"), longer) for i in (0, 1)]
    try:
        deadline = time.monotonic() + 300
        while not any(p.name.isdigit() for p in (tmp_path / "checkpoints").glob("*")) and time.monotonic() < deadline:
            assert procs[0].poll() is None and procs[1].poll() is None
            time.sleep(0.2)
        procs[1].kill()
        killed = time.monotonic()
        procs[0].wait(timeout=120)  # ends, instead of waiting for process 1 forever
        assert procs[0].returncode != 0 and time.monotonic() - killed < 120
    finally:
        for p in procs:
            p.kill()
            p.wait()
    saved = sorted(int(p.name) for p in (tmp_path / "checkpoints").iterdir() if p.name.isdigit())
    assert saved and saved[-1] < 30
    resumed = run_two_processes(tmp_path, longer)
    assert all(r["resumed_from"] == saved[-1] for r in resumed)
    # The run through, as one process of the same four devices (which two processes of two
    # equal: test_two_processes_of_two_devices_equal_one_process_of_four).
    (tmp_path / "whole").mkdir()
    proc = start(tmp_path / "whole", environment(4), longer)
    try:
        uninterrupted = result_of(proc, 400)
    finally:
        proc.kill()
        proc.wait()
    for result in resumed:
        assert_same_run(result, uninterrupted)


def test_the_command_line_names_a_bad_process_setting_in_one_line():
    flags = ["--coordinator-address", "127.0.0.1:1", "--num-processes", "2", "--process-id", "5", "--quiet"]
    proc = subprocess.run([sys.executable, "-m", "edocs_jax", *flags], env=environment(1), cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    said = " ".join(proc.stderr.replace("│", " ").split())  # the error box, unwrapped
    assert "the process id = 5 is invalid: must be 0 or more and below the number of processes (2)" in said
    assert "Traceback" not in proc.stderr
