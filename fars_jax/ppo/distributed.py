"""One sweep over several processes (hosts): ``jax.distributed``, the runs split
between processes, ONE results folder written by process 0 (docs/distributed.md).

Runs are independent, so nothing crosses processes inside the training program. The
run list is padded to a multiple of the process count P with copies of the last run
and process p trains its contiguous share, runs ``[p * n, (p + 1) * n)`` with
``n = ceil(R / P)``, on its own local devices (``--devices`` spreads the share
further, `fars_jax.ppo.devices`). Between chunks one all-gather (NCCL on GPUs, Gloo
on CPUs) brings every run's metrics to every process (so all of them see a
non-finite value or a Ctrl-C at the same chunk) and, at a checkpoint, every run's
state; process 0 alone writes config.json, metrics.jsonl, checkpoints and
timings.json, in the layout one process writes, so the folder resumes or evaluates
on any process count. A resume restores on process 0 and broadcasts the states.
Only process 0 opens the folder: the other machines need no shared filesystem.
Small messages (process 0's decision to train, refuse or stop) go through the
coordination service's key-value store.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import functools
import json
import os
import socket
import sys
import time
import traceback
from collections.abc import Callable, Mapping
from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

COORDINATOR = "FARS_COORDINATOR"
NUM_PROCESSES = "FARS_NUM_PROCESSES"
PROCESS_ID = "FARS_PROCESS_ID"
INIT_TIMEOUT = "FARS_INIT_TIMEOUT"
ENV_HELP = (
    f"{COORDINATOR}=HOST:PORT (process 0's address), {NUM_PROCESSES}, {PROCESS_ID} "
    f"(0..N-1), {INIT_TIMEOUT} (seconds to wait for the others, default 300); "
    "without them a Slurm or Open MPI job is detected"
)
_WAIT_MS = 24 * 3600 * 1000  # followers wait for process 0 this long (ms)


class DistributedError(ValueError):
    """A bad or unreachable distributed setting (a one-line message)."""


@dataclasses.dataclass(frozen=True)
class Settings:
    coordinator: str  # HOST:PORT
    num_processes: int
    process_id: int
    local_device_ids: list[int] | None = None
    timeout_s: int = 300


def _int(environ: Mapping[str, str], name: str, low: int) -> int:
    text = environ[name]
    try:
        value = int(text)
    except ValueError:
        raise DistributedError(f"{name}={text!r}: expected an integer") from None
    if value < low:
        raise DistributedError(f"{name}={value}: must be >= {low}")
    return value


def _split_address(address: str) -> tuple[str, int]:
    host, sep, port = address.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise DistributedError(
            f"coordinator address {address!r}: expected HOST:PORT (e.g. node01:12345)"
        )
    return host.strip("[]"), int(port)


def settings(environ: Mapping[str, str] | None = None) -> Settings:
    """The distributed settings of this process: the ``FARS_*`` variables (`ENV_HELP`)
    or, where none is set, a cluster JAX detects (Slurm, Open MPI).

    Raises:
        DistributedError: a variable missing, not a number or out of range; no
        variables and no cluster.
    """
    environ = os.environ if environ is None else environ
    timeout = _int(environ, INIT_TIMEOUT, 1) if INIT_TIMEOUT in environ else 300
    ours = [COORDINATOR, NUM_PROCESSES, PROCESS_ID]
    given = [v for v in ours if v in environ]
    if given:
        missing = [v for v in ours if v not in environ]
        if missing:
            raise DistributedError(
                f"--distributed: {', '.join(given)} set but not {', '.join(missing)}"
                " (set all three on every process)"
            )
        count = _int(environ, NUM_PROCESSES, 1)
        index = _int(environ, PROCESS_ID, 0)
        address = environ[COORDINATOR]
        ids = None
    else:
        from jax._src import clusters  # what jax.distributed.initialize() does

        text = environ.get("JAX_LOCAL_DEVICE_IDS")
        ids = [int(i) for i in text.split(",")] if text else None
        address, count, index, ids = (
            clusters.ClusterEnv.auto_detect_unset_distributed_params(
                environ.get("JAX_COORDINATOR_ADDRESS"), None, None, ids, None, timeout
            )
        )
        if address is None or count is None or index is None:
            raise DistributedError(
                f"--distributed: no Slurm or Open MPI job found and {COORDINATOR} is "
                f"not set; on every process set {ENV_HELP.split('; ')[0]}"
            )
    if not 0 <= index < count:
        raise DistributedError(
            f"process id {index} is out of range for {count} process(es) "
            f"(0..{count - 1})"
        )
    _split_address(address)
    return Settings(address, count, index, None if ids is None else list(ids), timeout)


def _check_reachable(s: Settings) -> None:
    """Before JAX's own connect, which aborts the process (no exception) when it
    fails: process 0 can bind the port, the others can reach it (retried until the
    timeout, so the processes may start in any order)."""
    host, port = _split_address(s.coordinator)
    if s.process_id == 0:
        try:
            with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
                sock.bind(("", port))
        except OSError as err:
            raise DistributedError(
                f"process 0 cannot listen on port {port} of {s.coordinator} "
                f"({err.strerror}); choose a free port"
            ) from None
        return
    deadline = time.monotonic() + s.timeout_s
    while True:
        try:
            socket.create_connection((host, port), timeout=2).close()
            return
        except socket.gaierror as err:
            raise DistributedError(
                f"coordinator {s.coordinator}: unknown host ({err.strerror})"
            ) from None
        except OSError as err:
            if time.monotonic() > deadline:
                raise DistributedError(
                    f"process {s.process_id} cannot reach the coordinator "
                    f"{s.coordinator} within {s.timeout_s} s ({err.strerror}); is "
                    "process 0 running and the port open?"
                ) from None
        time.sleep(0.5)


def initialize(environ: Mapping[str, str] | None = None) -> Settings:
    """``jax.distributed.initialize`` from `settings`; call before anything touches
    devices. Every process must have the same local device count.

    Raises:
        DistributedError: bad settings, coordinator unreachable, JAX already
        started, or unequal device counts.
    """
    from jax._src import xla_bridge

    s = settings(environ)
    if jax.distributed.is_initialized() or xla_bridge.backends_are_initialized():
        raise DistributedError(
            "--distributed must start before JAX uses a device (it did already)"
        )
    _check_reachable(s)
    jax.distributed.initialize(
        s.coordinator,
        s.num_processes,
        s.process_id,
        local_device_ids=s.local_device_ids,
        initialization_timeout=s.timeout_s,
    )
    counts = collections.Counter(d.process_index for d in jax.devices())
    if len(set(counts.values())) > 1:
        raise DistributedError(
            "every process needs the same local device count, got "
            + ", ".join(f"process {p}: {n}" for p, n in sorted(counts.items()))
        )
    return s


@contextlib.contextmanager
def fail_fast():
    """An exception (not SystemExit) ends this process at once, traceback printed,
    exit status 1, skipping JAX's exit barrier: the other processes, perhaps waiting
    in a collective for this one, are then ended by JAX's coordination service
    instead of all waiting for its timeouts."""
    try:
        yield
    except Exception:
        traceback.print_exc()
        sys.stderr.flush()
        sys.stdout.flush()
        os._exit(1)


def is_leader() -> bool:
    """Process 0 (the only one that writes); True without ``jax.distributed``."""
    return jax.process_index() == 0


_PUBLISHED: set[str] = set()


def publish(name: str, message: dict[str, Any]) -> bool:
    """Process 0: a JSON message every other process `receive`s. The first message
    under a name is the one sent (False: one was sent already)."""
    if name in _PUBLISHED:
        return False
    _PUBLISHED.add(name)
    if jax.process_count() > 1:
        _client().key_value_set(f"fars/{name}", json.dumps(message))
    return True


def receive(name: str) -> dict[str, Any]:
    """The message process 0 `publish`es under ``name`` (waits for it)."""
    return json.loads(_client().blocking_key_value_get(f"fars/{name}", _WAIT_MS))


def _client():
    from jax._src import distributed

    return distributed.global_state.client


@functools.cache
def _mesh(processes: int) -> Mesh:
    devices = sorted(jax.devices(), key=lambda d: (d.process_index, d.id))
    return Mesh(np.asarray(devices).reshape(processes, -1), ("processes", "local"))


@functools.cache
def _replicate(mesh: Mesh) -> Callable:
    return jax.jit(lambda tree: tree, out_shardings=NamedSharding(mesh, P()))


def _all_gather(tree: Any) -> Any:
    """Leaves (n, ...) on each process -> (P * n, ...) numpy on every process, process
    0's rows first (one collective for the whole tree)."""
    from jax.experimental import multihost_utils

    mesh = _mesh(jax.process_count())
    host = jax.tree.map(lambda x: np.asarray(jax.device_get(x)), tree)
    glob = multihost_utils.host_local_array_to_global_array(host, mesh, P("processes"))
    return jax.tree.map(
        lambda x: np.asarray(x.addressable_data(0)), _replicate(mesh)(glob)
    )


def _bits(x: np.ndarray) -> np.ndarray:
    """Floats and bools as unsigned ints of their width (a sum with zeros keeps
    every bit, -0.0 and NaN payloads included)."""
    if x.dtype.kind in "fb" or x.dtype.name == "bfloat16":
        return x.view(f"u{x.dtype.itemsize}")
    return x


@dataclasses.dataclass(frozen=True)
class Share:
    """This process's share of a run list of ``num_runs`` (the stacked run axis).

    One process (``processes == 1``) holds every run and each method is the identity.
    """

    num_runs: int
    processes: int = 1
    index: int = 0

    @classmethod
    def here(cls, num_runs: int) -> Share:
        return cls(num_runs, jax.process_count(), jax.process_index())

    @property
    def size(self) -> int:
        """Runs per process: ``ceil(num_runs / processes)`` (the last pads)."""
        return -(-self.num_runs // self.processes)

    @property
    def leader(self) -> bool:
        return self.index == 0

    def local(self, tree: Any) -> Any:
        """This process's runs of a tree whose leaves lead with all ``num_runs``."""
        if self.processes == 1:
            return tree
        from fars_jax.ppo.devices import pad_runs

        lo = self.index * self.size
        padded = pad_runs(tree, self.size * self.processes)
        return jax.tree.map(lambda x: x[lo : lo + self.size], padded)

    def gather(self, tree: Any) -> Any:
        """Every process's ``size`` runs -> all ``num_runs`` (numpy, every process);
        a collective: every process must call it."""
        if self.processes == 1:
            return tree
        return jax.tree.map(lambda x: x[: self.num_runs], _all_gather(tree))

    def any(self, flag: bool) -> bool:
        """``flag`` of any process (a collective)."""
        if self.processes == 1:
            return flag
        return bool(_all_gather(np.asarray([flag])).any())

    def from_leader(self, tree: Any | None, like: Any) -> Any:
        """Process 0's ``tree`` on every process (numpy, bit for bit); the others pass
        None and ``like`` (the same structure, e.g. ``jax.eval_shape``'s)."""
        if self.processes == 1:
            return tree
        from jax.experimental import multihost_utils

        source = tree if self.leader else like
        leaves, treedef = jax.tree.flatten(source)
        host = [
            np.asarray(x) if self.leader else np.zeros(x.shape, x.dtype) for x in leaves
        ]
        out = multihost_utils.broadcast_one_to_all([_bits(x) for x in host])
        out = [
            np.asarray(o).view(h.dtype).reshape(h.shape)
            for o, h in zip(out, host, strict=True)
        ]
        return jax.tree.unflatten(treedef, out)

    def decide(self, name: str, fn: Callable[[], tuple[Any, Any]]) -> tuple[Any, Any]:
        """Process 0 runs ``fn() -> (value, note)`` (``note`` JSON) and tells the
        others ``note``, or the `CheckpointError` / `ValueError` it raised, which
        they raise too (each then exits as process 0 does, nobody left waiting in a
        collective). Process 0 gets ``(value, note)``, the others ``(None, note)``."""
        if self.processes == 1:
            return fn()
        from fars_jax.ppo.checkpoint import CheckpointError

        if not self.leader:
            message = receive(name)
            if "error" in message:
                kind = (
                    ValueError if message["kind"] == "ValueError" else CheckpointError
                )
                raise kind(message["error"])
            return None, message["note"]
        try:
            value, note = fn()
        except (CheckpointError, ValueError) as err:
            kind = (
                "ValueError" if not isinstance(err, CheckpointError) else "Checkpoint"
            )
            publish(name, {"error": str(err), "kind": kind})
            raise
        except BaseException as err:
            publish(name, {"error": f"process 0 failed: {type(err).__name__}: {err}",
                           "kind": "Checkpoint"})  # fmt: skip
            raise
        publish(name, {"note": note})
        return value, note
