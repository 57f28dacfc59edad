"""Deployable policies: the deterministic policy of a trained run, outside JAX.

``fars-export DIR [--run I] --format onnx|npz --out FILE`` writes run I's policy
(observation normalisation, MLP, the Gaussian mean through ``tanh``, or clipped to
[-1, 1] for rl_games' Gaussian, ``policy_distribution="normal"``) as

- ONNX: input ``obs`` (N, 33) float32, output ``action`` (N, 4) float32; the graph is
  written with ``onnx.helper`` from the weights (it is a small MLP). jax2onnx, the
  maintained JAX exporter, cannot be installed beside this package (it pins
  ``orbax-checkpoint<0.11.37``).
- ``.npz``: the same weights as plain arrays, flown by ``act(weights, obs)`` below, a
  few lines of numpy that a C++ or embedded port can follow line by line.

Both carry the same metadata (JSON): observation layout and scales, action order and
mapping to motor commands, control rate, the run it came from. docs/export.md says
what a flight controller must feed in and what comes out.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

FORMATS = ("onnx", "npz")
METADATA_KEY = "fars_jax"
"""Key of the JSON metadata: an ONNX ``metadata_props`` entry, an ``.npz`` array."""
METADATA_FORMAT = "fars_jax.policy/1"
ONNX_OPSET = 17
ONNX_IR_VERSION = 8  # the oldest IR that opset 17 allows: loads in older runtimes too


class ExportError(ValueError):
    """Bad input to an export (missing folder, run out of range, unwritable path)."""


@dataclasses.dataclass(frozen=True)
class PolicyWeights:
    """A deterministic policy as numpy arrays: ``act`` evaluates it.

    Attributes:
        obs_mean: normaliser mean.                                  (obs_size,)
        obs_std: normaliser standard deviation.                     (obs_size,)
        obs_clip: normalised observations are clipped to +-this (inf: no clip).
        kernels: Dense kernels, layer by layer.                     (in, out) each
        biases: Dense biases.                                       (out,) each
        activation: between layers: "elu", "relu", "swish" or "tanh".
        metadata: JSON-able description (observation layout, action mapping, ...).
        output: how the mean becomes the action (`OUTPUTS`): "tanh" (the last layer
            outputs (mean, pre-softplus scale): tanh of the mean) or "clip" (it
            outputs the mean: clipped to [-1, 1], as the env does).
    """

    obs_mean: np.ndarray
    obs_std: np.ndarray
    obs_clip: float
    kernels: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    activation: str
    metadata: dict[str, Any]
    output: str = "tanh"

    @property
    def action_size(self) -> int:
        width = self.kernels[-1].shape[1]
        return width // 2 if self.output == "tanh" else width


_NP_ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0))),
    "relu": lambda x: np.maximum(x, 0),
    "swish": lambda x: x / (1 + np.exp(-x)),
    "tanh": np.tanh,
}


OUTPUTS: dict[str, str] = {
    "tanh": "action = tanh(first action_size outputs of the MLP)",
    "clip": "action = clip(the MLP's action_size outputs, -1, 1)",
}
"""`PolicyWeights.output` -> what the metadata says about it."""


def network_output(weights: PolicyWeights, obs: np.ndarray) -> np.ndarray:
    """The policy network's last layer: (..., obs_size) -> (..., out), for the
    tanh-normal policy the Gaussian's mean then its raw (pre-softplus) scale, each
    action_size wide. Every step in float32, as the JAX policy computes it."""
    x = (np.asarray(obs, np.float32) - weights.obs_mean) / weights.obs_std
    x = np.clip(x, -weights.obs_clip, weights.obs_clip)
    f = _NP_ACTIVATIONS[weights.activation]
    last = len(weights.kernels) - 1
    for i, (w, b) in enumerate(zip(weights.kernels, weights.biases, strict=True)):
        x = x @ w + b
        if i < last:
            x = f(x)
    return x


def act(weights: PolicyWeights, obs: np.ndarray) -> np.ndarray:
    """The deterministic action: (..., obs_size) -> (..., action_size) in [-1, 1].

    Every step in float32, as the JAX policy computes it.
    """
    x = network_output(weights, obs)
    if weights.output == "clip":
        return np.clip(x, -1.0, 1.0).astype(np.float32)
    return np.tanh(x[..., : weights.action_size]).astype(np.float32)


# ----------------------------------------------------------------- from a trained run
def policy_weights(trainer: Any, state: Any, metadata: dict[str, Any]) -> PolicyWeights:
    """The numpy weights of one run's deterministic policy.

    Args:
        trainer: ``fars_jax.ppo.Trainer`` the run was trained with.
        state: that run's (unstacked) ``RunState``.
        metadata: stored with the weights (``run_metadata`` builds it).

    Raises:
        ExportError: the network is not the plain MLP this exporter writes.
    """
    cfg = trainer.config
    # rl_games' Gaussian has its std as a parameter beside the layers: the
    # deterministic policy does not use it
    layers = {k: v for k, v in state.params.policy["params"].items() if k != "log_std"}
    names = sorted(layers, key=lambda n: int(n.rsplit("_", 1)[-1]))
    if any(
        not n.startswith("hidden_") or set(layers[n]) != {"kernel", "bias"}
        for n in names
    ):
        raise ExportError(
            f"cannot export policy layers {names}: only Dense layers (hidden_i with "
            "kernel and bias) are supported"
        )
    size = trainer.env.observation_size
    if cfg.normalize_observations:
        mean = np.asarray(state.normalizer.mean, np.float32)
        std = np.asarray(state.normalizer.std, np.float32)
    else:
        mean, std = np.zeros(size, np.float32), np.ones(size, np.float32)
    clip = cfg.obs_norm_clip if cfg.normalize_observations else None
    return PolicyWeights(
        obs_mean=mean,
        obs_std=std,
        obs_clip=float("inf") if clip is None else float(clip),
        kernels=tuple(np.asarray(layers[n]["kernel"], np.float32) for n in names),
        biases=tuple(np.asarray(layers[n]["bias"], np.float32) for n in names),
        activation=cfg.activation,
        metadata=metadata,
        output=output_of(cfg),
    )


def output_of(config: Any) -> str:
    """`PolicyWeights.output` of a PPOConfig's policy."""
    return "clip" if config.policy_distribution == "normal" else "tanh"


def run_env_overrides(spec: Any, run: int) -> dict[str, Any]:
    """The make() overrides of one run: the folder's, with the run's swept env and
    reward-weight values on top (fuzzy-system and PPO fields are not env settings)."""
    from fars_jax.env.params import ENV_SCALARS, WEIGHT_FIELDS

    swept = spec.runs[run].get("sweep", {})
    env_fields = set(ENV_SCALARS) | set(WEIGHT_FIELDS)
    return {
        **spec.env_overrides,
        **{k: v for k, v in swept.items() if k in env_fields},
    }


def run_metadata(loaded: Any, run: int, source: str) -> dict[str, Any]:
    """What a user of the exported policy needs: the observation it expects, what
    its outputs mean, where it came from (``loaded``: a ``ppo.run.LoadedRun``)."""
    from fars_jax import __version__
    from fars_jax.env.quadrotor import MOTOR_NAMES
    from fars_jax.env.racing import OBS_LAYOUT
    from fars_jax.ppo.run import run_scenario

    env = loaded.trainer.env
    cfg = env.config
    hover = cfg.drone.hover_ctrl
    mapping = {
        "hover": f"u = {hover:.6g} * (1 + a) for a < 0, u = {hover:.6g} + a * "
        f"(1 - {hover:.6g}) for a >= 0",
        "affine": "u = (a + 1) / 2",
    }[cfg.action_mapping]
    r = loaded.spec.runs[run]
    offsets = np.cumsum([0] + [n for _, n in OBS_LAYOUT]).tolist()
    return {
        "format": METADATA_FORMAT,
        "fars_jax_version": __version__,
        "source": source,
        "scenario": run_scenario(loaded.spec, r),
        "run_index": run,
        "reward": r["reward"],
        "seed": r["seed"],
        "iteration": loaded.iteration,
        "weights": loaded.weights,
        "env_overrides": run_env_overrides(loaded.spec, run),
        "control_hz": 1.0 / env.dt,
        "observation": {
            "size": env.observation_size,
            "layout": [
                {"name": name, "start": offsets[i], "size": size}
                for i, (name, size) in enumerate(OBS_LAYOUT)
            ],
            "pos_scale_m": cfg.pos_scale,
            "vel_scale_mps": cfg.vel_scale,
            "angvel_scale_radps": cfg.angvel_scale,
            "clip": cfg.obs_clip,
            "frames": "vectors in the body frame (x forward, y left, z up) unless "
            "named otherwise; rotation is body-to-world, row-major",
        },
        "action": {
            "size": env.action_size,
            "order": list(MOTOR_NAMES),
            "range": [-1.0, 1.0],
            "mapping": cfg.action_mapping,
            "to_motor_command": mapping,
            "motor_command_range": [0.0, 1.0],
            "thrust_max_n": cfg.drone.thrust_max,
            "hover_command": hover,
        },
        "policy": {
            "normalisation": "x = clip((obs - obs_mean) / obs_std, +-obs_clip)",
            "output": OUTPUTS[output_of(loaded.trainer.config)],
            **_sampling(loaded, run),
        },
    }


def _sampling(loaded: Any, run: int) -> dict[str, Any]:
    """How the tanh-normal policy's training noise follows from the network's raw
    scale at the exported iteration: Brax's ``var_scale`` (``action_std_scale``)
    times the ``noise_final`` schedule's factor (1 without one); {} for rl_games'
    Gaussian, whose std is no network output."""
    from fars_jax.ppo.checkpoint import select_run

    trainer = loaded.trainer
    if output_of(trainer.config) != "tanh":
        return {}
    factor = trainer.noise_scale_now(select_run(loaded.states, run))
    scale = trainer.config.action_std_scale * (1.0 if factor is None else float(factor))
    return {
        "std_scale": scale,
        "sampled": "std = std_scale * (softplus(out[action_size:]) + 0.001), "
        "action = tanh(out[:action_size] + std * noise)",
    }


# ----------------------------------------------------------------------- ONNX
def to_onnx(weights: PolicyWeights) -> Any:
    """The policy as an ``onnx.ModelProto``: ``obs`` (N, obs_size) -> ``action``
    (N, action_size), metadata under ``metadata_props[METADATA_KEY]``."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    inits = [
        numpy_helper.from_array(weights.obs_mean, "obs_mean"),
        numpy_helper.from_array(weights.obs_std, "obs_std"),
    ]
    nodes = [
        helper.make_node("Sub", ["obs", "obs_mean"], ["centred"]),
        helper.make_node("Div", ["centred", "obs_std"], ["x0"]),
    ]
    x = "x0"
    if np.isfinite(weights.obs_clip):
        c = np.float32(weights.obs_clip)
        inits += [
            numpy_helper.from_array(np.array(-c, np.float32), "clip_lo"),
            numpy_helper.from_array(np.array(c, np.float32), "clip_hi"),
        ]
        nodes.append(helper.make_node("Clip", [x, "clip_lo", "clip_hi"], ["x0c"]))
        x = "x0c"
    last = len(weights.kernels) - 1
    for i, (w, b) in enumerate(zip(weights.kernels, weights.biases, strict=True)):
        inits += [
            numpy_helper.from_array(w, f"kernel_{i}"),
            numpy_helper.from_array(b, f"bias_{i}"),
        ]
        nodes += [
            helper.make_node("MatMul", [x, f"kernel_{i}"], [f"mm_{i}"]),
            helper.make_node("Add", [f"mm_{i}", f"bias_{i}"], [f"h_{i}"]),
        ]
        x = f"h_{i}"
        if i < last:
            nodes += _onnx_activation(weights.activation, x, f"a_{i}")
            x = f"a_{i}"
    a = weights.action_size
    if weights.output == "clip":
        inits += [
            numpy_helper.from_array(np.array(-1.0, np.float32), "action_lo"),
            numpy_helper.from_array(np.array(1.0, np.float32), "action_hi"),
        ]
        nodes.append(
            helper.make_node("Clip", [x, "action_lo", "action_hi"], ["action"])
        )
    else:
        inits += [
            numpy_helper.from_array(np.array([0], np.int64), "mean_start"),
            numpy_helper.from_array(np.array([a], np.int64), "mean_end"),
            numpy_helper.from_array(np.array([1], np.int64), "mean_axis"),
        ]
        nodes += [
            helper.make_node(
                "Slice", [x, "mean_start", "mean_end", "mean_axis"], ["loc"]
            ),
            helper.make_node("Tanh", ["loc"], ["action"]),
        ]
    n_obs = weights.kernels[0].shape[0]
    graph = helper.make_graph(
        nodes,
        "fars_jax_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", n_obs])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["N", a])],
        initializer=inits,
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", ONNX_OPSET)],
        producer_name="fars_jax",
        doc_string="Deterministic FARS drone-racing policy; metadata_props['"
        f"{METADATA_KEY}'] (JSON) has the observation layout and action mapping.",
    )
    model.ir_version = ONNX_IR_VERSION
    helper.set_model_props(model, {METADATA_KEY: json.dumps(weights.metadata)})
    onnx.checker.check_model(model)
    return model


def _onnx_activation(name: str, x: str, out: str) -> list[Any]:
    from onnx import helper

    if name == "elu":
        return [helper.make_node("Elu", [x], [out], alpha=1.0)]
    if name == "relu":
        return [helper.make_node("Relu", [x], [out])]
    if name == "tanh":
        return [helper.make_node("Tanh", [x], [out])]
    if name == "swish":  # flax's swish is x * sigmoid(x)
        return [
            helper.make_node("Sigmoid", [x], [f"{out}_sig"]),
            helper.make_node("Mul", [x, f"{out}_sig"], [out]),
        ]
    raise ExportError(f"no ONNX form for activation {name!r}")


# ------------------------------------------------------------------ files
def save(weights: PolicyWeights, path: Path, fmt: str) -> None:
    """Write ``weights`` as ``fmt`` ("onnx" or "npz") to ``path``, atomically: a
    temporary file in the same folder, renamed when complete."""
    if fmt == "onnx":
        data = to_onnx(weights).SerializeToString()
    elif fmt == "npz":
        import io

        arrays = {
            "obs_mean": weights.obs_mean,
            "obs_std": weights.obs_std,
            "obs_clip": np.float32(weights.obs_clip),
            "activation": np.array(weights.activation),
            "output": np.array(weights.output),
            # a str array: loads with allow_pickle=False
            METADATA_KEY: np.array(json.dumps(weights.metadata)),
        }
        for i, (w, b) in enumerate(zip(weights.kernels, weights.biases, strict=True)):
            arrays[f"kernel_{i}"] = w
            arrays[f"bias_{i}"] = b
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        data = buf.getvalue()
    else:
        raise ExportError(f"unknown format {fmt!r}; valid: {', '.join(FORMATS)}")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 would hide it from others
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_npz(path: str | Path) -> PolicyWeights:
    """Read an ``.npz`` written by ``fars-export`` (no pickle)."""
    with np.load(path, allow_pickle=False) as z:
        n = sum(1 for k in z.files if k.startswith("kernel_"))
        return PolicyWeights(
            obs_mean=z["obs_mean"],
            obs_std=z["obs_std"],
            obs_clip=float(z["obs_clip"]),
            kernels=tuple(z[f"kernel_{i}"] for i in range(n)),
            biases=tuple(z[f"bias_{i}"] for i in range(n)),
            activation=str(z["activation"]),
            metadata=json.loads(str(z[METADATA_KEY])),
            # files written before rl_games' Gaussian existed: tanh
            output=str(z["output"]) if "output" in z.files else "tanh",
        )


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The metadata of an exported ``.onnx`` or ``.npz`` policy."""
    path = Path(path)
    if path.suffix == ".npz":
        return load_npz(path).metadata
    import onnx

    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    if METADATA_KEY not in props:
        raise ExportError(f"{path} has no {METADATA_KEY!r} metadata: not a fars-export")
    return json.loads(props[METADATA_KEY])


def load_policy(path: str | Path) -> Callable[[np.ndarray], np.ndarray]:
    """``obs (N, obs_size) -> action (N, action_size)`` of an exported policy: ONNX
    through onnxruntime (CPU), ``.npz`` through ``act``."""
    path = Path(path)
    if path.suffix == ".npz":
        weights = load_npz(path)
        return lambda obs: act(weights, obs)
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return lambda obs: session.run(
        ["action"], {"obs": np.asarray(obs, np.float32).reshape(-1, obs.shape[-1])}
    )[0]


def check_writable(path: Path, flag: str = "--out") -> None:
    """Raise ExportError naming the problem when ``path`` cannot be written."""
    parent = path.parent
    if path.is_dir():
        raise ExportError(f"{flag} {path} is a directory; give a file name")
    if not parent.is_dir():
        raise ExportError(
            f"{flag} {path}: folder {parent} does not exist; create it or choose "
            "another path"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ExportError(
            f"{flag} {path}: folder {parent} is not writable; choose another path"
        )


def select_loaded_run(
    run_dir: Path, run: int, iteration: int | None = None, weights: str | None = None
):
    """``(LoadedRun, RunState of run ``run``)`` of a fars-train folder, flying its
    ``weights`` (`fars_jax.ppo.run.resolve_weights`; None: its trained policy).

    Raises:
        ExportError: no folder/config/checkpoint, ``run`` out of range (the
            message lists the runs), or average weights the runs did not keep.
    """
    from fars_jax.ppo.checkpoint import CheckpointError, read_json, select_run
    from fars_jax.ppo.run import CONFIG_FILE, SweepSpec, load_run

    hint = "pass a folder written by fars-train (with config.json and checkpoints/)"
    try:
        spec = SweepSpec.from_dict(read_json(run_dir / CONFIG_FILE))
    except CheckpointError as err:
        raise ExportError(f"{err}; {hint}") from None
    runs = spec.runs
    if not 0 <= run < len(runs):
        listing = ", ".join(
            f"{i}: {r['reward']}/seed{r['seed']}" for i, r in enumerate(runs)
        )
        raise ExportError(
            f"--run {run} is out of range: {run_dir} has {len(runs)} run(s) "
            f"({listing}); pass --run 0..{len(runs) - 1}"
        )
    if not (run_dir / "checkpoints").is_dir():
        # checked here: opening the checkpoint manager would create the folder
        raise ExportError(f"no checkpoint found in {run_dir / 'checkpoints'}; {hint}")
    try:
        loaded = load_run(run_dir, iteration=iteration, weights=weights)
    except CheckpointError as err:
        raise ExportError(f"{err}; {hint}") from None
    except ValueError as err:  # weights
        raise ExportError(str(err)) from None
    return loaded, select_run(loaded.states, run)


# ------------------------------------------------------------------------ CLI
def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fars-export",
        description="Export one run's deterministic policy (normalisation included) "
        "as ONNX or as an .npz of weights (fars_jax.export.act flies it); docs/"
        "export.md describes the inputs and outputs.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("dir", type=Path, help="a fars-train output folder")
    p.add_argument("--run", type=int, default=0, help="run index (config.json runs)")
    p.add_argument(
        "--iteration", type=int, default=None, help="checkpoint (default: latest)"
    )
    from fars_jax.ppo.run import POLICY_WEIGHTS

    p.add_argument(
        "--weights",
        choices=POLICY_WEIGHTS,
        default=None,
        help="the policy's last weights, or their moving average (runs trained "
        "with policy_average); default: the average where the run kept one, else "
        "the last",
    )
    p.add_argument(
        "--format", choices=FORMATS, default=None, help="default: from --out's suffix"
    )
    p.add_argument("--out", type=Path, required=True, help="FILE.onnx or FILE.npz")
    return p


def export_main(argv: Sequence[str] | None = None) -> None:
    """Entry point of ``fars-export``; bad input exits 2 with one line, writing
    nothing."""
    p = _parser()
    args = p.parse_args(argv)
    fmt = args.format or args.out.suffix.lstrip(".")
    try:
        if fmt not in FORMATS:
            raise ExportError(
                f"cannot tell the format of --out {args.out}; pass --format onnx|npz "
                "or end the name in .onnx or .npz"
            )
        check_writable(args.out)
        loaded, state = select_loaded_run(
            args.dir, args.run, args.iteration, args.weights
        )
        meta = run_metadata(loaded, args.run, str(args.dir))
        weights = policy_weights(loaded.trainer, state, meta)
        save(weights, args.out, fmt)
    except ImportError as err:
        print(f"error: {err}; pip install 'fars-jax[export]'", file=sys.stderr)
        raise SystemExit(2) from None
    except ExportError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    print(
        f"wrote {args.out} ({fmt}: run {args.run} {meta['reward']}/seed{meta['seed']}"
        f", iteration {meta['iteration']}, {meta['weights']} weights, "
        f"{meta['scenario']})",
        file=sys.stderr,
    )


if __name__ == "__main__":
    export_main()
