"""Suite-wide settings: CPU only, and a persistent compilation cache for the session.

MJX programs take tens of seconds to compile on CPU; several tests build the same
programs (same model, same sizes), so a cache shared by the whole run saves minutes.
"""

from __future__ import annotations

import os
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402

_CACHE = os.environ.get("FARS_TEST_JAX_CACHE") or tempfile.mkdtemp(
    prefix="fars-jax-cache-"
)
jax.config.update("jax_compilation_cache_dir", _CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def run_on_forced_devices(script: str, *args: str, devices: int, timeout: int = 600):
    """``python -c script *args`` in a subprocess whose CPU backend has ``devices``
    host devices (XLA's flag must be set before JAX starts, hence the subprocess).
    Returns the CompletedProcess (text stdout/stderr)."""
    import subprocess
    import sys

    env = {
        **os.environ,
        "JAX_PLATFORMS": "cpu",
        "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
    }
    return subprocess.run(
        [sys.executable, "-c", script, *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
