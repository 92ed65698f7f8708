"""An installed kinpoly (a wheel, not this checkout) carries the weights its commands load by default."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from kinpoly import __version__
from kinpoly.cli import main as cli

ROOT = Path(__file__).resolve().parents[1]


def _defaults() -> list[Path]:
    """Every file a command loads when no checkpoint is given."""
    return [cli.SHIPPED_UHC, *cli.SHIPPED_UHC_FOR.values(), cli.SHIPPED_KIN, *cli.SHIPPED_KIN_FOR.values(),
            cli.SHIPPED_KIN_NO_RL, cli.SHIPPED_KIN_SL, cli.SHIPPED_BASELINES / "posereg.pt",
            cli.SHIPPED_BASELINES / "egopose.pt"]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel built from a copy of the source (pip, no network: the environment's setuptools)."""
    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "source"
    source.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, source / name)
    shutil.copytree(ROOT / "src", source / "src", ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                          str(source), "-w", str(tmp / "dist")], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    (built,) = (tmp / "dist").glob(f"kinpoly-{__version__}-*.whl")
    return built


def test_the_wheel_holds_every_default_file_and_not_the_whole_record(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    package = Path(cli.__file__).resolve().parents[1]
    for path in _defaults():
        assert path.is_file(), path
        assert path.relative_to(package.parent).as_posix() in names, path
    assert "kinpoly/data/demo_avoid.npz" in names
    assert "kinpoly/checkpoints/uhc/uhc_mcp.pt" not in names  # an earlier controller: the source tree only
    assert wheel.stat().st_size < 60e6


def test_the_installed_package_runs_the_demo_from_its_own_weights(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    script = ("import json, sys, kinpoly; from kinpoly.cli import main as cli; "
              "print(json.dumps([kinpoly.__file__, str(cli.SHIPPED_KIN)]), file=sys.stderr); "
              "sys.exit(cli.main(sys.argv[1:]))")
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-c", script, "demo", "--out", str(out), "--width", "160", "--height",
                          "120", "--json"], capture_output=True, text=True, timeout=600, cwd=tmp_path,
                         env={**os.environ, "PYTHONPATH": str(site)})
    assert res.returncode == 0, res.stderr
    module, kin = json.loads(res.stderr.splitlines()[0])
    assert Path(module).is_relative_to(site) and Path(kin).is_relative_to(site)
    report = json.loads(res.stdout)
    assert report["frames"] == 165 and report["synthetic"] is True and report["resets"] >= 0
    assert (out / "demo_estimate.npz").is_file() and (out / "demo_estimate.mp4").stat().st_size > 1000
