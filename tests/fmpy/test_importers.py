"""quadrotor.fmu for every importer (issue 14): FMI 3.0 and 2.0 from one model and one binary,
scalar outputs, declared dependencies, Model Exchange semantics, the Euler-angle singularity, the
reference result, platform folders, and OSP's libcosim running the FMI 2.0 FMU."""

import ctypes
import math
import subprocess
import zipfile

import fmpy
import fmpy.validation
import numpy as np
import pytest

from conftest import BIN, ROOT
from helpers import INPUTS, RECORD, Fmu

MARGIN_DEG = 5.0


@pytest.fixture(scope="module")
def fmu3(fmu_path):
    return Fmu(fmu_path)


@pytest.fixture(scope="module")
def fmu2(fmu2_path):
    return Fmu(fmu2_path)


@pytest.fixture(scope="module", params=["3.0", "2.0"])
def fmu(request, fmu3, fmu2):
    return fmu3 if request.param == "3.0" else fmu2


# ----- both versions pass the tools -----

def test_validate_and_fmutool(any_fmu_path):
    assert fmpy.validation.validate_fmu(str(any_fmu_path)) == []
    run = subprocess.run(["fmutool", "-input", str(any_fmu_path), "-check"], capture_output=True, text=True)
    out = run.stdout + run.stderr
    version = fmpy.read_model_description(str(any_fmu_path)).fmiVersion[0]
    assert run.returncode == 0 and f"compliant with FMI-{version}" in out and "No semantic error" in out, out


def test_the_fmi2_fmu_is_the_same_model_in_fmi2_terms(fmu2_path, fmu3):
    md = fmpy.read_model_description(str(fmu2_path))
    assert md.fmiVersion == "2.0" and md.guid == fmu3.md.guid
    assert md.coSimulation is not None and md.modelExchange is not None
    assert md.numberOfContinuousStates == 16 and md.numberOfEventIndicators == 9
    with zipfile.ZipFile(fmu2_path) as z:
        assert "binaries/linux64/quadrotor.so" in z.namelist()
    # Same names and value references as FMI 3.0 (FMI 2.0 leaves the optional time variable out).
    same = {v.name: v.valueReference for v in fmu3.md.modelVariables if v.name != "time"}
    assert {v.name: v.valueReference for v in md.modelVariables} == same
    types = {t.name: t for t in md.typeDefinitions}
    assert types["Angle"].displayUnit == "deg" and types["AngularVelocity"].displayUnit == "deg/s"


def test_every_variable_is_a_scalar(fmu3):
    # Simple importers (fmi-sim, ecos) read one value per variable: no arrays anywhere.
    assert all(not v.dimensions for v in fmu3.md.modelVariables)
    outputs = [v.name for v in fmu3.md.modelVariables if v.causality == "output"]
    assert outputs == RECORD + ["saturated", "near_singularity"]


@pytest.mark.parametrize("fmi_type", ["CoSimulation", "ModelExchange"])
def test_fmi2_and_fmi3_give_the_same_results(fmu_path, fmu2_path, fmi_type):
    signals = np.array([(0.0, 100.02, 100.01, 99.98, 100.0, 0.1, 0.15, 0.12), (2.0, 100.02, 100.01, 99.98, 100.0, 0.1, 0.15, 0.12)],
                       dtype=[("time", "f8")] + [(n, "f8") for n in INPUTS])
    runs = [fmpy.simulate_fmu(str(p), fmi_type=fmi_type, stop_time=2.0, input=signals, output=RECORD, output_interval=0.01,
                              relative_tolerance=1e-10) for p in (fmu_path, fmu2_path)]
    assert abs(runs[0]["attitude_phi"][-1]) > 0.01  # the vehicle moved
    for name in RECORD:
        if fmi_type == "CoSimulation":
            assert np.array_equal(runs[0][name], runs[1][name]), name  # the same binary, the same RK4 steps
        else:
            assert np.allclose(runs[0][name], runs[1][name], rtol=0, atol=1e-9), name


# ----- declared dependencies -----

def dependencies(md, unknowns):
    return {u.variable.name: sorted(d.name for d in u.dependencies) if u.dependencies is not None else None for u in unknowns}


def test_model_structure_declares_every_dependency(fmu):
    md = fmu.md
    outputs = dependencies(md, md.outputs)
    assert set(outputs) == set(RECORD) | {"saturated", "near_singularity"}
    assert all(d is not None for d in outputs.values()), "every output declares its dependencies"
    for name in RECORD[:12]:
        assert outputs[name] == [name], name  # a state output depends on its state only
    for i in range(1, 5):
        assert outputs[f"rotor_speed_{i}"] == sorted([f"motor_speed_{i}", f"rotor_speed_command_{i}"])
    assert outputs["saturated"] == sorted(INPUTS[:4]) and outputs["near_singularity"] == ["attitude_theta"]
    # No output depends on the wind, and only the rotor speeds and the flag on any input: no false
    # algebraic loop with a controller that reads position, velocity, attitude and body rates.
    feedthrough = {name for name, deps in outputs.items() if set(deps) & set(INPUTS)}
    assert feedthrough == {f"rotor_speed_{i}" for i in range(1, 5)} | {"saturated"}
    derivatives = dependencies(md, md.derivatives)
    assert len(derivatives) == 16 and all(d is not None for d in derivatives.values())
    assert derivatives["velocity_x"] == ["velocity_x"]  # the derivative of position_x
    assert "wind_force_x" in derivatives["acceleration_x"] and "wind_force_y" not in derivatives["acceleration_x"]
    assert derivatives["attitude_rate_theta"] == sorted(["attitude_phi", "body_rates_q", "body_rates_r"])
    assert derivatives["motor_acceleration_2"] == sorted(["motor_speed_2", "rotor_speed_command_2"])


def test_fmi3_variable_dependencies_through_the_c_api(fmu3):
    inst = fmu3.cs()
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    vr = fmu3.vr("rotor_speed_3")
    n = ctypes.c_size_t()
    inst.fmi3GetNumberOfVariableDependencies(inst.component, vr, ctypes.byref(n))
    k = n.value
    assert k == 2
    elements, independents = (ctypes.c_size_t * k)(), (ctypes.c_uint32 * k)()
    their, kinds = (ctypes.c_size_t * k)(), (ctypes.c_int * k)()
    inst.fmi3GetVariableDependencies(inst.component, vr, elements, independents, their, kinds, k)
    assert sorted(independents) == sorted([fmu3.vr("rotor_speed_command_3"), fmu3.vr("motor_speed_3")])
    assert list(kinds) == [5, 5]  # fmi3Dependent
    inst.terminate()
    inst.freeInstance()


# ----- Model Exchange semantics -----

class Me:
    """The low-level Model Exchange calls of either version."""

    def __init__(self, fmu, motor_time_constant=0.0):
        self.fmu = fmu
        self.inst = fmu.me()
        if motor_time_constant:
            fmu.set(self.inst, "motor_time_constant", [motor_time_constant])
        if fmu.v2:
            self.inst.setupExperiment(startTime=0.0)
        self.inst.enterInitializationMode()
        self.inst.exitInitializationMode()
        self.event_update()
        self.inst.enterContinuousTimeMode()

    def event_update(self):
        if self.fmu.v2:
            self.inst.newDiscreteStates()
        else:
            self.inst.updateDiscreteStates()

    def set_states(self, x):
        self.inst.setContinuousStates((ctypes.c_double * 16)(*x), 16)

    def states(self):
        x = (ctypes.c_double * 16)()
        self.inst.getContinuousStates(x, 16)
        return list(x)

    def derivatives(self):
        dx = (ctypes.c_double * 16)()
        (self.inst.getDerivatives if self.fmu.v2 else self.inst.getContinuousStateDerivatives)(dx, 16)
        return list(dx)

    def indicators(self):
        z = (ctypes.c_double * 9)()
        self.inst.getEventIndicators(z, 9)
        return list(z)

    def close(self):
        self.inst.terminate()
        self.inst.freeInstance()


@pytest.mark.parametrize("motor_time_constant", [0.0, 0.05])
def test_outputs_match_the_states_at_random_states(fmu, motor_time_constant):
    rng = np.random.default_rng(14)
    me = Me(fmu, motor_time_constant)
    for _ in range(200):
        x = list(rng.uniform(-3, 3, 12)) + list(rng.uniform(0, 200, 4))
        x[7] = rng.uniform(-1.4, 1.4)  # pitch clear of the singularity
        command = list(rng.uniform(-20, 220, 4))
        wind = list(rng.uniform(-1, 1, 3))
        me.set_states(x)
        fmu.set_inputs(me.inst, command, wind)
        assert me.states() == x
        out = fmu.record(me.inst)
        assert out[:12] == x[:12], "position, velocity, attitude and body rates are the states"
        acting = x[12:] if motor_time_constant else [min(max(c, 0.0), 200.0) for c in command]
        assert out[12:] == acting, "rotor speeds: the motor states with a lag, else the clipped command"
        dx = me.derivatives()
        assert dx[:3] == x[3:6]
        assert fmu.get(me.inst, "motor_speed") == x[12:]
        z = me.indicators()
        assert z[:8] == [v for c in command for v in (c, 200.0 - c)] and z[8] == pytest.approx(math.cos(x[7]) - math.sin(math.radians(MARGIN_DEG)))
    me.close()


def test_saturated_changes_only_at_events(fmu):
    me = Me(fmu)
    assert not fmu.flag(me.inst, "saturated")
    fmu.set_inputs(me.inst, (250.0, 100.0, 100.0, 100.0))
    # In continuous time the flag holds; the indicator that crossed zero tells the integrator.
    assert not fmu.flag(me.inst, "saturated")
    assert me.indicators()[1] == -50.0
    me.inst.enterEventMode()
    me.event_update()
    assert fmu.flag(me.inst, "saturated")
    me.inst.enterContinuousTimeMode()
    fmu.set_inputs(me.inst, (100.0, 100.0, 100.0, 100.0))
    assert fmu.flag(me.inst, "saturated")
    me.inst.enterEventMode()
    me.event_update()
    assert not fmu.flag(me.inst, "saturated")
    me.close()


def test_saturated_is_located_by_an_me_solver(fmu_path):
    # A command beyond the limit from 0.5 s to 0.7 s: CVode finds both events.
    rows = [(0.0, 100.0), (0.5, 100.0), (0.5, 230.0), (0.7, 230.0), (0.7, 100.0), (1.0, 100.0)]
    signals = np.array([(t, c, 100.0, 100.0, 100.0, 0.0, 0.0, 0.0) for t, c in rows], dtype=[("time", "f8")] + [(n, "f8") for n in INPUTS])
    r = fmpy.simulate_fmu(str(fmu_path), fmi_type="ModelExchange", stop_time=1.0, input=signals, output=["saturated"], output_interval=0.05)
    on = r["time"][r["saturated"].astype(bool)]
    assert on.min() == pytest.approx(0.5, abs=1e-6) and on.max() <= 0.7 + 1e-6, list(zip(r["time"], r["saturated"]))


# ----- the singularity -----

def pitch_up(fmu):
    """Co-Simulation with a pitch torque until past 90 degrees; returns the instance."""
    inst = fmu.cs(logging_on=False)
    if fmu.v2:
        inst.setupExperiment(startTime=0.0)
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    # Rotor 1 slower than rotor 3: eq 6 pitches the nose up (theta grows).
    fmu.set_inputs(inst, (99.0, 100.0, 101.0, 100.0))
    return inst


def test_the_singularity_is_logged_once_and_flagged(fmu):
    inst = pitch_up(fmu)
    t, flagged_at = 0.0, None
    for _ in range(300):
        inst.doStep(t, 0.01)
        t += 0.01
        theta = fmu.get(inst, "attitude_theta")[0]
        if fmu.flag(inst, "near_singularity") and flagged_at is None:
            flagged_at = theta
    assert flagged_at is not None, "pitch never reached the margin"
    assert math.cos(flagged_at) <= math.sin(math.radians(MARGIN_DEG)) < math.cos(flagged_at - 0.05)
    warnings = [(s, c, m) for s, c, m in inst.log.messages if s == 1]
    assert len(warnings) == 1, inst.log.messages
    status, category, message = warnings[0]
    assert category == "logStatusWarning" and "within 5 deg of +-90 deg" in message and "eq 7" in message, message
    inst.freeInstance()


def test_an_me_solver_locates_the_margin_before_the_singularity(fmu_path):
    # The same pitch-up crosses 85 deg at about 0.716 s and 90 deg at about 0.738 s, where CVode
    # fails: the event at the margin comes first, and the flag with it.
    rows = [(0.0, 99.0, 100.0, 101.0, 100.0), (3.0, 99.0, 100.0, 101.0, 100.0)]
    signals = np.array([r + (0.0, 0.0, 0.0) for r in rows], dtype=[("time", "f8")] + [(n, "f8") for n in INPUTS])
    r = fmpy.simulate_fmu(str(fmu_path), fmi_type="ModelExchange", stop_time=0.73, input=signals, output=["attitude_theta", "near_singularity"],
                          output_interval=0.001, relative_tolerance=1e-10)
    flagged = r["near_singularity"].astype(bool)
    assert flagged.any() and not flagged[0], "the margin is reached in 0.73 s"
    first = np.argmax(flagged)
    assert 90 - MARGIN_DEG - 1e-6 <= math.degrees(r["attitude_theta"][first]) < 90 - MARGIN_DEG + 0.5
    assert flagged[first:].all()


# ----- the reference result -----

def read_csv(text):
    lines = text.strip().splitlines()
    header = lines[0].split(",")
    return header, np.array([[float(x) for x in line.split(",")] for line in lines[1:]])


def test_the_fmu_reproduces_its_reference_result(any_fmu_path):
    fmu = Fmu(any_fmu_path)
    with zipfile.ZipFile(any_fmu_path) as z:
        in_header, inputs = read_csv(z.read("documentation/quadrotor_in.csv").decode())
        ref_header, ref = read_csv(z.read("documentation/quadrotor_ref.csv").decode())
    with open(ROOT / "plant-fmu" / "reference" / "quadrotor_ref.csv") as f:
        assert ref_header == f.readline().strip().split(",")
    assert in_header == ["time"] + INPUTS and ref_header == ["time"] + RECORD + ["saturated", "near_singularity"]

    def inputs_at(t):  # the last row at or before t: after a step when two rows share a time
        return inputs[inputs[:, 0] <= t + 1e-9][-1, 1:]

    inst = fmu.cs()
    if fmu.v2:
        inst.setupExperiment(startTime=0.0, stopTime=45.0)
    fmu.set_inputs(inst, inputs_at(0.0)[:4], inputs_at(0.0)[4:])
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    got = []
    for k, t in enumerate(ref[:, 0]):
        # Recorded as fmpy and fmusim record: when the step to t has ended, before t's inputs.
        got.append([t] + fmu.record(inst) + [float(fmu.flag(inst, "saturated")), float(fmu.flag(inst, "near_singularity"))])
        if k + 1 < len(ref):
            fmu.set_inputs(inst, inputs_at(t)[:4], inputs_at(t)[4:])
            inst.doStep(t, round(ref[k + 1, 0] - t, 12))
    inst.freeInstance()
    got = np.array(got)
    assert np.abs(ref[:, 1:4]).max() > 50, "the reference flight goes somewhere"
    assert np.allclose(got, ref, rtol=1e-13, atol=1e-12), np.abs(got - ref).max()


def test_fmpy_simulate_reproduces_the_reference_result(any_fmu_path, tmp_path):
    """fmpy's own co-simulation loop, fed quadrotor_in.csv, gives quadrotor_ref.csv within the
    tolerance docs/MODEL.md states (rtol 1e-13, atol 1e-12; measured 1.7e-15 and 2.8e-14 m),
    feedthrough outputs at the input steps included (issue 25: they once differed by 100 rad/s)."""
    from fmpy.util import read_csv as fmpy_csv
    with zipfile.ZipFile(any_fmu_path) as z:
        for name in ("quadrotor_in.csv", "quadrotor_ref.csv"):
            (tmp_path / name).write_bytes(z.read(f"documentation/{name}"))
    inputs, ref = fmpy_csv(str(tmp_path / "quadrotor_in.csv")), fmpy_csv(str(tmp_path / "quadrotor_ref.csv"))
    names = list(ref.dtype.names[1:])
    result = fmpy.simulate_fmu(str(any_fmu_path), stop_time=45.0, output_interval=0.1, input=inputs, output=names)
    assert len(result) == len(ref) == 451
    assert np.allclose(result["time"], ref["time"], rtol=0, atol=1e-12)
    for name in names:
        got, want = result[name].astype(float), ref[name].astype(float)
        assert np.allclose(got, want, rtol=1e-13, atol=1e-12), (name, np.abs(got - want).max())
    # The instants where the feedthrough outputs step are in the file, as fmpy sees them.
    assert ref["saturated"].astype(float).sum() == 1 and ref["saturated"][51]


# ----- platforms -----

def package(*args):
    return subprocess.run([str(BIN / "package-fmu"), *map(str, args)], cwd=ROOT, capture_output=True, text=True)


def test_binaries_from_other_machines_merge_into_one_fmu(tmp_path, fmu_path):
    # A Mach-O arm64 header stands in for a library built on a Mac.
    def mach_o(name, cpu):
        path = tmp_path / name
        path.write_bytes((0xfeedfacf).to_bytes(4, "little") + cpu.to_bytes(4, "little") + bytes(64))
        return path

    dylib, intel = mach_o("arm64.dylib", 0x0100000c), mach_o("x86_64.dylib", 0x01000007)
    merged = tmp_path / "merged.fmu"
    run = package("--add-binary", dylib, "--platform", "aarch64-apple-darwin", merged)
    assert run.returncode == 0, run.stderr
    with zipfile.ZipFile(merged) as z:
        names = set(z.namelist())
    assert {"binaries/x86_64-linux/quadrotor.so", "binaries/aarch64-darwin/quadrotor.dylib"} <= names
    assert fmpy.validation.validate_fmu(str(merged)) == []
    # FMI 2.0 has one darwin64 folder for both Mac architectures: two would collide.
    run = package("--fmi-version", "2", "--add-binary", dylib, "--platform", "aarch64-darwin", "--add-binary", intel, "--platform",
                  "x86_64-darwin", tmp_path / "two.fmu")
    assert run.returncode != 0 and "darwin64" in run.stderr, run.stderr
    # A library for another platform than named is refused, and nothing is written.
    linux = ROOT / "target" / "release" / "libquadrotor.so"
    run = package("--add-binary", linux, "--platform", "aarch64-linux", tmp_path / "wrong.fmu")
    assert run.returncode != 0 and "ELF x86_64" in run.stderr and not (tmp_path / "wrong.fmu").exists(), run.stderr
    run = package("--add-binary", dylib, tmp_path / "unpaired.fmu")
    assert run.returncode != 0 and "one platform per binary" in run.stderr, run.stderr


# ----- FMI 2.0 specifics -----

def test_fmi2_misuse_is_refused_with_the_reason(fmu2):
    inst = fmu2.cs()
    with pytest.raises(Exception):
        inst.getReal([fmu2.vr("position_x")])
    assert "fmi2GetReal" in inst.log.text() and "Instantiated" in inst.log.text()
    inst.setupExperiment(startTime=0.0)
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    with pytest.raises(Exception):
        inst.getReal([fmu2.vr("saturated")])
    assert "saturated" in inst.log.text() and "Boolean" in inst.log.text()
    with pytest.raises(Exception):
        inst.setDebugLogging(True, ["100%"])
    # FMI 2.0's message is a printf format: the layer doubles every literal %.
    assert '"100%%"' in inst.log.text(), inst.log.text()
    with pytest.raises(Exception):
        inst.fmi2CancelStep(inst.component)
    assert "no step to cancel" in inst.log.text()
    inst.doStep(0.0, 0.01)
    inst.terminate()
    inst.freeInstance()


def test_fmi2_wrong_guid_is_refused(fmu2):
    from fmpy.fmi2 import FMU2Slave
    from helpers import Log, _instantiate2
    bad = FMU2Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=fmu2.dir, modelIdentifier="quadrotor", instanceName="bad")
    bad.log = Log()
    with pytest.raises(Exception, match="Failed to instantiate"):
        _instantiate2(bad, False)
    assert "fmuGUID" in bad.log.text(), bad.log.text()


def test_fmi2_state_save_restore_replays_bit_identically(fmu2):
    inst = fmu2.cs()
    inst.setupExperiment(startTime=0.0)
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    fmu2.set_inputs(inst, (100.02, 100.01, 99.98, 100.0), (0.1, 0.0, 0.0))
    for k in range(20):
        inst.doStep(k * 0.01, 0.01)
    state = inst.getFMUstate()
    blob = inst.serializeFMUstate(state)
    for k in range(20, 40):
        inst.doStep(k * 0.01, 0.01)
    first = fmu2.record(inst)
    restored = inst.deSerializeFMUstate(blob)
    inst.setFMUstate(restored)
    for k in range(20, 40):
        inst.doStep(k * 0.01, 0.01)
    assert fmu2.record(inst) == first
    inst.freeFMUstate(state)
    inst.freeFMUstate(restored)
    inst.freeInstance()


# ----- OSP libcosim, an importer with no FMI 3.0 -----

def libcosim():
    # scripts/test installs it; without it this test fails (it never passes unrun).
    from libcosimpy.CosimExecution import CosimExecution  # noqa: F401
    import libcosimpy
    return libcosimpy


def test_libcosim_cosimulates_the_fmi2_fmu_with_another(fmu2_path, tmp_path, fmu_path):
    libcosim()
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    log_output_level(CosimLogLevel.ERROR)
    subprocess.run(["cargo", "build", "--release", "-q", "-p", "mass-fmu"], cwd=ROOT, check=True)
    mass_path = tmp_path / "mass-fmi2.fmu"
    subprocess.run([str(BIN / "package-mass-fmu"), str(mass_path), "2"], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)

    step_ns = 10_000_000  # libcosim counts time in nanoseconds
    execution = CosimExecution.from_step_size(step_size=step_ns)
    quad = execution.add_local_slave(CosimLocalSlave(fmu_path=str(fmu2_path), instance_name="quadrotor"))
    mass = execution.add_local_slave(CosimLocalSlave(fmu_path=str(mass_path), instance_name="mass"))
    qv = {v.name.decode(): v.reference for v in execution.slave_variables(quad)}
    mv = {v.name.decode(): v.reference for v in execution.slave_variables(mass)}
    execution.real_initial_value(quad, qv["wind_force_x"], 0.2)
    # The quadrotor's drift pushes the mass: position_x [m] is read as a force [N].
    execution.connect_real_variables(quad, qv["position_x"], mass, mv["force"])
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    assert execution.simulate_until(2 * 10**9)
    x, vx = observer.last_real_values(quad, [qv["position_x"], qv["velocity_x"]])
    m_pos, m_vel = observer.last_real_values(mass, [mv["position"], mv["velocity"]])
    assert observer.last_boolean_values(quad, [qv["saturated"]]) == [False]
    # The same flight as fmpy flies the FMI 3.0 FMU with the same inputs.
    r = fmpy.simulate_fmu(str(fmu_path), fmi_type="CoSimulation", stop_time=2.0, output_interval=0.01,
                          start_values={"wind_force_x": 0.2}, output=["position_x", "velocity_x"])
    assert x == pytest.approx(r["position_x"][-1], abs=1e-12) and vx == pytest.approx(r["velocity_x"][-1], abs=1e-12)
    # The mass integrated the connected signal: m v' = x(t), sampled at the communication points.
    expected_v = sum(r["position_x"][:-1]) * 0.01 / 2.0  # mass.fmu: m = 2 kg
    assert x > 0.3 and m_vel == pytest.approx(expected_v, rel=1e-6) and m_pos > 0
