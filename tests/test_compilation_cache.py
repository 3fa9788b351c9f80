"""The command line's persistent XLA cache: where it is, when it is left alone, and that JAX really writes there."""

import os
import subprocess
import sys

from demaddpg.tools.compilation_cache import compilation_cache_dir


def test_the_cache_lives_under_the_users_cache_home_unless_told_otherwise(tmp_path):
    home = str(tmp_path / "home")
    assert compilation_cache_dir({"XDG_CACHE_HOME": home}) == os.path.join(home, "demaddpg", "xla")
    assert compilation_cache_dir({"XDG_CACHE_HOME": home, "DEMADDPG_XLA_CACHE": str(tmp_path / "mine")}) == \
        str(tmp_path / "mine")
    for off in ("off", "OFF", "0", "false", "no", "none"):
        assert compilation_cache_dir({"DEMADDPG_XLA_CACHE": off}) is None
    # JAX's own setting, from the environment or made earlier in the process (a test suite's), wins.
    assert compilation_cache_dir({"JAX_COMPILATION_CACHE_DIR": "/elsewhere", "DEMADDPG_XLA_CACHE": "/x"}) is None
    assert compilation_cache_dir({"XDG_CACHE_HOME": home}, configured="/already") is None
    assert compilation_cache_dir({"HOME": home}).endswith(os.path.join("demaddpg", "xla"))


def test_a_command_line_process_writes_its_compiled_programs_to_the_cache(tmp_path):
    cache_home = tmp_path / "cache_home"
    script = ("import jax, jax.numpy as jnp\n"
              "from demaddpg.tools.compilation_cache import use_compilation_cache\n"
              "print(use_compilation_cache())\n"
              "jax.jit(lambda x: jnp.sin(x) * 2.0)(jnp.ones(3)).block_until_ready()\n")
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COMPILATION_CACHE", "DEMADDPG_XLA"))}
    env.update(XDG_CACHE_HOME=str(cache_home), JAX_PLATFORMS="cpu", JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True).stdout
    cache = cache_home / "demaddpg" / "xla"
    assert out.strip() == str(cache)
    assert [f for f in os.listdir(cache) if f.startswith("jit__lambda")]  # the program compiled above
    other_home = tmp_path / "other_home"
    off = subprocess.run([sys.executable, "-c", script],
                         env={**env, "XDG_CACHE_HOME": str(other_home), "DEMADDPG_XLA_CACHE": "off"},
                         capture_output=True, text=True, check=True).stdout
    assert off.strip() == "None" and not other_home.exists()
