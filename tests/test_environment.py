"""The locked environment: what `make setup` installs is what uv.lock holds, and no more.

`make test-latest` runs the suite outside the lock (MMV_UNLOCKED=1): the checks of the venv
against the lock then skip, and everything else runs.
"""

import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
LOCK = tomllib.loads((ROOT / "uv.lock").read_text())
UNLOCKED = os.environ.get("MMV_UNLOCKED") == "1"


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _locked_versions() -> dict[str, set[str]]:
    out: dict[str, set[str]] = {}
    for package in LOCK["package"]:
        out.setdefault(_normal(package["name"]), set()).add(package["version"])
    return out


@pytest.mark.skipif(UNLOCKED, reason="make test-latest runs outside the lock")
def test_every_installed_package_is_the_locked_version():
    locked = _locked_versions()
    installed = {_normal(d.metadata["Name"]): d.version
                 for d in importlib.metadata.distributions()}
    strays = {n: v for n, v in installed.items() if n not in locked}
    assert not strays, f"installed but not in uv.lock: {strays}"
    moved = {n: (v, sorted(locked[n])) for n, v in installed.items() if v not in locked[n]}
    assert not moved, f"installed at a version uv.lock does not hold: {moved}"
    # And what the suite leans on is there at all.
    for name in ("mmv", "numpy", "scipy", "opencv-contrib-python-headless", "pytest", "mypy",
                 "ruff", "uv"):
        assert name in installed, name


def test_the_lock_matches_pyproject():
    uv = shutil.which("uv", path=str(Path(sys.executable).parent)) or shutil.which("uv")
    if uv is None:
        pytest.skip("uv is not installed here")
    proc = subprocess.run([uv, "lock", "--check", "--offline"], cwd=ROOT, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr


def test_the_lock_covers_every_promised_python():
    # README: Python 3.10 and newer on Debian/Ubuntu (Linux x86-64 and arm64).
    assert LOCK["requires-python"] == ">=3.10"
    numpy_wheels = [w["url"] for p in LOCK["package"] if p["name"] == "numpy"
                    for w in p.get("wheels", [])]
    for tag in ("cp310", "cp311", "cp312", "cp313", "cp314"):
        for machine in ("x86_64", "aarch64"):
            assert any(f"-{tag}-{tag}-manylinux" in u and u.endswith(f"{machine}.whl")
                       for u in numpy_wheels), (tag, machine)


def test_make_setup_bootstraps_the_locked_uv():
    # The Makefile's UV_PIN script turns uv.lock's uv into a pip requirement with hashes.
    makefile = (ROOT / "Makefile").read_text()
    script = makefile.split("define UV_PIN\n", 1)[1].split("\nendef", 1)[0]
    proc = subprocess.run([sys.executable, "-c", script, str(ROOT / "uv.lock")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    (uv,) = [p for p in LOCK["package"] if p["name"] == "uv"]
    requirement = proc.stdout.split()
    assert requirement[0] == f"uv=={uv['version']}"
    hashes = {w["hash"] for w in uv["wheels"]} | {uv["sdist"]["hash"]}
    assert requirement[1:] and {h.removeprefix("--hash=") for h in requirement[1:]} <= hashes


def test_the_suite_runs_without_open3d(tmp_path):
    # As on Python 3.13 and newer, where Open3D has no wheels: the tests of the modules that
    # use it pass with it hidden, and those that need it skip.
    modules = ["tests/mmv/cli/test_cli_measure.py", "tests/mmv/test_measure.py",
               "tests/calibration/test_metrics.py"]
    env = dict(os.environ, MMV_HIDE_OPEN3D="1")
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                           "-rs", *modules], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=3600)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert re.search(r"\d+ passed", proc.stdout)
    skipped = [line for line in proc.stdout.splitlines() if line.startswith("SKIPPED")]
    assert skipped and all("open3d" in line for line in skipped), skipped
