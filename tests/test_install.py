"""The package as a user installs it: a wheel built from this tree, installed (not editable) into
a fresh virtual environment, run from a folder outside the repository, so that the default scene
and the shipped weights can only come from the package data.

No download: the wheel is built without build isolation (the dev extra brings setuptools), and
the new environment sees the dependencies of the running one through a .pth file written after
the install (so pip never sees, let alone touches, the running environment's packages).
"""

import json
import os
import shutil
import subprocess
import sys
import sysconfig

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(cmd, cwd, env=None, timeout=600):
    p = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True, text=True,
                       timeout=timeout)
    assert p.returncode == 0, (cmd, p.stdout[-2000:], p.stderr[-3000:])
    return p


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(python, lgas, environment variables, a working folder outside the repository)."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"  # a clean copy: the build writes build/ and *.egg-info beside the sources
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(os.path.join(ROOT, name), src / name)
    shutil.copytree(os.path.join(ROOT, "lgas_jax"), src / "lgas_jax",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
          "-w", tmp / "dist", src], cwd=tmp)
    wheels = list((tmp / "dist").glob("lgas_jax-*.whl"))
    assert len(wheels) == 1
    venv = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=tmp)
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index",
          "-q", wheels[0]], cwd=tmp)
    site = _run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                cwd=tmp).stdout.strip()
    deps = sorted({sysconfig.get_paths()[k] for k in ("purelib", "platlib")})
    with open(os.path.join(site, "_running_env_deps.pth"), "w") as f:
        f.write("\n".join(deps) + "\n")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["JAX_PLATFORMS"] = "cpu"
    work = tmp / "elsewhere"
    work.mkdir()
    return python, venv / "bin" / "lgas", env, work


@pytest.mark.slow
def test_installed_wheel_runs_outside_the_repository(installed):
    python, lgas, env, work = installed
    where = _run([python, "-c", "import lgas_jax; print(lgas_jax.__file__)"], work, env)
    path = where.stdout.strip()
    assert path.startswith(str(python.parent.parent)) and "site-packages" in path, path
    assert not path.startswith(ROOT)
    p = _run([lgas, "demo", "--help"], work, env)
    assert "usage: lgas demo" in p.stdout and "scene.glb" in p.stdout
    assert "usage: lgas sense" in _run([lgas, "sense", "--help"], work, env).stdout
    # a tiny episode: the embedded scene (assets/) and the shipped ROI-ScoreNet (weights/)
    p = _run([lgas, "demo", "--width", "64", "--height", "36", "--out", "demo", "--no-progress"],
             work, env)
    s = json.loads((work / "demo" / "summary.json").read_text())
    assert s["anchor"]["label"] == "purple pringles can" and s["unique_viewpoints"] >= 1
    for f in s["files"].values():
        assert (work / "demo" / f).is_file(), f
    assert not os.path.exists(os.path.join(ROOT, "demo"))  # nothing written into the repository
