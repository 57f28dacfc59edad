"""One sweep over two processes through ``jax.distributed`` (two local CPU processes,
the coordinator on 127.0.0.1): the 3 runs (padded to 4, 2 a process) write ONE
folder, from process 0, equal to the same sweep trained in one process run for run;
a 2-process folder resumes in one process and a 1-process folder in two, with the
same result; bad settings, an unreachable coordinator and process 0's refusals end
every process with exit status 2."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import jax
import numpy as np
import pytest
from conftest import copy_of_tiny_run

from fars_jax.ppo.config import PPOConfig
from fars_jax.ppo.probe import TargetProbe
from fars_jax.ppo.run import SweepSpec, load_run, train_folder

# without the weights' average: with it, the 2- and 3-run programs' parameters
# agreed to ~1e-8 here, not bit for bit (XLA on the CPU rounds the two programs'
# steps alike only without it; docs/distributed.md)
CFG = PPOConfig(
    policy_average=None,
    num_envs=8,
    horizon=8,
    iterations=2,
    update_epochs=2,
    num_minibatches=2,
    chunk_iterations=1,
    checkpoint_every=1,
)
SPEC = SweepSpec("easy", ("nonfuzzy",), (1, 2, 3), CFG)
LONGER = dataclasses.replace(SPEC, train=dataclasses.replace(CFG, iterations=4))

# Each process trains the sweep into ROOT/two, then resumes ROOT/one_then_two (a
# 1-process folder) to 4 iterations. A process other than 0 is given folders under
# ROOT/follower: it must not create them (process 0 alone touches the folder).
JOB = textwrap.dedent(
    """
    import dataclasses, sys
    from pathlib import Path
    from fars_jax.ppo import distributed
    s = distributed.initialize()
    distributed.fail_fast().__enter__()  # an error ends both processes at once
    import jax
    assert jax.process_count() == 2 and jax.local_device_count() == 1
    from fars_jax.ppo.config import PPOConfig
    from fars_jax.ppo.probe import TargetProbe
    from fars_jax.ppo.run import SweepSpec, train_folder
    cfg = PPOConfig(num_envs=8, horizon=8, iterations=2, update_epochs=2,
                    num_minibatches=2, chunk_iterations=1, checkpoint_every=1,
                    policy_average=None)
    spec = SweepSpec("easy", ("nonfuzzy",), (1, 2, 3), cfg)
    root = Path(sys.argv[1])
    mine = root if s.process_id == 0 else root / "follower"
    t = train_folder(spec, mine / "two", progress=False, env=TargetProbe())
    assert t["processes"] == 2 and t["runs"] == 3, t
    longer = dataclasses.replace(spec, train=dataclasses.replace(cfg, iterations=4))
    train_folder(longer, mine / "one_then_two", resume=True, progress=False,
                 env=TargetProbe())
    """
)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _env(**extra: str) -> dict[str, str]:
    root = str(Path(__file__).resolve().parents[1])
    path = os.environ.get("PYTHONPATH")
    cache = {  # conftest's compilation cache: the processes compile the same programs
        "JAX_COMPILATION_CACHE_DIR": jax.config.jax_compilation_cache_dir or "",
        "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "1",
        "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0",
    }
    return {
        **os.environ,
        **(cache if jax.config.jax_compilation_cache_dir else {}),
        "JAX_PLATFORMS": "cpu",
        "PYTHONPATH": root + (os.pathsep + path if path else ""),
        **extra,
    }


def _cluster(port: int, index: int, count: int = 2) -> dict[str, str]:
    return _env(
        FARS_COORDINATOR=f"127.0.0.1:{port}",
        FARS_NUM_PROCESSES=str(count),
        FARS_PROCESS_ID=str(index),
        FARS_INIT_TIMEOUT="60",
    )


def _two_processes(command: list[str], timeout: float = 300) -> list:
    """``command`` as processes 0 and 1 of one job: (returncode, stdout, stderr) of
    each (output to files, so a chatty process cannot block on a full pipe)."""
    port = _free_port()
    with contextlib.ExitStack() as stack:
        logs = [
            [stack.enter_context(tempfile.TemporaryFile("w+")) for _ in "oe"]
            for _ in "01"
        ]
        procs = [
            subprocess.Popen(
                command, env=_cluster(port, i), stdout=out, stderr=err, text=True
            )
            for i, (out, err) in enumerate(logs)
        ]
        try:
            for p in procs:
                p.wait(timeout=timeout)
        finally:
            for p in procs:
                if p.poll() is None:
                    p.kill()
                    p.wait()
        for f in (f for pair in logs for f in pair):
            f.seek(0)
        done = zip(procs, logs, strict=True)
        return [(p.returncode, o.read(), e.read()) for p, (o, e) in done]


def _can_run_cpu_multiprocess() -> tuple[bool, str]:
    try:
        from jax._src import clusters  # noqa: F401
        from jax.experimental import multihost_utils  # noqa: F401
    except ImportError as err:
        return False, f"this jax ({jax.__version__}) lacks {err.name}"
    return True, ""


_OK, _WHY = _can_run_cpu_multiprocess()
pytestmark = pytest.mark.skipif(not _OK, reason=_WHY)


@pytest.fixture(scope="module")
def job(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("distributed")
    train_folder(SPEC, root / "one", progress=False, env=TargetProbe())
    shutil.copytree(root / "one", root / "one_then_two")
    results = _two_processes([sys.executable, "-c", JOB, str(root)])
    for i, (code, _, stderr) in enumerate(results):
        assert code == 0, f"process {i}:\n{stderr[-3000:]}"
    shutil.copytree(root / "two", root / "two_then_one")
    train_folder(
        LONGER, root / "two_then_one", resume=True, progress=False, env=TargetProbe()
    )
    return root


def _rows(folder: Path) -> dict:
    rows = [json.loads(x) for x in (folder / "metrics.jsonl").read_text().splitlines()]
    for r in rows:
        r.pop("env_steps_per_s")  # a timing
    return {(r["iteration"], r["seed"]): r for r in rows}


def _assert_same_rows(a: dict, b: dict) -> None:
    """Same records, floats to 1e-6: a few logged means (kl, policy_std, the losses)
    differ in the last bits between a program of 2 runs and one of 3 (XLA vectorises
    their reductions differently); the parameters are bit for bit the same."""
    assert list(a) == list(b)
    for key, row in a.items():
        assert row.keys() == b[key].keys()
        for name, value in row.items():
            if isinstance(value, float):
                np.testing.assert_allclose(value, b[key][name], rtol=1e-6, err_msg=name)
            else:
                assert value == b[key][name], (key, name)


def _params(folder: Path) -> list[np.ndarray]:
    loaded = load_run(folder, env=TargetProbe())
    return [np.asarray(x) for x in jax.tree.leaves(loaded.states.params)]


def test_two_processes_write_one_folder_equal_to_one_process(job):
    one, two = _rows(job / "one"), _rows(job / "two")
    assert len(two) == 2 * 3  # the padding run is not logged
    assert list(two) == list(one)  # the usual run order
    _assert_same_rows(two, one)
    for a, b in zip(_params(job / "one"), _params(job / "two"), strict=True):
        np.testing.assert_array_equal(a, b)  # the training itself is bit for bit
    assert not (job / "follower").exists()  # process 1 wrote nothing anywhere
    assert sorted(p.name for p in (job / "two").iterdir()) == sorted(
        p.name for p in (job / "one").iterdir()
    )
    timings = json.loads((job / "two" / "timings.json").read_text())
    assert timings["processes"] == 2 and timings["runs"] == 3


def test_folders_resume_across_process_counts(job):
    a, b = job / "one_then_two", job / "two_then_one"  # 1 then 2 processes; 2 then 1
    rows_a, rows_b = _rows(a), _rows(b)
    assert len(rows_a) == 4 * 3
    _assert_same_rows(rows_a, rows_b)
    for x, y in zip(_params(a), _params(b), strict=True):
        np.testing.assert_array_equal(x, y)
    assert load_run(a, env=TargetProbe()).iteration == 4
    segments = json.loads((a / "timings.json").read_text())["segments"]
    assert [s["processes"] for s in segments] == [1, 2]


def _fars_train(*args: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "fars_jax.ppo.cli", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _error_lines(stderr: str) -> list[str]:
    return [x for x in stderr.splitlines() if x.startswith("error:")]


@pytest.mark.parametrize(
    ("variables", "says"),
    [
        ({"FARS_NUM_PROCESSES": "2", "FARS_PROCESS_ID": "2"}, "out of range"),
        ({"FARS_NUM_PROCESSES": "two", "FARS_PROCESS_ID": "0"}, "expected an integer"),
        ({"FARS_NUM_PROCESSES": "2"}, "set but not FARS_PROCESS_ID"),
        (
            {
                "FARS_COORDINATOR": "nohost",
                "FARS_NUM_PROCESSES": "2",
                "FARS_PROCESS_ID": "0",
            },
            "expected HOST:PORT",
        ),
        (
            {
                "FARS_INIT_TIMEOUT": "0",
                "FARS_NUM_PROCESSES": "2",
                "FARS_PROCESS_ID": "0",
            },
            ">= 1",
        ),
    ],
)
def test_bad_settings_exit_2_before_writing(tmp_path, variables, says):
    env = _env()
    for name in ("FARS_NUM_PROCESSES", "FARS_PROCESS_ID", "FARS_INIT_TIMEOUT"):
        env.pop(name, None)
    env.update({"FARS_COORDINATOR": "127.0.0.1:1234", **variables})
    done = _fars_train("--distributed", "--out", str(tmp_path / "o"), env=env)
    assert done.returncode == 2, done.stderr
    (line,) = _error_lines(done.stderr)
    assert says in line
    assert not (tmp_path / "o").exists()


def test_unreachable_coordinator_exits_2(tmp_path):
    env = _cluster(_free_port(), 1)  # nobody listens there
    env["FARS_INIT_TIMEOUT"] = "1"
    done = _fars_train("--distributed", "--out", str(tmp_path / "o"), env=env)
    assert done.returncode == 2, done.stderr
    (line,) = _error_lines(done.stderr)
    assert "cannot reach the coordinator" in line


def test_process_0_decides_for_every_process(job, tmp_path):
    """Process 0 alone reads --out; whether it refuses (exit 2), finds nothing to do
    (exit 0) or fails at the restore (exit 2, the same message), process 1 ends with
    the same status instead of waiting."""
    cli = [sys.executable, "-m", "fars_jax.ppo.cli", "--distributed", "--out"]
    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "x").write_text("")
    (lead, _, err0), (follow, _, err1) = _two_processes([*cli, str(busy)], 120)
    assert (lead, follow) == (2, 2), err0 + err1
    assert "exists and is not empty" in _error_lines(err0)[0]
    assert "process 0 stopped (exit status 2)" in err1

    finished = str(job / "two")  # at its last iteration: nothing to do
    (lead, _, err0), (follow, _, err1) = _two_processes([*cli, finished, "--resume"])
    assert (lead, follow) == (0, 0), err0 + err1
    assert "is finished" in err0

    # --iterations 3 trains on: the racing env of the folder's scenario, whose state
    # the probe's checkpoint does not fit; both processes report the restore error
    more = [*cli, finished, "--resume", "--iterations", "3"]
    (lead, _, err0), (follow, _, err1) = _two_processes(more)
    assert (lead, follow) == (2, 2), err0 + err1
    assert _error_lines(err0) == _error_lines(err1)
    assert "does not match" in _error_lines(err0)[0]


EVAL = "from fars_jax.ppo.cli import eval_main; eval_main()"


def test_two_processes_evaluate_like_one(tiny_trained_once, tmp_path_factory):
    """fars-eval --distributed: process 0 reads the folder (fars-train TINY's 4 runs
    of the racing env, 2 a process) and writes the one result, equal run for run to
    one process's; the follower reads and writes nothing; process 0's refusal ends
    both with exit 2."""
    folder = copy_of_tiny_run(tiny_trained_once, tmp_path_factory, "dist-eval")
    tmp_path = folder.parent
    args = ["--episodes", "6", "--batch-size", "6"]
    from fars_jax.ppo.cli import eval_main

    eval_main([str(folder), *args, "--out", str(tmp_path / "one.json")])
    two = tmp_path / "two.json"
    command = [sys.executable, "-c", EVAL, str(folder), *args, "--distributed"]
    (lead, _, err0), (follow, _, err1) = _two_processes([*command, "--out", str(two)])
    assert (lead, follow) == (0, 0), err0[-3000:] + err1[-3000:]
    one, two_result = (json.loads(p.read_text()) for p in (tmp_path / "one.json", two))
    assert len(two_result["runs"]) == 4
    for a, b in zip(one["runs"], two_result["runs"], strict=True):
        assert a == b  # the same episodes: counts, rates and per-gate success
    assert "2 process(es)" in err0 and "wrote" not in err1

    # --out exists: process 0 refuses before scoring, process 1 ends with it
    (lead, _, err0), (follow, _, err1) = _two_processes([*command, "--out", str(two)])
    assert (lead, follow) == (2, 2), err0 + err1
    assert "exists (an earlier evaluation)" in _error_lines(err0)[0]
    assert "process 0 stopped" in _error_lines(err1)[0]
