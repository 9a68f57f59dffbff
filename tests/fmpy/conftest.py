"""Builds and packages quadrotor.fmu once per test session (cargo is a no-op when fresh)."""

import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FMU = Path(os.environ.get("QUADHIL_FMU", ROOT / "target" / "fmu" / "quadrotor.fmu"))
BIN = ROOT / "target" / "release"


@pytest.fixture(scope="session")
def fmu_path() -> Path:
    if "QUADHIL_FMU" not in os.environ:
        subprocess.run(["cargo", "build", "--release", "-q", "-p", "plant-fmu"], cwd=ROOT, check=True)
        subprocess.run([str(BIN / "package-fmu"), str(FMU)], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    assert FMU.is_file(), f"{FMU} was not built"
    return FMU


@pytest.fixture(scope="session")
def fmu2_path(fmu_path) -> Path:
    """The FMI 2.0 FMU of the same build (next to the FMI 3.0 one)."""
    path = Path(os.environ.get("QUADHIL_FMU2", FMU.with_name("quadrotor-fmi2.fmu")))
    if "QUADHIL_FMU2" not in os.environ:
        subprocess.run([str(BIN / "package-fmu"), "--fmi-version", "2", str(path)], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    assert path.is_file(), f"{path} was not built"
    return path


@pytest.fixture(scope="session", params=["3.0", "2.0"])
def any_fmu_path(request, fmu_path, fmu2_path) -> Path:
    """Each FMI version's FMU in turn."""
    return fmu_path if request.param == "3.0" else fmu2_path


@pytest.fixture(scope="session")
def reference_bin(fmu_path) -> Path:
    return BIN / "plant-reference"
