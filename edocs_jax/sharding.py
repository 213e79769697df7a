"""Several devices: the perturbation rollouts sharded over a device mesh.

Users outgrow one accelerator when n, K or the episode length grow. Each ES generation
rolls out a flat batch of K·2n perturbed policies (:func:`edocs_jax.loop.reproduce`);
with ``Config.devices`` > 1 that batch axis is sharded over a one-axis
:class:`jax.sharding.Mesh` (axis ``"batch"``) by :func:`jax.lax.with_sharding_constraint`,
and XLA's SPMD partitioner compiles one program that every device runs on its slice.
There is no communication layer of our own: the collectives are the ones XLA inserts.

What lives where:

- replicated on every device: the archive, the bandit, the selection, the algorithm's
  state, the parents' parameters and optimiser states, the observation statistics. Every
  device runs selection, the ES update, the offspring's evaluation and the archive update
  itself, on identical inputs, so they stay identical without being sent anywhere.
- sharded: the perturbation batch. Each device regenerates the (K, n, P) noise from the
  generation's key (the noise is constrained to be replicated, so no device receives
  another's noise), builds the perturbed parameter vectors of its own slice of the batch,
  and rolls them out with its slice of the episode keys.
- what crosses devices, per generation: the K·2n returns and behaviour descriptors (an
  all-gather, so that every device ranks all of them and computes the same gradient from
  its own copy of the noise), and the observation statistics' sums, step and non-finite
  counts (all-reduces of a few numbers). Never a perturbed parameter vector, never the
  noise, never a gradient. ``tests/test_sharding.py`` checks this on the compiled program.

``Config.devices``: None uses every visible device (``jax.device_count()``); 1 is the
single-device program with no sharding code in it at all (the default on a machine with
one device); any count must divide the batch K·2n (``num_parents · 2 · num_pairs``;
:func:`make_mesh` names the valid values otherwise). A sharded run equals the one-device
run up to floating-point reassociation (the observation sums are added in a different
order), so archives agree within float tolerance, not bit for bit. ``devices`` may differ
between a checkpoint and the run that resumes it.

Vmapped seeds (:func:`edocs_jax.train_seeds`) keep the seed axis unsharded and
shard each seed's K·2n axis the same way.

Several processes
-----------------

One process per host (or per GPU), every process running the same command on the same
config. The command line's ``--coordinator-address``, ``--num-processes`` and
``--process-id`` (:class:`Distributed`, given to :func:`initialize_distributed`), or
``EDOCS_DISTRIBUTED=1`` in the environment, make the run call
:func:`jax.distributed.initialize` before it touches a device (``train.build`` calls
:func:`initialize_distributed` first). Under Slurm (``srun``), Open MPI (``mpirun``) or on
Cloud TPU JAX finds the coordinator, process count and process id itself. Elsewhere give
them as flags or in the environment::

    # on every host; process 0's address is the coordinator
    export EDOCS_DISTRIBUTED=1
    export JAX_COORDINATOR_ADDRESS=host0.example.org:12345
    export JAX_NUM_PROCESSES=2
    export JAX_PROCESS_ID=0            # 1 on the second host, ...
    python -m edocs_jax --env antwall --devices 16 --results-dir results

(setting ``JAX_COORDINATOR_ADDRESS`` alone also turns it on; ``EDOCS_DISTRIBUTED=0``
turns it off). ``jax.device_count()`` is then the number of devices of all processes, and
the mesh spans all of them: ``devices`` must be None or that global count, since every
process must hold a part of the mesh. The loop state is placed replicated on the global
mesh (:func:`place`, from each process's own copy, which is identical because every
process runs the same seeded warm-up), and the metrics and archive come back to every
process. On the CPU the collectives go through gloo (JAX's CPU backend needs it for more
than one process), which is how the tests run two processes of two devices each.

Only process 0 writes the run's files (:func:`is_writer`: results, JSONL, TensorBoard,
plots, progress); every process takes part in saving checkpoints, as orbax's
multi-process protocol asks. Give the results and checkpoint folders a filesystem that
every process sees. A process that cannot reach the coordinator says so in one line after
``Distributed.timeout_s``; a process that dies is noticed by the others within
``Distributed.heartbeat_s`` (``EDOCS_HEARTBEAT_S``), whose JAX runtime then ends them, so
no process waits forever in a collective, and the same commands with ``resume="auto"``
(``--auto-resume``) continue from the last checkpoint.
"""

from __future__ import annotations

import dataclasses
import os
import socket
import time
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from edocs_jax import es

BATCH_AXIS = "batch"
"""Name of the mesh axis over which the perturbation batch is split."""

_TRUE = ("1", "true", "yes", "on")
_FALSE = ("0", "false", "no", "off")


# -- several hosts ----------------------------------------------------------------------------


def distributed_requested(environ: dict[str, str] | None = None) -> bool:
    """Whether the environment asks for a multi-process run.

    ``EDOCS_DISTRIBUTED`` decides when set (1/true/yes/on or 0/false/no/off); otherwise a
    set ``JAX_COORDINATOR_ADDRESS`` asks for it.
    """
    environ = os.environ if environ is None else environ
    flag = environ.get("EDOCS_DISTRIBUTED", "").strip().lower()
    if flag in _TRUE:
        return True
    if flag in _FALSE:
        return False
    if flag:
        raise ValueError(f"EDOCS_DISTRIBUTED = {flag!r} is invalid: must be one of {_TRUE + _FALSE}")
    return bool(environ.get("JAX_COORDINATOR_ADDRESS"))


def _env_int(environ: dict[str, str], name: str) -> int | None:
    value = environ.get(name)
    if value is None or value == "":
        return None
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"{name} = {value!r} is invalid: must be an integer") from None


@dataclasses.dataclass(frozen=True)
class Distributed:
    """The settings of a multi-process run, as :func:`jax.distributed.initialize` takes them.

    ``coordinator_address`` (host:port of process 0), ``num_processes`` and ``process_id``:
    None where JAX should detect them (Slurm, Open MPI, Cloud TPU). ``timeout_s``: how long
    a process waits for all the others to join (an unreachable coordinator is an error
    after it). ``heartbeat_s``: how long the processes go on without hearing from one of
    them; a process that died then ends the run on every other one, which exits with an
    error instead of waiting forever in a collective (its last checkpoint stays whole).
    """

    coordinator_address: str | None = None
    num_processes: int | None = None
    process_id: int | None = None
    timeout_s: int = 300
    heartbeat_s: int = 60

    @classmethod
    def from_environ(cls, environ: dict[str, str] | None = None) -> Distributed:
        """The settings named by ``JAX_COORDINATOR_ADDRESS``, ``JAX_NUM_PROCESSES``,
        ``JAX_PROCESS_ID``, ``EDOCS_DISTRIBUTED_TIMEOUT_S`` and ``EDOCS_HEARTBEAT_S``."""
        environ = os.environ if environ is None else environ
        timeout = _env_int(environ, "EDOCS_DISTRIBUTED_TIMEOUT_S")
        heartbeat = _env_int(environ, "EDOCS_HEARTBEAT_S")
        return cls(
            coordinator_address=environ.get("JAX_COORDINATOR_ADDRESS") or None,
            num_processes=_env_int(environ, "JAX_NUM_PROCESSES"),
            process_id=_env_int(environ, "JAX_PROCESS_ID"),
            timeout_s=cls.timeout_s if timeout is None else timeout,
            heartbeat_s=cls.heartbeat_s if heartbeat is None else heartbeat,
        )

    def check(self) -> None:
        """``ValueError`` naming the setting that is wrong and what would be valid."""
        if self.num_processes is not None and self.num_processes < 1:
            raise ValueError(f"the number of processes = {self.num_processes} is invalid: at least 1")
        if self.process_id is not None:
            top = "" if self.num_processes is None else f" and below the number of processes ({self.num_processes})"
            if self.process_id < 0 or (self.num_processes is not None and self.process_id >= self.num_processes):
                raise ValueError(f"the process id = {self.process_id} is invalid: must be 0 or more{top}")
        if self.coordinator_address is not None:
            host, _, port = self.coordinator_address.rpartition(":")
            if not host or not port.isdigit():
                raise ValueError(
                    f"the coordinator address = {self.coordinator_address!r} is invalid: must be host:port "
                    "(process 0's host, e.g. 10.0.0.1:12345)"
                )
        for name in ("timeout_s", "heartbeat_s"):
            if getattr(self, name) < 1:
                raise ValueError(f"Distributed.{name} = {getattr(self, name)} is invalid: at least 1 second")


def initialize_distributed(
    environ: dict[str, str] | None = None, settings: Distributed | None = None
) -> bool:
    """Calls :func:`jax.distributed.initialize` once, if asked for.

    ``settings`` asks for it explicitly (the command line's ``--coordinator-address``,
    ``--num-processes``, ``--process-id``; or the Python API's, before ``train``); without
    them, :func:`distributed_requested` decides from the environment and
    :meth:`Distributed.from_environ` gives the settings. JAX detects whatever is left
    (Slurm, Open MPI, Cloud TPU). Must run before any JAX computation (``train.build``
    calls it first). On the CPU the processes' collectives go through gloo, which JAX's
    CPU backend needs for more than one process. Returns whether this process is part of
    a multi-process run. Bad settings, and a coordinator that cannot be reached within
    ``timeout_s``, are a ``ValueError`` or ``RuntimeError`` of one line.
    """
    if jax.distributed.is_initialized():
        return True
    if settings is None:
        environ = os.environ if environ is None else environ
        if not distributed_requested(environ):
            return False
        settings = Distributed.from_environ(environ)
    settings.check()
    if settings.process_id not in (None, 0) and settings.coordinator_address is not None:
        # JAX's client ends the process (a fatal log, no exception) when it cannot register
        # with the coordinator in time: reach it first, and say so in one line if it can't be.
        _wait_for_coordinator(settings)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(
            coordinator_address=settings.coordinator_address,
            num_processes=settings.num_processes,
            process_id=settings.process_id,
            initialization_timeout=settings.timeout_s,
            heartbeat_timeout_seconds=settings.heartbeat_s,
        )
    except ValueError as error:  # JAX could not find or detect a setting
        raise ValueError(
            f"a multi-process run needs the coordinator address, the number of processes and this process's id "
            f"(JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID, or Slurm/Open MPI to detect them): {error}"
        ) from None
    except Exception as error:  # the coordination service's own errors (jaxlib's, not a public type)
        first = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise RuntimeError(
            f"process {settings.process_id} could not join the run of {settings.num_processes} processes at "
            f"{settings.coordinator_address} within {settings.timeout_s} s: is process 0 running there, and "
            f"every process started? ({first})"
        ) from None
    return True


def _wait_for_coordinator(settings: Distributed) -> None:
    """Returns once process 0's coordinator accepts a TCP connection; ``RuntimeError`` after
    ``settings.timeout_s`` without one."""
    host, _, port = settings.coordinator_address.rpartition(":")
    host = host.strip("[]")
    deadline = time.monotonic() + settings.timeout_s
    while True:
        try:
            with socket.create_connection((host, int(port)), timeout=min(5.0, settings.timeout_s)):
                return
        except OSError as error:
            if time.monotonic() >= deadline:
                raise RuntimeError(
                    f"process {settings.process_id} could not join the run of {settings.num_processes} processes at "
                    f"{settings.coordinator_address} within {settings.timeout_s} s: is process 0 running there? "
                    f"({error.strerror or error})"
                ) from None
            time.sleep(0.5)


def is_writer() -> bool:
    """Whether this process writes the run's files (results, metrics, plots): process 0.

    Checkpoints are the exception: every process takes part in saving them, as orbax's
    multi-process protocol asks, and orbax writes each array once.
    """
    return jax.process_index() == 0


# -- the mesh ----------------------------------------------------------------------------------


def valid_device_counts(batch: int, available: int) -> list[int]:
    """The device counts a batch of ``batch`` rollouts can be split over, up to ``available``."""
    return [d for d in range(1, available + 1) if batch % d == 0]


def resolve_devices(devices: int | None, batch: int) -> int:
    """The number of devices a run uses: ``devices``, or every visible one for None.

    Raises ``ValueError`` naming ``Config.devices`` and the valid values when the count
    exceeds ``jax.device_count()``, does not divide ``batch`` (K·2n), or, in a
    multi-process run, is not the global device count.
    """
    available = jax.device_count()
    count = available if devices is None else devices
    valid = valid_device_counts(batch, available)
    shown = "None" if devices is None else repr(devices)
    if count > available:
        raise ValueError(
            f"Config.devices = {shown} is invalid: only {available} device(s) are visible "
            f"(jax.device_count()); valid values for the batch of {batch} rollouts: {valid} or None"
        )
    if jax.process_count() > 1 and count != available:
        raise ValueError(
            f"Config.devices = {shown} is invalid: a run of {jax.process_count()} processes uses every device "
            f"of every host; set devices to None or {available}"
        )
    if batch % count:
        hint = f"valid values: {valid}" + (" or None" if available in valid else "")
        raise ValueError(
            f"Config.devices = {shown} is invalid: {count} device(s) do not divide the batch of {batch} "
            f"perturbation rollouts (num_parents · 2 · num_pairs); {hint}"
        )
    return count


def make_mesh(devices: int | None, batch: int) -> Mesh | None:
    """The mesh of a run of ``Config.devices = devices`` at batch ``batch`` (K·2n).

    None when the run uses one device: the single-device program, without sharding.
    """
    initialize_distributed()
    count = resolve_devices(devices, batch)
    if count == 1:
        return None
    return Mesh(np.asarray(jax.devices()[:count]), (BATCH_AXIS,))


def num_devices(mesh: Mesh | None) -> int:
    """Devices of ``mesh`` (1 for None)."""
    return 1 if mesh is None else int(mesh.size)


# -- constraints inside the compiled loop ------------------------------------------------------


def batch_sharding(mesh: Mesh) -> NamedSharding:
    """Leading axis split over the mesh, the others whole."""
    return NamedSharding(mesh, PartitionSpec(BATCH_AXIS))


def replicated_sharding(mesh: Mesh) -> NamedSharding:
    """A whole copy on every device of the mesh."""
    return NamedSharding(mesh, PartitionSpec())


def shard_batch(mesh: Mesh | None, tree: Any) -> Any:
    """Inside jit: split the leading axis of every leaf of ``tree`` over ``mesh`` (no-op for None)."""
    if mesh is None:
        return tree
    return jax.lax.with_sharding_constraint(tree, batch_sharding(mesh))


def replicate(mesh: Mesh | None, tree: Any) -> Any:
    """Inside jit: a whole copy of every leaf of ``tree`` on every device (no-op for None)."""
    if mesh is None:
        return tree
    return jax.lax.with_sharding_constraint(tree, replicated_sharding(mesh))


def perturbations(mesh: Mesh | None, params: jax.Array, noise: jax.Array, sigma: float) -> jax.Array:
    """Every parent's antithetic perturbations as one flat (N·2n, P) batch, in the order of
    :func:`edocs_jax.es.perturb` (parent by parent: θ + σε_1..n, then θ − σε_1..n).

    ``params`` (N, P) and ``noise`` (N, n, P) are replicated. Without a mesh this is
    ``vmap(es.perturb)`` itself. With one, the batch is built from indices: the (N·2n,)
    row indices are split over the mesh and each device gathers its own rows' parent and
    noise vector from its replicated copies, so every perturbed vector is made on the
    device that rolls it out (XLA left to itself may build them elsewhere and send them).
    The values are the same as ``es.perturb``'s: θ + σε or θ − σε, the same operations.
    """
    num_parents, num_pairs, num_params = noise.shape
    if mesh is None:
        perturbed = jax.vmap(es.perturb, in_axes=(0, 0, None))(params, noise, sigma)  # (N, 2n, P)
        return perturbed.reshape(-1, num_params)
    rows = shard_batch(mesh, jnp.arange(num_parents * 2 * num_pairs))
    parent, column = rows // (2 * num_pairs), rows % (2 * num_pairs)
    theta, epsilon = params[parent], noise[parent, column % num_pairs]
    positive = (column < num_pairs)[:, None]
    return shard_batch(mesh, jnp.where(positive, theta + sigma * epsilon, theta - sigma * epsilon))


# -- placing state on the mesh -----------------------------------------------------------------


def place(mesh: Mesh | None, tree: Any) -> Any:
    """Outside jit: ``tree`` replicated on every device of ``mesh`` (unchanged for None).

    In a multi-process run each process contributes its own copy of the values (they
    must be equal on every process), so the result is one global array per leaf.
    """
    if mesh is None:
        return tree
    sharding = replicated_sharding(mesh)
    if jax.process_count() == 1:
        return jax.device_put(tree, sharding)

    def global_leaf(leaf: Any) -> Any:
        is_key = jax.dtypes.issubdtype(getattr(leaf, "dtype", np.float32), jax.dtypes.prng_key)
        data = np.asarray(jax.device_get(jax.random.key_data(leaf) if is_key else leaf))
        array = jax.make_array_from_callback(data.shape, sharding, lambda index: data[index])
        return jax.random.wrap_key_data(array, impl=jax.random.key_impl(leaf)) if is_key else array

    return jax.tree.map(global_leaf, tree)


__all__ = [
    "BATCH_AXIS",
    "Distributed",
    "batch_sharding",
    "distributed_requested",
    "initialize_distributed",
    "is_writer",
    "make_mesh",
    "num_devices",
    "perturbations",
    "place",
    "replicate",
    "replicated_sharding",
    "resolve_devices",
    "shard_batch",
    "valid_device_counts",
]
