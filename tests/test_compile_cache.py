"""The command line's persistent cache of compiled JAX programs (``cli.use_compilation_cache``)."""

import os
import subprocess
import sys

import jax

from bayes_gpdm.cli import CACHE_ENV, compilation_cache_dir


def test_cache_folder_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv(CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compilation_cache_dir() == tmp_path / "xdg" / "bayes_gpdm" / f"jax-{jax.__version__}"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert compilation_cache_dir() == tmp_path / "home" / ".cache" / "bayes_gpdm" / (
        f"jax-{jax.__version__}"
    )
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "mine"))
    assert compilation_cache_dir() == tmp_path / "mine"
    for off in ("off", "OFF", "0", "none"):
        monkeypatch.setenv(CACHE_ENV, off)
        assert compilation_cache_dir() is None


_PROGRAM = """
import sys
import jax, jax.numpy as jnp
from bayes_gpdm.cli import use_compilation_cache
print(use_compilation_cache())
def slow_to_compile(x):  # 200 unrolled steps: compiles in well over CACHE_MIN_COMPILE_S
    for _ in range(200):
        x = jnp.sin(x @ x.T) @ x
    return x
jax.jit(slow_to_compile)(jnp.ones((7, 3))).block_until_ready()
jax.jit(lambda x: x + 1)(jnp.ones(3)).block_until_ready()  # quick: not kept
"""


def _run(env):
    env = {k: v for k, v in env.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    out = subprocess.run(
        [sys.executable, "-c", _PROGRAM], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_a_process_keeps_its_programs_in_the_cache_folder(tmp_path):
    env = {**os.environ, CACHE_ENV: str(tmp_path / "cache")}
    assert _run(env) == str(tmp_path / "cache")
    entries = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert any("slow_to_compile" in e for e in entries), entries
    assert not any("jit__lambda" in e for e in entries), entries
    # off: nothing written, the function says so
    env = {**os.environ, CACHE_ENV: "off", "XDG_CACHE_HOME": str(tmp_path / "xdg")}
    assert _run(env) == "None"
    assert not (tmp_path / "xdg").exists()


def test_a_cache_set_by_the_user_is_kept(tmp_path):
    env = {**os.environ, CACHE_ENV: str(tmp_path / "ours")}
    env["JAX_COMPILATION_CACHE_DIR"] = str(tmp_path / "theirs")
    out = subprocess.run(
        [sys.executable, "-c", _PROGRAM], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == str(tmp_path / "theirs")
    assert not (tmp_path / "ours").exists() and any((tmp_path / "theirs").iterdir())
