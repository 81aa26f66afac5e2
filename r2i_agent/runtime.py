"""Process-wide JAX settings the face turns on: the persistent XLA compilation cache.

Compiling the train step takes 40 s to 2 min on a 2-core CPU (``benchmarks/speed.py``), and
building an agent compiles its initialiser (about 10 s for the paper presets). JAX can keep
compiled executables on disk; with that cache a second run of the same config compiles
nothing. ``R2I`` enables it on first use, in ``$XDG_CACHE_HOME/r2i-agent/xla`` (default
``~/.cache/r2i-agent/xla``), unless the user chose otherwise:

* ``JAX_COMPILATION_CACHE_DIR`` set, or ``jax.config.jax_compilation_cache_dir`` already
  set: that cache is used as it is;
* ``R2I_XLA_CACHE=0``: no persistent cache; ``R2I_XLA_CACHE=/some/dir``: that folder.
"""

from __future__ import annotations

import os
import pathlib

import jax

_DONE = False


def default_cache_dir() -> pathlib.Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base) / "r2i-agent" / "xla"


def enable_compilation_cache() -> str | None:
    """Turn on JAX's persistent compilation cache (once per process); return its folder."""
    global _DONE
    current = jax.config.jax_compilation_cache_dir or os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if _DONE or current:
        _DONE = True
        return current or None
    _DONE = True
    choice = os.environ.get("R2I_XLA_CACHE", "")
    if choice.strip().lower() in ("0", "false", "no", "off"):
        return None
    folder = pathlib.Path(choice) if choice else default_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home: run without the cache
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    # Cache the initialiser's and train step's compiles (seconds each), not the tiny ones.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return str(folder)
