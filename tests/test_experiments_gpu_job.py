"""experiments/gpu_background.sh checks its STEPS before it writes or launches
anything: a typo found on the lent machine would cost scarce GPU time."""

from __future__ import annotations

import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "experiments" / "gpu_background.sh"


def _start(tmp_path: pathlib.Path, steps: str, mode: str = "start"):
    work, out = str(tmp_path / "work"), str(tmp_path / "out")
    env = dict(os.environ, STEPS=steps, WORK=work, OUT=out)
    return subprocess.run(
        ["bash", str(SCRIPT), mode], env=env, capture_output=True, text=True, timeout=60
    )


@pytest.mark.parametrize(
    "steps, message",
    [
        ("easy ablate:held_actoin", "unknown ablation 'held_actoin'; valid: clip5 "),
        ("screen:entyr", "unknown screen 'entyr'; valid: entry payment"),
        ("extend:hard:eight", "extend needs SCENARIO:ITERATIONS"),
        ("extend:harder:800", "extend needs SCENARIO:ITERATIONS"),
        ("video:Hard", "unknown scenario 'Hard' in 'video:Hard'"),
        ("easy,hardd", "unknown step 'easy,hardd'"),
    ],
)
def test_a_bad_step_exits_2_naming_it_and_writes_nothing(tmp_path, steps, message):
    done = _start(tmp_path, steps)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and "nothing started" in done.stderr
    assert not (tmp_path / "work").exists() and not (tmp_path / "out").exists()


def test_every_bad_step_is_reported_at_once(tmp_path):
    done = _start(tmp_path, "ablate:x study policies:y")
    assert done.returncode == 2
    assert "ablation 'x'" in done.stderr and "scenario 'y'" in done.stderr
    assert done.stderr.count("gpu_background.sh: STEPS:") == 2  # study is a step


def test_an_unknown_mode_exits_2_before_writing(tmp_path):
    done = _start(tmp_path, "easy", mode="begin")
    assert done.returncode == 2
    assert "unknown mode 'begin'; valid: start, collect" in done.stderr
    assert not (tmp_path / "work").exists()
