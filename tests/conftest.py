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
