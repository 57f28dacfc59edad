"""The persistent compilation cache of fars-train/fars-eval: where it goes, that a
second process loads the first one's program, and a folder that cannot be used."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import TINY

from fars_jax.compile_cache import (
    ENV_VAR,
    CompileCacheError,
    _check_writable,
    default_cache_dir,
    resolve_cache_dir,
)
from fars_jax.ppo.cli import train_main


def test_the_flag_then_the_variable_then_jax_then_the_default():
    env = {"XDG_CACHE_HOME": "/xdg"}
    assert resolve_cache_dir("/a", "/jax", {**env, ENV_VAR: "/b"}) == "/a"
    assert resolve_cache_dir("off", "/jax", env) is None
    assert resolve_cache_dir("OFF", None, env) is None
    assert resolve_cache_dir(None, "/jax", {**env, ENV_VAR: "/b"}) == "/b"
    assert resolve_cache_dir(None, "/jax", {**env, ENV_VAR: "off"}) is None
    assert resolve_cache_dir(None, "/jax", env) == "/jax"
    assert resolve_cache_dir(None, None, env) == "/xdg/fars_jax/xla"
    assert default_cache_dir({}) == Path.home() / ".cache" / "fars_jax" / "xla"


def test_a_folder_that_cannot_be_used_is_a_clear_error(tmp_path):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    with pytest.raises(CompileCacheError, match="is a file, not a folder"):
        _check_writable(str(a_file), "--compile-cache")
    with pytest.raises(CompileCacheError, match="cannot be created"):
        _check_writable(str(a_file / "sub"), "--compile-cache")
    _check_writable(str(tmp_path / "new" / "cache"), "--compile-cache")
    assert (tmp_path / "new" / "cache").is_dir()


def test_fars_train_exits_2_on_a_bad_cache_before_writing(tmp_path, capsys):
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as err:
        train_main([*TINY, "--out", str(out), "--compile-cache", str(a_file)])
    assert err.value.code == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert not out.exists()


def test_a_second_fars_train_loads_the_first_ones_program(tmp_path):
    """Two tiny fars-train processes on a fresh cache folder: the first compiles the
    training chunk and writes it there, the second loads it (JAX's compiler log says
    which), and timings.json names the folder. (Not a timing: at the suite's tiny
    size tracing, not XLA, is most of compile_s.)"""
    cache = tmp_path / "xla"
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update({ENV_VAR: str(cache), "JAX_DEBUG_LOG_MODULES": "jax._src.compiler"})
    code = "from fars_jax.ppo.cli import train_main; train_main()"
    logs = []
    for i in range(2):
        out = tmp_path / f"run{i}"
        argv = [sys.executable, "-c", code, *TINY, "--out", str(out)]
        done = subprocess.run(argv, env=env, check=True, capture_output=True, text=True)
        timings = json.loads((out / "timings.json").read_text())
        assert timings["compile_cache"] == str(cache)
        logs.append(done.stderr.lower())
        if i == 0:
            assert any(p.name.startswith("jit_chunk") for p in cache.iterdir())
    assert "cache miss for 'jit_chunk" in logs[0]
    assert "cache hit for 'jit_chunk" not in logs[0]
    assert "cache hit for 'jit_chunk" in logs[1]
