"""Shared fixtures: the float dtype under test, 64-bit JAX, a configured run, the CLI.

Compiled programs are cached on disk for the session (JAX's persistent compilation cache in
a temporary folder, removed at exit; also set in the environment, so the notebook kernels
and CLI subprocesses of the tests share it): most tests build a scene of the same sizes, and
each new scene's step is otherwise compiled again (tens of seconds on 2 cores)."""
import atexit
import contextlib
import io
import os
import shutil
import tempfile
from pathlib import Path

_CACHE = os.environ.get("JAX_COMPILATION_CACHE_DIR") or tempfile.mkdtemp(prefix="jsph-tests-jax-")
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    atexit.register(shutil.rmtree, _CACHE, ignore_errors=True)
os.environ["JAX_COMPILATION_CACHE_DIR"] = _CACHE
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import jax  # noqa: E402  (after the cache settings, which JAX reads from the environment)
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_compilation_cache_dir", _CACHE)  # in case a plugin imported JAX first

from jsph import cli, config, rollout, scenes  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DTYPES = ("float32", "float64")


@pytest.fixture(params=DTYPES)
def dtype(request):
    """The float dtype under test; float64 runs inside ``jax.enable_x64(True)``."""
    with jax.enable_x64(request.param == "float64"):
        yield jnp.dtype(request.param)


@pytest.fixture(scope="module")
def x64():
    """64-bit JAX for a whole test module (gradient checks against finite differences)."""
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)


def load_benchmark(name: str):
    """The module ``benchmarks/NAME.py`` (its functions are what the tests assert on)."""
    import importlib.util
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def simulate_config(path=None, overrides=(), t_end=None, text=None, preset=None):
    """Build the scene of ``configs/PATH`` (or of TOML ``text``) with a preset's and ``--set``
    overrides and run it to ``t_end`` (default: the config's): ``(scene, final, trajectory)``;
    a fault is returned in ``trajectory.fault``, not raised."""
    if text is not None:
        cfg = config.loads(text, list(overrides), preset=preset)
    else:
        cfg = config.load(ROOT / "configs" / (path or "dam_break.toml"), list(overrides),
                          preset=preset)
    scene = scenes.build(cfg)
    final, traj = rollout.simulate(scene, t_end=t_end, progress=False, raise_on_fault=False)
    return scene, final, traj


@pytest.fixture(scope="session")
def simulate():
    """:func:`simulate_config` as a fixture (session-scoped, usable by module fixtures)."""
    return simulate_config


@pytest.fixture(scope="session")
def dam_break_one_second():
    """The default dam break (configs/dam_break.toml) to 1 s, run once per session:
    ``(scene, final, trajectory)``."""
    return simulate_config("dam_break.toml", t_end=1.0)


def wall_gap(scene, traj):
    """Smallest distance of a moving particle to a tank wall plane (side walls and bed)
    over all frames of ``traj``, m."""
    pos = traj.stacked_frames()["position"][:, : scene.static.n_moving]
    width = scene.geometry.tank_width
    return float(np.minimum(np.minimum(pos[..., 0], width - pos[..., 0]), pos[..., 1]).min())


@pytest.fixture(scope="session")
def min_wall_gap():
    """:func:`wall_gap` as a fixture."""
    return wall_gap


def _jsph_run(*args) -> tuple[int, str]:
    """``jsph run ARGS`` in this process: (exit code, stderr); stdout is dropped."""
    stderr = io.StringIO()
    with contextlib.redirect_stderr(stderr), contextlib.redirect_stdout(io.StringIO()):
        code = cli.main(["run", *args])
    return code, stderr.getvalue()


@pytest.fixture(scope="session")
def jsph_run():
    """The ``jsph run`` command line called in-process (session-scoped, so hypothesis tests
    may use it)."""
    return _jsph_run
