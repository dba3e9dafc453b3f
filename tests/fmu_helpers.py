"""The lab's lift FMU (tests/fmu_lift/: lift.c against FMPy's FMI 2.0 headers, its
modelDescription.xml, the profile that puts it on the forklift's bench), built here with
the system's C compiler, and FMUs made from it with one thing changed (the tests of the
loader's one-line errors)."""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import fmpy

HERE = Path(__file__).resolve().parent / "fmu_lift"
HEADERS = Path(fmpy.__file__).parent / "c-code"


def build_lift(out_dir: Path) -> Path:
    """Compile lift.c (cc -O2 -shared) and zip it with its modelDescription: lift.fmu in
    ``out_dir``, beside a copy of the profile lift.yaml."""
    out_dir.mkdir(parents=True, exist_ok=True)
    so = out_dir / "lift.so"
    cc = shutil.which("cc")
    assert cc, "no C compiler 'cc' on PATH: the lab's lift FMU is built by the test"
    subprocess.run([cc, "-O2", "-shared", "-fPIC", "-Wall", "-Werror", f"-I{HEADERS}",
                    "-o", str(so), str(HERE / "lift.c"), "-lm"], check=True)
    fmu = out_dir / "lift.fmu"
    write_fmu(fmu, (HERE / "modelDescription.xml").read_text(), so)
    shutil.copy(HERE / "lift.yaml", out_dir / "lift.yaml")
    return fmu


def write_fmu(path: Path, md_text: str | None, so: Path) -> Path:
    """An FMU archive: ``md_text`` as modelDescription.xml (None: none) and the library."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
        if md_text is not None:
            zf.writestr("modelDescription.xml", md_text)
        zf.write(so, "binaries/linux64/lift.so")
    return path


def variant(built: Path, out_dir: Path, old: str, new: str, name: str = "lift.fmu") -> Path:
    """A copy of the built lift FMU (and its profile) whose modelDescription has ``old``
    replaced by ``new`` (``old`` must occur)."""
    md = (HERE / "modelDescription.xml").read_text()
    assert old in md, old
    out_dir.mkdir(parents=True, exist_ok=True)
    shutil.copy(built.parent / "lift.yaml", out_dir / "lift.yaml")
    return write_fmu(out_dir / name, md.replace(old, new), built.parent / "lift.so")
