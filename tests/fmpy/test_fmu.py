"""quadrotor.fmu as third-party FMI tools see it: fmpy and fmu-manipulation-toolbox."""

import ctypes
import subprocess
import xml.etree.ElementTree as ET
import zipfile

import fmpy
import fmpy.validation
import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from helpers import RECORD, Fmu, input_table

# A gentle manoeuvre: unequal rotors (roll, pitch and yaw torques) plus the paper's wind at t = 0.
COMMAND = (100.02, 100.01, 99.98, 100.0)
WIND = (0.1, 0.15, 0.12)


@pytest.fixture(scope="module")
def fmu(fmu_path):
    return Fmu(fmu_path)


def test_fmpy_validate_finds_no_problem(fmu_path):
    assert fmpy.validation.validate_fmu(str(fmu_path)) == []
    cli = subprocess.run(["fmpy", "validate", str(fmu_path)], capture_output=True, text=True)
    assert cli.returncode == 0, cli.stdout + cli.stderr


def test_fmutool_check_passes(fmu_path):
    run = subprocess.run(["fmutool", "-input", str(fmu_path), "-check"], capture_output=True, text=True)
    out = run.stdout + run.stderr
    assert run.returncode == 0, out
    assert "compliant with FMI-3.0" in out and "No semantic error" in out, out


def test_model_description_declares_capabilities(fmu, fmu_path):
    md = fmu.md
    assert md.fmiVersion == "3.0" and md.coSimulation is not None and md.modelExchange is not None
    # fmpy does not parse every FMI 3 capability flag: read them from the XML itself.
    with zipfile.ZipFile(fmu_path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
        assert "binaries/x86_64-linux/quadrotor.so" in z.namelist()
    cs, me = root.find("CoSimulation").attrib, root.find("ModelExchange").attrib
    for flags in (cs, me):
        assert flags["canGetAndSetFMUState"] == "true" and flags["canSerializeFMUState"] == "true"
        assert flags["needsExecutionTool"] == "false"
    assert cs["canHandleVariableCommunicationStepSize"] == "true"
    # internal_step is tunable, so no fixedInternalStepSize that setting it would make false.
    assert "fixedInternalStepSize" not in cs and float(md.defaultExperiment.stepSize) == 0.001
    assert md.defaultExperiment.stopTime == "45" or float(md.defaultExperiment.stopTime) == 45.0
    assert md.numberOfContinuousStates == 16
    assert {c.name for c in md.logCategories} >= {"logEvents", "logStatusError"}


def elf_section_names(data: bytes) -> list:
    """Section names of a 64-bit little-endian ELF file (what readelf -S lists)."""
    import struct
    assert data[:4] == b"\x7fELF" and data[4] == 2 and data[5] == 1, "not a 64-bit little-endian ELF"
    shoff, = struct.unpack_from("<Q", data, 0x28)
    shentsize, shnum, shstrndx = struct.unpack_from("<HHH", data, 0x3A)
    def header(i):
        name, _type, _flags, _addr, offset, size = struct.unpack_from("<IIQQQQ", data, shoff + i * shentsize)
        return name, offset, size
    _, str_off, str_size = header(shstrndx)
    strings = data[str_off:str_off + str_size]
    return [strings[n:strings.index(b"\0", n)].decode() for n, _, _ in (header(i) for i in range(shnum))]


def test_package_carries_the_licences_and_a_stripped_library(fmu_path):
    with zipfile.ZipFile(fmu_path) as z:
        names = set(z.namelist())
        for f in ("license.txt", "LICENSE-MIT.txt", "LICENSE-APACHE.txt"):
            assert f"documentation/licenses/{f}" in names, names
        assert "MIT OR Apache-2.0" in z.read("documentation/licenses/license.txt").decode()
        assert "Apache License" in z.read("documentation/licenses/LICENSE-APACHE.txt").decode()
        binary = z.read("binaries/x86_64-linux/quadrotor.so")
    sections = elf_section_names(binary)
    assert ".text" in sections and ".dynsym" in sections, sections
    assert not [s for s in sections if s.startswith(".debug")], sections
    # Stripped of its symbol table too (the exports are in .dynsym).
    assert ".symtab" not in sections and ".strtab" not in sections, sections
    assert len(binary) < 1_000_000, f"{len(binary)} bytes"


def test_package_opens_on_the_fmus_own_page_generated_from_its_variables(any_fmu_path):
    with zipfile.ZipFile(any_fmu_path) as z:
        page = z.read("documentation/index.html").decode()
        names = set(z.namelist())
    md = fmpy.read_model_description(str(any_fmu_path))
    # The FMU's own page (plant-fmu/documentation/index.md), not the repository's MODEL.md.
    assert "documentation/MODEL.md" not in names
    assert page.startswith("<!DOCTYPE html>") and "<h1>quadrotor.fmu</h1>" in page
    for heading in ("Equations", "Using it", "Variables", "Reference result"):
        assert f"<h2>{heading}</h2>" in page, heading
    assert "fmusim --interface-type cs" in page and "simulate_fmu(" in page and "CosimExecution" in page
    for foreign in ("plant-fmu/", "docs/", "quadhil run", "controller", "zenoh", "w1..w4"):
        assert foreign not in page, foreign
    # Every variable of the XML is in the generated table, with its value reference and range;
    # the states table names the FMU's own state variables.
    for var in md.modelVariables:
        assert f"<code>{var.name}</code>" in page, var.name
    assert "<td><code>motor_speed_1</code></td><td><code>motor_acceleration_1</code></td>" in page
    theta = next(v for v in md.modelVariables if v.name == "initial_attitude_theta")
    assert f"<td>{theta.max}</td>" in page
    version = "FMI 2.0" if md.fmiVersion.startswith("2") else "FMI 3.0"
    assert f"{version}, version {md.version}, generated {md.generationDateAndTime}" in page


def test_both_xmls_name_author_copyright_licence_and_generation_date(any_fmu_path):
    import datetime
    md = fmpy.read_model_description(str(any_fmu_path))
    assert md.author == "the quadhil developers"
    assert "Copyright" in md.copyright and "quadhil" in md.copyright
    assert md.license.startswith("MIT OR Apache-2.0")
    stamp = datetime.datetime.strptime(md.generationDateAndTime, "%Y-%m-%dT%H:%M:%SZ")
    assert abs((datetime.datetime.utcnow() - stamp).days) < 30, md.generationDateAndTime


def test_display_units_people_use(any_fmu_path):
    md = fmpy.read_model_description(str(any_fmu_path))
    units = {u.name: u for u in md.unitDefinitions}
    deg, = units["rad"].displayUnits
    assert deg.name == "deg" and abs(deg.factor - 180 / np.pi) < 1e-12
    per_second = {d.name: d.factor for d in units["rad/s"].displayUnits}
    assert abs(per_second["deg/s"] - 180 / np.pi) < 1e-12 and abs(per_second["rpm"] - 30 / np.pi) < 1e-12
    types = {t.name: t for t in md.typeDefinitions}
    assert types["Angle"].displayUnit == "deg" and types["AngularVelocity"].displayUnit == "deg/s"
    assert types["AngularVelocity_rpm"].displayUnit == "rpm" and types["AngularVelocity_rpm"].unit == "rad/s"
    # A variable's display unit is its declared type's: body and attitude rates in deg/s, every
    # rotor speed (commands, outputs, motor states, parameters) in rpm.
    shown = {v.name: v.declaredType.displayUnit for v in md.modelVariables if v.declaredType is not None}
    assert all(shown[f"body_rates_{a}"] == "deg/s" for a in "pqr")
    assert all(shown[f"attitude_rate_{a}"] == "deg/s" for a in ("phi", "theta", "psi"))
    speeds = [n for n in shown if "rotor_speed" in n or n.startswith("motor_speed")]
    assert len(speeds) == 18 and all(shown[n] == "rpm" for n in speeds)


def test_every_declared_range_is_accepted_and_just_beyond_it_refused(any_fmu_path):
    """Each ranged variable at its declared min and max initializes; the next double beyond
    either end is refused at the set (issue 25: a pitch of pi/2 was declared and refused)."""
    from fmpy.fmi1 import FMICallException
    from helpers import Fmu
    fmu = Fmu(any_fmu_path)
    ranged = [v for v in fmu.md.modelVariables if v.min is not None and v.max is not None and v.causality in ("parameter", "input")]
    # Every declared range is a parameter's (inputs are clipped, not ranged), all 23 of them.
    assert len(ranged) == len([v for v in fmu.md.modelVariables if v.min is not None or v.max is not None]) == 23
    for var in ranged:
        lo, hi = float(var.min), float(var.max)
        for value in (lo, hi):
            inst = fmu.cs(f"range-{var.name}")
            fmu.set_reals(inst, [var.valueReference], [value])
            if fmu.v2:
                inst.setupExperiment(startTime=0.0)
            inst.enterInitializationMode()
            inst.exitInitializationMode()
            assert fmu.get_reals(inst, [var.valueReference]) == [value], var.name
            inst.freeInstance()
        for value in (np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)):
            inst = fmu.cs("beyond")
            with pytest.raises(FMICallException):
                fmu.set_reals(inst, [var.valueReference], [float(value)])
            # Refused by the range check, or first by the model's own (a negative drag); the
            # message names the variable set (FMI 3.0's starts with the instance name).
            status, _, message = inst.log.messages[-1]
            assert status == 3 and var.name in message.removeprefix("beyond: "), (var.name, value, message)
            # Nothing changed: it initializes with its start value.
            if fmu.v2:
                inst.setupExperiment(startTime=0.0)
            inst.enterInitializationMode()
            inst.exitInitializationMode()
            assert fmu.get_reals(inst, [var.valueReference]) == [float(var.start)], var.name
            inst.freeInstance()


def simulate(fmu_path, fmi_type, **kw):
    r = fmpy.simulate_fmu(str(fmu_path), fmi_type=fmi_type, stop_time=2.0, input=input_table(COMMAND, WIND, 2.0), output=RECORD[:9],
                          output_interval=0.01, **kw)
    # The three quantities as (samples, 3) arrays.
    return {q: np.stack([r[n] for n in RECORD[:9] if n.startswith(q)], axis=1) for q in ("position", "velocity", "attitude")}


def reference(reference_bin, seconds, step):
    out = subprocess.run([str(reference_bin), str(seconds), str(step), *map(str, COMMAND), *map(str, WIND)],
                         capture_output=True, text=True, check=True).stdout
    return np.array([[float(x) for x in line.split()] for line in out.splitlines()])


def test_cs_me_and_rust_dynamics_agree(fmu_path, reference_bin):
    cs = simulate(fmu_path, "CoSimulation")
    me = simulate(fmu_path, "ModelExchange", solver="CVode", relative_tolerance=1e-10)
    rust = reference(reference_bin, 2.0, 0.01)
    # The CS FMU runs the very same RK4 code: equal to rounding of fmpy's time arithmetic.
    assert np.allclose(cs["position"][1:], rust[:, 1:4], rtol=0, atol=1e-12)
    assert np.allclose(cs["attitude"][1:], rust[:, 7:10], rtol=0, atol=1e-12)
    # The manoeuvre moves the vehicle, so agreement is not trivial.
    assert np.abs(cs["position"][-1]).max() > 0.3 and np.abs(cs["attitude"][-1]).max() > 0.1
    # CVode on the ME interface against RK4 at 1 ms.
    assert np.allclose(me["position"][-1], cs["position"][-1], rtol=0, atol=1e-6)
    assert np.allclose(me["attitude"][-1], cs["attitude"][-1], rtol=0, atol=1e-6)
    assert np.allclose(me["velocity"], cs["velocity"], rtol=0, atol=1e-6)


def test_hover_run_holds_position(fmu_path):
    # The inputs' start values are the hover speed: no input needed.
    r = fmpy.simulate_fmu(str(fmu_path), fmi_type="CoSimulation", stop_time=10.0, output_interval=0.1,
                          output=RECORD[:9] + ["saturated", "near_singularity"])
    assert max(np.abs(r[n]).max() for n in RECORD[:3]) < 1e-9
    assert max(np.abs(r[n]).max() for n in RECORD[6:9]) < 1e-12
    assert not r["saturated"].any() and not r["near_singularity"].any()


def test_saturation_flag_and_clipped_rotor_speed(fmu):
    inst = fmu.cs()
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    fmu.set_inputs(inst, (250.0, -5.0, 100.0, 100.0))
    assert list(inst.getBoolean([fmu.vr("saturated")])) == [True]
    assert fmu.get(inst, "rotor_speed") == [200.0, 0.0, 100.0, 100.0]
    fmu.set_inputs(inst, (100.0, 100.0, 100.0, 200.0))  # on the limit, as a saturating mixer sends
    assert list(inst.getBoolean([fmu.vr("saturated")])) == [True]
    fmu.set_inputs(inst, (100.0, 100.0, 100.0, 100.0))
    assert list(inst.getBoolean([fmu.vr("saturated")])) == [False]
    inst.terminate()
    inst.freeInstance()


def run_cs(fmu, inst, seconds, step=0.01, start=0.0):
    t = start
    for _ in range(int(round(seconds / step))):
        inst.doStep(t, step)
        t += step
    return t


def outputs(fmu, inst):
    return fmu.record(inst)[:12]


def test_fmu_state_save_restore_and_serialize_round_trip(fmu):
    inst = fmu.cs()
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    fmu.set_inputs(inst, COMMAND, WIND)
    t = run_cs(fmu, inst, 0.5)
    saved = inst.getFMUState()
    blob = inst.serializeFMUState(saved)
    t_end = run_cs(fmu, inst, 0.5, start=t)
    first = outputs(fmu, inst)
    assert fmu.get(inst, "time") == [pytest.approx(t_end)]

    inst.setFMUState(saved)
    assert fmu.get(inst, "time") == [pytest.approx(t)]
    run_cs(fmu, inst, 0.5, start=t)
    assert outputs(fmu, inst) == first  # bit-identical replay

    restored = inst.deserializeFMUState(blob)
    inst.setFMUState(restored)
    run_cs(fmu, inst, 0.5, start=t)
    assert outputs(fmu, inst) == first

    with pytest.raises(FMICallException):
        inst.deserializeFMUState(blob[:-3])
    assert "bytes" in inst.log.text()
    inst.freeFMUState(saved)
    inst.freeFMUState(restored)
    inst.terminate()
    inst.freeInstance()


def test_reset_starts_over(fmu):
    inst = fmu.cs()
    runs = []
    for _ in range(2):
        fmu.set(inst, "mass", [1.2])
        inst.enterInitializationMode()
        inst.exitInitializationMode()
        fmu.set_inputs(inst, COMMAND, WIND)
        run_cs(fmu, inst, 0.3)
        runs.append(outputs(fmu, inst))
        inst.reset()
        # After reset every value is back to its start value.
        inst.enterInitializationMode()
        assert fmu.get(inst, "mass") == [1.0] and fmu.get(inst, "position") == [0.0, 0.0, 0.0]
        inst.reset()
    assert runs[0] == runs[1]
    inst.freeInstance()


def test_two_instances_are_independent(fmu):
    def solo(mass, command):
        inst = fmu.cs("solo")
        fmu.set(inst, "mass", [mass])
        inst.enterInitializationMode()
        inst.exitInitializationMode()
        fmu.set_inputs(inst, command, WIND)
        run_cs(fmu, inst, 0.4)
        out = outputs(fmu, inst)
        inst.freeInstance()
        return out

    a_alone, b_alone = solo(1.0, COMMAND), solo(1.3, (110.0, 112.0, 111.0, 110.5))
    a, b = fmu.cs("a"), fmu.cs("b")
    fmu.set(b, "mass", [1.3])
    for inst in (a, b):
        inst.enterInitializationMode()
        inst.exitInitializationMode()
    fmu.set_inputs(a, COMMAND, WIND)
    fmu.set_inputs(b, (110.0, 112.0, 111.0, 110.5), WIND)
    t = 0.0
    for _ in range(40):  # interleaved steps
        a.doStep(t, 0.01)
        b.doStep(t, 0.01)
        t += 0.01
    assert outputs(fmu, a) == a_alone and outputs(fmu, b) == b_alone
    assert a_alone != b_alone
    a.freeInstance()
    b.freeInstance()


def test_model_exchange_low_level_protocol(fmu):
    inst = fmu.me()
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    inst.updateDiscreteStates()
    inst.enterContinuousTimeMode()
    x = (ctypes.c_double * 16)()
    inst.getContinuousStates(x, 16)
    assert list(x)[:12] == [0.0] * 12 and list(x)[12:] == [100.0] * 4
    fmu.set_inputs(inst, (100.0, 100.0, 100.0, 100.0), (0.0, 0.0, 1.0))
    dx = (ctypes.c_double * 16)()
    inst.getContinuousStateDerivatives(dx, 16)
    assert dx[5] == pytest.approx(1.0)  # z'' = wind_z / m at hover
    with pytest.raises(FMICallException):
        inst.getContinuousStates(x, 15)
    assert "nContinuousStates = 15" in inst.log.text()
    inst.terminate()
    inst.freeInstance()


def test_variable_communication_steps(fmu):
    """Steps that are not multiples of the 1 ms internal step end where regular steps do."""
    def final_state(steps):
        inst = fmu.cs()
        inst.enterInitializationMode()
        inst.exitInitializationMode()
        fmu.set_inputs(inst, COMMAND, WIND)
        t = 0.0
        for h in steps:
            inst.doStep(t, h)
            t += h
        out = outputs(fmu, inst)
        inst.freeInstance()
        return np.array(out), t

    regular, t1 = final_state([0.01] * 50)
    irregular, t2 = final_state([0.0025, 0.0004, 0.0071, 0.0383, 0.0017] * 10)
    assert t1 == pytest.approx(0.5) and t2 == pytest.approx(0.5)
    assert np.abs(regular).max() > 0.01
    # Same physics, a different RK4 step sequence: agreement to integration accuracy.
    assert np.allclose(regular, irregular, rtol=0, atol=1e-9)
