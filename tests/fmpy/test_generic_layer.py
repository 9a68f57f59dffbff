"""The FMI layer is generic for real: a second model, a 1-D point mass (fmi-export/mass-fmu),
exported through the same fmi-export crate as the quadrotor, as fmpy and fmutool see it."""

import subprocess
import zipfile
import xml.etree.ElementTree as ET

import fmpy
import fmpy.validation
import numpy as np
import pytest

from conftest import BIN, ROOT
from helpers import Fmu

FORCE = 3.0
MASS = 2.0


@pytest.fixture(scope="module")
def mass_fmu(tmp_path_factory):
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "mass-fmu"], cwd=ROOT, check=True)
    path = tmp_path_factory.mktemp("mass") / "mass.fmu"
    subprocess.run([str(BIN / "package-mass-fmu"), str(path)], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return path


def test_validates_and_passes_fmutool(mass_fmu):
    assert fmpy.validation.validate_fmu(str(mass_fmu)) == []
    run = subprocess.run(["fmutool", "-input", str(mass_fmu), "-check"], capture_output=True, text=True)
    assert run.returncode == 0 and "compliant with FMI-3.0" in run.stdout + run.stderr, run.stdout + run.stderr


def test_capabilities_come_from_the_model(mass_fmu):
    with zipfile.ZipFile(mass_fmu) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        assert "binaries/x86_64-linux/mass.so" in z.namelist()
    cs = root.find("CoSimulation").attrib
    assert cs["modelIdentifier"] == "mass"
    assert cs["canGetAndSetFMUState"] == "true" and cs["canSerializeFMUState"] == "false"
    assert root.attrib["modelName"] == "mass"


@pytest.mark.parametrize("fmi_type", ["CoSimulation", "ModelExchange"])
def test_a_held_force_accelerates_the_mass(mass_fmu, fmi_type):
    signals = np.array([(0.0, FORCE), (2.0, FORCE)], dtype=[("time", "f8"), ("force", "f8")])
    r = fmpy.simulate_fmu(str(mass_fmu), fmi_type=fmi_type, stop_time=2.0, input=signals, output=["position", "velocity"],
                          start_values={"mass": MASS}, output_interval=0.1, relative_tolerance=1e-10)
    t = r["time"]
    assert np.allclose(r["position"], FORCE / (2 * MASS) * t ** 2, atol=1e-6)
    assert np.allclose(r["velocity"], FORCE / MASS * t, atol=1e-6)


def test_undeclared_serialization_is_refused_with_the_reason(mass_fmu):
    slave = Fmu(mass_fmu).cs("m")
    log = slave.log
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    state = slave.getFMUState()  # declared: works
    slave.setFMUState(state)
    with pytest.raises(Exception):
        slave.serializeFMUState(state)
    assert "canSerializeFMUState = false" in log.text(), log.text()
    slave.freeFMUState(state)
    slave.terminate()
    slave.freeInstance()
