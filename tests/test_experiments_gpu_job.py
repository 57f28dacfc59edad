"""experiments/gpu_background.sh checks its STEPS before it writes or launches
anything, and each of its ablations is a real change to the protocol: a typo or a
no-op found on the lent machine would cost scarce GPU time."""

from __future__ import annotations

import os
import pathlib
import re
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
        ("bench:step,rte", "unknown bench section 'rte' in 'bench:step,rte'"),
        ("bench:", "bench needs SECTIONS"),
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


def test_the_scripts_bench_sections_are_the_benchmarks():
    from fars_jax.bench import SECTIONS

    listed = re.search(r'^BENCH_SECTIONS="([^"]*)"', SCRIPT.read_text(), re.M)
    assert listed is not None and tuple(listed.group(1).split()) == SECTIONS


def _ablations() -> dict[str, str]:
    """The script's ABLATIONS table: name -> its flags."""
    text = SCRIPT.read_text()
    block = text[text.index("declare -A ABLATIONS=(") : text.index("\n)\n")]
    return dict(re.findall(r'\[(\w+)\]="([^"]*)"', block))


def test_every_ablation_parses_and_changes_what_the_run_trains():
    """Each ablate:NAME is the protocol plus its flags: they must be valid fars-train
    flags, and each must train something other than the protocol (vd_mode=potential
    once moved a weight of 0 and trained the control under another name)."""
    import dataclasses
    import shlex

    from fars_jax.env.racing import make_config
    from fars_jax.ppo.cli import _spec_from_args, _train_parser

    protocol = ["--scenario", "hard", "--rewards", "nonfuzzy,mamdani,sugeno",
                "--seeds", "5,8", "--preset", "paper",
                "--env", "contacts=analytic"]  # fmt: skip

    def trains(flags: str) -> tuple:
        parser = _train_parser()
        args = parser.parse_args([*protocol, *shlex.split(flags), "--out", "x"])
        spec = _spec_from_args(args, parser)  # validates, or exits 2
        cfg = make_config(**spec.env_overrides)
        paid = cfg.weights.for_vd_mode(cfg.vd_mode)
        env = dataclasses.replace(cfg, vd_mode="per_step", weights=paid)
        return repr(env), repr(spec.train), spec.rewards, repr(spec.sweep)

    table = _ablations()
    assert {"held_action", "decimation2", "vd_potential", "fuzzy_grid"} <= set(table)
    control = trains("")
    seen = {control: "the protocol"}
    for name, flags in table.items():
        what = trains(flags)
        assert what not in seen, f"ablate:{name} trains what {seen.get(what)} trains"
        seen[what] = f"ablate:{name}"



def _collect(work: pathlib.Path, out: pathlib.Path, pythonpath: str):
    """collect without waiting, from a shell whose PYTHONPATH is unset (as on a later
    device call), `pythonpath` being what start recorded for the job."""
    import sys

    (work / "pythonpath").write_text(pythonpath + "\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.update(
        PATH=f"{pathlib.Path(sys.executable).parent}:{os.environ['PATH']}",
        WORK=str(work), OUT=str(out), WAIT_S="0", PACK_S="0",
    )  # fmt: skip
    return subprocess.run(
        ["bash", str(SCRIPT), "collect"],
        env=env, capture_output=True, text=True, timeout=300, cwd=work,
    )  # fmt: skip


def test_collect_exports_every_runs_policy_through_the_jobs_import_path(
    tiny_trained_once, tmp_path
):
    """collect packs policies_<scenario>.tgz (each run's fars-export .npz, config,
    eval) with the import path start recorded: the 2026-12-21 H100 job's collect
    calls lacked the wheels' path and packed a policies_hard.tgz with no policy. A
    failed export is logged and packs nothing, so the next pack tries again."""
    import shutil
    import tarfile

    import numpy as np

    work, out = tmp_path / "work", tmp_path / "out"
    run = work / "results" / "easy"
    shutil.copytree(tiny_trained_once, run)
    (run / "eval.json").write_text("{}")  # collect exports evaluated runs only
    stub = tmp_path / "stub" / "fars_jax"
    stub.mkdir(parents=True)
    (stub / "__init__.py").write_text("raise ImportError('the recorded path')\n")

    done = _collect(work, out, str(stub.parent))
    assert "export easy failed (export.log)" in done.stdout, done.stdout + done.stderr
    assert "the recorded path" in (out / "export.log").read_text()
    assert not (out / "policies_easy.tgz").exists()

    done = _collect(work, out, str(ROOT))
    assert "failed" not in done.stdout, (out / "export.log").read_text()
    with tarfile.open(out / "policies_easy.tgz") as tgz:
        assert {"easy/config.json", "easy/eval.json"} <= set(tgz.getnames())
        tgz.extractall(tmp_path / "back", filter="data")
    for i in range(4):  # TINY: 2 formulations x 2 seeds
        with np.load(tmp_path / "back" / "easy" / f"run{i}.npz") as policy:
            assert len(policy.files) > 2
