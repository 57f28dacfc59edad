"""``fars-fuzzy``: evaluate the r_vd surface on a grid and write it.

    fars-fuzzy surface --method {mamdani,sugeno} --grid N --format {json,csv,png}
                       [--out FILE]

Bad arguments exit with code 2 and a one-line message naming the valid choices.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import os
import sys
from collections.abc import Sequence
from typing import Any, NoReturn

import numpy as np

FORMATS: tuple[str, ...] = ("json", "csv", "png")


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line on stderr, exit code 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def _grid(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        n = -1
    if n < 2:
        raise argparse.ArgumentTypeError(f"must be an integer >= 2, got {value!r}")
    return n


def _parser() -> argparse.ArgumentParser:
    from fars_jax.fuzzy.reward import (
        DISTANCE_SCALE_M,
        RULE_TABLES,
        SPEED_SCALE_MPS,
        VD_METHODS,
    )

    parser = _Parser(prog="fars-fuzzy", description="FARS fuzzy reward tools.")
    sub = parser.add_subparsers(
        dest="command", metavar="{surface}", parser_class=_Parser
    )
    sub.required = True
    s = sub.add_parser(
        "surface",
        help="evaluate r_vd on an N x N (distance, speed) grid",
        description=(
            "Evaluate the FARS velocity-distance reward r_vd on an N x N grid: "
            f"distance 0..{DISTANCE_SCALE_M:g} m (rows) by speed "
            f"0..{SPEED_SCALE_MPS:g} m/s (columns), i.e. each input's full "
            "normalized universe. json: {method, distance, speed, reward[N][N], "
            "system}. csv: header 'distance_m,speed_mps,reward', one row per grid "
            "point. png: heatmap with contours."
        ),
    )
    s.add_argument("--method", required=True, choices=VD_METHODS, help="inference")
    s.add_argument("--grid", required=True, type=_grid, metavar="N", help="N >= 2")
    s.add_argument("--format", required=True, choices=FORMATS, dest="fmt")
    s.add_argument(
        "--out",
        default=None,
        metavar="FILE",
        help="output file; json/csv default to stdout, png defaults to "
        "./vd_<method>.png",
    )
    s.add_argument(
        "--rules",
        default="paper",
        choices=list(RULE_TABLES),
        help="the default system's rule table",
    )
    s.add_argument(
        "--spec",
        default=None,
        metavar="FILE.json",
        help="evaluate this system instead (a spec, or this command's json output, "
        "whose 'system' is read); the one fars-train --fuzzy-spec trains with",
    )
    return parser


def read_spec(path: str) -> dict[str, Any]:
    """A system spec from a JSON file: a bare spec or a ``{"system": spec}``
    wrapper (this command's json output).

    Raises:
        ValueError: the file cannot be read, is not JSON, or holds no object.
    """
    try:
        with open(path) as fh:
            data = json.load(fh)
    except OSError as err:
        raise ValueError(f"cannot read {path!r}: {err.strerror}") from err
    except json.JSONDecodeError as err:
        raise ValueError(f"{path!r} is not valid JSON: {err}") from err
    if isinstance(data, dict) and "system" in data and "inputs" not in data:
        data = data["system"]
    if not isinstance(data, dict):
        raise ValueError(f"{path!r}: expected a JSON object (a fuzzy system spec)")
    return data


def surface(
    method: str, n: int, spec: dict[str, Any] | None = None, rules: str = "paper"
) -> dict[str, Any]:
    """The r_vd surface on an n x n grid as the JSON-able dict of the CLI, of the
    default system (with rule table ``rules``) or of ``spec``.

    Raises:
        ValueError: an invalid spec, or one of the other kind than ``method``.
    """
    import jax.numpy as jnp

    from fars_jax.fuzzy.reward import (
        DISTANCE_SCALE_M,
        SPEED_SCALE_MPS,
        vd_reward,
        vd_spec,
    )
    from fars_jax.fuzzy.spec import system_from_spec

    if spec is None:
        spec = vd_spec(method, rules)
    try:
        system = system_from_spec(spec)
    except (KeyError, TypeError, ValueError) as err:
        raise ValueError(f"invalid fuzzy spec: {err}") from err
    distance = np.linspace(0.0, DISTANCE_SCALE_M, n)
    speed = np.linspace(0.0, SPEED_SCALE_MPS, n)

    def f(d, v):
        return vd_reward(d[:, None], v[None, :], method=method, system=system)

    reward = np.asarray(f(jnp.asarray(distance), jnp.asarray(speed)), dtype=float)
    return {
        "method": method,
        "distance": distance.tolist(),
        "speed": speed.tolist(),
        "reward": reward.tolist(),
        "system": spec,
    }


def _csv(data: dict[str, Any]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["distance_m", "speed_mps", "reward"])
    for i, d in enumerate(data["distance"]):
        for j, v in enumerate(data["speed"]):
            w.writerow([repr(d), repr(v), repr(data["reward"][i][j])])
    return buf.getvalue()


def _png(data: dict[str, Any], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")  # no display needed
    import matplotlib.pyplot as plt

    r = np.asarray(data["reward"])
    fig, ax = plt.subplots(figsize=(5.5, 4.2), dpi=120)
    extent = (
        data["speed"][0],
        data["speed"][-1],
        data["distance"][0],
        data["distance"][-1],
    )
    im = ax.imshow(r, origin="lower", extent=extent, aspect="auto", vmin=0, vmax=1)
    ax.contour(data["speed"], data["distance"], r, levels=8, colors="w", linewidths=0.6)
    fig.colorbar(im, ax=ax, label="r_vd")
    ax.set_xlabel("speed (m/s)")
    ax.set_ylabel("distance to active gate (m)")
    ax.set_title(f"r_vd, {data['method']}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _check_writable(parser: argparse.ArgumentParser, path: str) -> None:
    parent = os.path.dirname(os.path.abspath(path))
    if (
        os.path.isdir(path)
        or not os.path.isdir(parent)
        or not os.access(parent, os.W_OK)
    ):
        parser.error(f"cannot write --out {path!r}: give a file in a writable folder")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        parser.error(f"cannot write --out {path!r}: file is read-only")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``fars-fuzzy``; returns 0 or exits 2 on bad arguments."""
    parser = _parser()
    args = parser.parse_args(argv)
    out = args.out
    if args.fmt == "png" and out is None:
        out = f"vd_{args.method}.png"
    if out is not None:
        _check_writable(parser, out)
    try:
        spec = None if args.spec is None else read_spec(args.spec)
        data = surface(args.method, args.grid, spec, args.rules)
    except ValueError as err:
        parser.error(str(err))
    if args.fmt == "png":
        _png(data, out)
        return 0
    text = json.dumps(data) + "\n" if args.fmt == "json" else _csv(data)
    if out is None:
        sys.stdout.write(text)
        return 0
    try:
        with open(out, "w") as fh:
            fh.write(text)
    except OSError as e:
        parser.error(f"cannot write --out {out!r}: {e.strerror}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
