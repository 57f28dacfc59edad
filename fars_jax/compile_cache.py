"""JAX's persistent compilation cache for ``fars-train`` and ``fars-eval``.

A paper-size training program takes 20-40 s to compile on a GPU (more on a CPU), and
most programs come back: a resumed or continued run (``--resume``, ``--from``), the
evaluation after training, Medium after Easy (the same gate size: the same program),
an ablation that changes only traced weights. With the cache a program compiled once
is loaded in a few seconds by every later process (docs/PERFORMANCE.md has the
measurements).

Where (the first that applies): the CLI's ``--compile-cache DIR|off``; the environment
variable ``FARS_JAX_COMPILE_CACHE`` (a folder, or ``off``); a cache JAX already has
(``JAX_COMPILATION_CACHE_DIR``, or set in code); else
``$XDG_CACHE_HOME/fars_jax/xla`` (default ``~/.cache/fars_jax/xla``). Where the
``filelock`` package is installed, a cache JAX's defaults leave unbounded is capped at
``DEFAULT_MAX_BYTES`` (least recently used entries go first; JAX needs filelock for
that); else it grows (a few MB a program) until deleted. ``fars_jax.bench`` does not
use it: it measures compilation.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

ENV_VAR = "FARS_JAX_COMPILE_CACHE"
OFF = "off"
DEFAULT_MAX_BYTES = 4 * 1024**3


class CompileCacheError(ValueError):
    """The cache folder cannot be used (the message says why and what to pass)."""


def default_cache_dir(environ: Mapping[str, str] | None = None) -> Path:
    """``$XDG_CACHE_HOME/fars_jax/xla``, else ``~/.cache/fars_jax/xla``."""
    env = os.environ if environ is None else environ
    base = env.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fars_jax" / "xla"


def resolve_cache_dir(
    flag: str | None,
    configured: str | None,
    environ: Mapping[str, str] | None = None,
) -> str | None:
    """The cache folder to use, or None for none.

    Args:
        flag: ``--compile-cache`` (a folder or ``off``), None when not given.
        configured: the folder JAX is already configured with
            (``jax.config.jax_compilation_cache_dir``), None if none.
        environ: the environment (default ``os.environ``).
    """
    env = os.environ if environ is None else environ
    for choice in (flag, env.get(ENV_VAR) or None):
        if choice is not None:
            return None if choice.strip().lower() == OFF else choice
    if configured:
        return configured
    return str(default_cache_dir(env))


def _check_writable(directory: str, source: str) -> None:
    """Raise CompileCacheError unless ``directory`` is (or can be made) a writable
    folder; makes it."""
    path = Path(directory).expanduser()
    if path.exists() and not path.is_dir():
        raise CompileCacheError(
            f"{source} {directory} is a file, not a folder; give a folder or 'off'"
        )
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise CompileCacheError(
            f"{source} {directory} cannot be created ({err.strerror}); give another "
            f"folder or 'off'"
        ) from err
    if not os.access(path, os.W_OK | os.X_OK):
        raise CompileCacheError(
            f"{source} {directory} is not writable; give another folder or 'off'"
        )


def enable_compile_cache(flag: str | None = None) -> str | None:
    """Point JAX's persistent compilation cache at the resolved folder (made if
    missing) before anything is compiled; returns it, or None when off.

    Raises:
        CompileCacheError: the folder is a file, cannot be made or is not writable.
    """
    import jax

    configured = jax.config.jax_compilation_cache_dir
    directory = resolve_cache_dir(flag, configured)
    if directory is None:
        if configured:
            jax.config.update("jax_compilation_cache_dir", None)
        return None
    source = (
        "--compile-cache"
        if flag is not None
        else (ENV_VAR if os.environ.get(ENV_VAR) else "the compilation cache")
    )
    _check_writable(directory, source)
    if directory != configured:
        jax.config.update("jax_compilation_cache_dir", directory)
    if jax.config.jax_compilation_cache_max_size == -1 and _has_filelock():
        # JAX's default is unbounded; its size limit needs filelock (without it
        # JAX turns the whole cache off, so the limit is set only where it works)
        jax.config.update("jax_compilation_cache_max_size", DEFAULT_MAX_BYTES)
    return directory


def _has_filelock() -> bool:
    import importlib.util

    return importlib.util.find_spec("filelock") is not None
