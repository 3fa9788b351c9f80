"""The command line's persistent XLA cache: compiled programs kept between processes (`use_compilation_cache`)."""

from __future__ import annotations

import os


XLA_CACHE_ENV = "DEMADDPG_XLA_CACHE"
"""Where the command line keeps compiled programs: a directory, or `off` (unset: `compilation_cache_dir`'s default)."""

XLA_CACHE_MAX_BYTES = 4 * 2**30
"""The cache's size bound; JAX deletes the least recently used programs beyond it."""


def compilation_cache_dir(environ: dict[str, str] | None = None, configured: str | None = None) -> str | None:
    """The persistent XLA cache the command line uses, or None to leave JAX as it is: None where JAX's own
    `JAX_COMPILATION_CACHE_DIR` or an earlier `jax.config` setting (`configured`) names one, or where
    `DEMADDPG_XLA_CACHE=off`; else that variable's directory, by default `$XDG_CACHE_HOME/demaddpg/xla`
    (`~/.cache/demaddpg/xla`)."""
    environ = os.environ if environ is None else environ
    if environ.get("JAX_COMPILATION_CACHE_DIR") or configured:
        return None
    setting = environ.get(XLA_CACHE_ENV, "").strip()
    if setting.lower() in ("off", "0", "false", "no", "none"):
        return None
    if setting:
        return os.path.abspath(os.path.expanduser(setting))
    home = environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(home, "demaddpg", "xla")


def use_compilation_cache() -> str | None:
    """Keep compiled programs across processes (`compilation_cache_dir`): resuming a run, evaluating it, or a
    sweep's next unit of the same shape loads its programs instead of compiling them again (the evaluation of a
    paper-budget run: 37 s, then 13 s). Programs that compile in under a second are not kept (JAX's default)."""
    import jax

    path = compilation_cache_dir(configured=jax.config.jax_compilation_cache_dir)
    if path is not None:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_compilation_cache_max_size", XLA_CACHE_MAX_BYTES)
    return path


__all__ = ["XLA_CACHE_ENV", "XLA_CACHE_MAX_BYTES", "compilation_cache_dir", "use_compilation_cache"]
