"""The package as ``pip install .`` builds it: the wheel carries the profiles (the data package
``profiles``, beside ``hil``), the sensor types and the DBCs, and a bare profile name resolves
inside the installed package, with no checkout on the path. Built once per test run (some
seconds), from a copy of the source tree without the ignored build products (build/,
*.egg-info), as a fresh clone would build it."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ("forklift.yaml", "wheel_loader.yaml", "sensors.yaml", "forklift.dbc", "wheel_loader.dbc")


@pytest.fixture(scope="module")
def unpacked_wheel(tmp_path_factory):
    d = tmp_path_factory.mktemp("wheel")
    src = d / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".git", ".venv", "build", "*.egg-info", "__pycache__", ".pytest_cache", "out", "cache",
        "*.nbi", "*.nbc"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(d), str(src)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    (whl,) = d.glob("hil_bench_bridge-*.whl")
    with zipfile.ZipFile(whl) as z:
        names = z.namelist()
        z.extractall(d / "site")
    return d / "site", names


def test_the_wheel_ships_the_profiles_and_no_checkout_folders(unpacked_wheel):
    _site, names = unpacked_wheel
    for f in SHIPPED:
        assert f"profiles/{f}" in names
    tops = {n.split("/")[0] for n in names}
    assert {"hil", "plant", "drivers", "profiles"} <= tops
    assert not tops & {"tests", "bench", "docs", "examples"}     # the checkout's own folders


def test_installed_package_finds_its_profiles_from_any_directory(unpacked_wheel, tmp_path):
    site, _names = unpacked_wheel
    # the unpacked wheel first on the path, run from an empty directory (-P: not the cwd)
    code = (
        "import sys; sys.path.insert(0, sys.argv[1])\n"
        "import hil, cantools\n"
        "from pathlib import Path\n"
        "assert Path(hil.__file__).is_relative_to(sys.argv[1]), hil.__file__\n"
        "from hil.profiles import PROFILE_DIR, load_profile\n"
        "from hil.config.channels import build_channels\n"
        "from hil.contract.dbc import contract_for\n"
        "assert PROFILE_DIR.is_relative_to(sys.argv[1]), PROFILE_DIR\n"
        "assert PROFILE_DIR == Path(sys.argv[1]) / 'profiles', PROFILE_DIR\n"
        "from hil.profiles import shipped_profiles\n"
        "assert {'forklift', 'wheel_loader', 'forklift_ecu'} <= set(shipped_profiles())\n"
        "for name in ('forklift', 'wheel_loader'):\n"
        "    prof = load_profile(name)\n"
        "    assert Path(prof.path).is_relative_to(sys.argv[1]), prof.path\n"
        "    assert build_channels(prof)\n"
        "    shipped = cantools.database.load_file(str(PROFILE_DIR / f'{name}.dbc'))\n"
        "    built = contract_for(prof, warn=lambda m: None)\n"
        "    assert sorted(m.frame_id for m in shipped.messages) == sorted(f.frame_id for f in built.frames)\n"
        "print('ok')\n")
    r = subprocess.run([sys.executable, "-P", "-c", code, str(site)], cwd=tmp_path,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr[-2000:]
