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
def reference_bin(fmu_path) -> Path:
    return BIN / "plant-reference"
