"""Every misuse returns fmi3Error with a message naming the problem; none crashes the host."""

import ctypes

import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave

from helpers import Fmu


@pytest.fixture(scope="module")
def fmu(fmu_path):
    return Fmu(fmu_path)


@pytest.fixture
def inst(fmu):
    i = fmu.cs()
    yield i
    i.freeInstance()


def running(inst):
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    return inst


def fails(inst, call, *expected):
    """The call returns fmi3Error and the log says all of `expected`."""
    before = len(inst.log.messages)
    with pytest.raises(FMICallException) as e:
        call()
    assert e.value.status == 3
    new = "\n".join(m for _, _, m in inst.log.messages[before:])
    for text in expected:
        assert text in new, f"{text!r} not in log: {new!r}"
    assert all(status == 3 for status, _, _ in inst.log.messages[before:])


def test_do_step_before_initialization(inst):
    fails(inst, lambda: inst.doStep(0.0, 0.01), "fmi3DoStep", "not allowed in Instantiated mode")


def test_get_before_initialization(fmu, inst):
    fails(inst, lambda: inst.getFloat64(fmu.vrs("position"), 3), "fmi3GetFloat64", "Instantiated")


def test_unknown_value_reference(fmu, inst):
    running(inst)
    fails(inst, lambda: inst.getFloat64([999], 1), "unknown value reference 999")
    fails(inst, lambda: inst.setFloat64([999], [1.0]), "unknown value reference 999")
    fails(inst, lambda: inst.getInt32([fmu.vr("mass")], 1), "mass", "not Int32")


def test_wrong_value_count(fmu, inst):
    running(inst)
    fails(inst, lambda: inst.getFloat64(fmu.vrs("position"), 2), "need 3 values, nValues = 2")
    fails(inst, lambda: inst.setFloat64([fmu.vr("wind_force_x"), fmu.vr("wind_force_y")], [0.0]), "need 2 values")


def test_wrong_type(fmu, inst):
    running(inst)
    fails(inst, lambda: inst.getFloat64([fmu.vr("saturated")], 1), "saturated", "Boolean")


def test_fixed_parameter_after_initialization(fmu, inst):
    fmu.set(inst, "mass", [1.5])  # fine before initialization
    running(inst)
    fails(inst, lambda: fmu.set(inst, "mass", [2.0]), "mass is a fixed parameter")
    assert fmu.get(inst, "mass") == [1.5]


def test_outputs_cannot_be_set(fmu, inst):
    fails(inst, lambda: fmu.set(inst, "position", [1.0, 2.0, 3.0]), "position_x has causality Output")


def test_non_finite_input_is_rejected_and_nothing_changes(fmu, inst):
    running(inst)
    vrs = [fmu.vr("wind_force_x"), fmu.vr("wind_force_y")]
    inst.setFloat64(vrs, [0.5, 0.25])
    fails(inst, lambda: inst.setFloat64(vrs, [0.1, float("nan")]), "wind_force_y", "not finite")
    fails(inst, lambda: inst.setFloat64(vrs, [float("inf"), 0.1]), "not finite")
    assert list(inst.getFloat64(vrs, 2)) == [0.5, 0.25]
    inst.doStep(0.0, 0.01)


def test_out_of_range_parameters(fmu, inst):
    fails(inst, lambda: fmu.set(inst, "mass", [-1.0]), "mass must be finite and > 0")
    fails(inst, lambda: fmu.set(inst, "internal_step", [0.0]), "internal_step")
    fails(inst, lambda: fmu.set(inst, "initial_attitude", [0.0, 1.6, 0.0]), "theta")


def test_step_checks(inst):
    running(inst)
    fails(inst, lambda: inst.doStep(0.5, 0.01), "currentCommunicationPoint = 0.5")
    fails(inst, lambda: inst.doStep(0.0, -0.01), "communicationStepSize")
    fails(inst, lambda: inst.doStep(0.0, float("nan")), "communicationStepSize")


def test_stop_time_is_honoured(fmu, inst):
    inst.enterInitializationMode(startTime=0.0, stopTime=0.02)
    inst.exitInitializationMode()
    inst.doStep(0.0, 0.02)
    fails(inst, lambda: inst.doStep(0.02, 0.01), "passes stopTime")


def test_model_exchange_call_on_co_simulation_instance(inst):
    running(inst)
    fails(inst, lambda: inst.fmi3SetTime(inst.component, 1.0), "fmi3SetTime", "ModelExchange")
    fails(inst, lambda: inst.fmi3EnterEventMode(inst.component), "fmi3EnterEventMode")


def test_functions_not_offered_say_why(inst):
    running(inst)
    fails(inst, lambda: inst.fmi3EnterConfigurationMode(inst.component), "no structural parameters")
    fails(inst, lambda: inst.fmi3EnterStepMode(inst.component), "event mode")


def test_null_pointers(fmu, inst):
    running(inst)
    fails(inst, lambda: inst.fmi3GetFloat64(inst.component, None, 1, None, 1), "valueReferences is NULL")
    vr = (ctypes.c_uint32 * 1)(fmu.vr("mass"))
    fails(inst, lambda: inst.fmi3GetFloat64(inst.component, vr, 1, None, 1), "values is NULL")
    fails(inst, lambda: inst.fmi3SetFMUState(inst.component, None), "FMUState is NULL")
    fails(inst, lambda: inst.fmi3DoStep(inst.component, 0.0, 0.01, True, None, None, None, None), "NULL")
    # A NULL instance cannot log, but must still fail cleanly.
    with pytest.raises(FMICallException):
        inst.fmi3DoStep(None, 0.0, 0.01, True, None, None, None, None)
    # The instance is still usable after all that.
    inst.doStep(0.0, 0.01)


def test_wrong_instantiation_token(fmu):
    bad = FMU3Slave(guid="{00000000-0000-0000-0000-000000000000}", unzipDirectory=fmu.dir,
                    modelIdentifier="quadrotor", instanceName="bad")
    messages = []
    with pytest.raises(Exception, match="Failed to instantiate"):
        bad.instantiate(logMessage=lambda env, status, cat, msg: messages.append(msg.decode()))
    assert any("instantiationToken" in m for m in messages), messages


def test_event_mode_requested_but_not_offered(fmu):
    inst = FMU3Slave(guid=fmu.md.guid, unzipDirectory=fmu.dir, modelIdentifier="quadrotor", instanceName="ev")
    messages = []
    with pytest.raises(Exception, match="Failed to instantiate"):
        inst.instantiate(eventModeUsed=True, logMessage=lambda env, status, cat, msg: messages.append(msg.decode()))
    assert any("eventModeUsed" in m for m in messages), messages


def test_terminated_instance_refuses_steps(inst):
    running(inst)
    inst.terminate()
    fails(inst, lambda: inst.doStep(0.0, 0.01), "Terminated")
    fails(inst, lambda: inst.terminate(), "Terminated")


def test_debug_logging_reports_mode_changes(fmu):
    inst = fmu.cs(logging_on=True)
    running(inst)
    assert any(cat == "logEvents" and "Initialization -> Step" in m for _, cat, m in inst.log.messages)
    with pytest.raises(FMICallException):
        inst.setDebugLogging(True, ["noSuchCategory"])
    assert "unknown log category" in inst.log.text()
    inst.freeInstance()


# ----- issue 10: the FMU bounds its work, and what it declares it checks -----

def test_a_do_step_needing_too_many_internal_steps_is_discarded_quickly(inst):
    import time
    running(inst)
    for step in (1e4, 1e12):
        start = time.monotonic()
        with pytest.raises(FMICallException) as e:
            inst.doStep(0.0, step)
        assert e.value.status == 2, "fmi3Discard: the instance is unchanged, a shorter step will do"
        assert "fmi3DoStep" in inst.log.text() and "at most 1000000" in inst.log.text()
        # A hang guard, not a speed test: refusing must not run the million steps first.
        assert time.monotonic() - start < 1.0, f"doStep(0, {step}) took {time.monotonic() - start:.1f} s to refuse"
    inst.doStep(0.0, 0.01)  # and the instance still works


def test_internal_step_outside_its_declared_range_is_refused(fmu, inst):
    fails(inst, lambda: fmu.set(inst, "internal_step", [1e-300]), "internal_step = 1e-300 is outside its range [1e-6, 0.1]")


def test_every_range_checked_parameter_declares_min_and_max(fmu_path):
    import xml.etree.ElementTree as ET
    import zipfile
    with zipfile.ZipFile(fmu_path) as z:
        root = ET.fromstring(z.read("modelDescription.xml"))
    ranged = {v.get("name"): (float(v.get("min")), float(v.get("max"))) for v in root.iter("Float64") if v.get("min") is not None}
    for name in ("mass", "arm_length", "inertia_x", "inertia_z", "thrust_coefficient", "max_rotor_speed", "gravity", "internal_step",
                 "motor_time_constant", "initial_attitude_theta", "initial_rotor_speed_4"):
        assert name in ranged, f"{name} declares no min/max"
    assert ranged["mass"] == (0.01, 1000.0) and ranged["internal_step"] == (1e-6, 0.1)


def serialized(fmu):
    inst = running(fmu.cs("ser"))
    state = inst.getFMUState()
    blob = bytearray(inst.serializeFMUState(state))
    inst.freeFMUState(state)
    return inst, blob


def model_offset(blob):
    """Where the model's values start: the layer's magic (16), version (4), token length (4) and
    token, interface and mode (1 + 1), time (8), stop flag and stop time (1 + 8)."""
    import struct
    (token_len,) = struct.unpack_from("<I", blob, 20)
    return 24 + token_len + 2 + 8 + 9


def test_crafted_fmu_states_pass_the_same_checks_as_a_set(fmu):
    import struct
    inst, blob = serialized(fmu)
    model = model_offset(blob)
    # Model values: 17 parameter values, then internal_step (index 17), the 16-value start
    # state, 4 rotor commands (index 34), 3 wind forces, the 16-value state.
    cases = {
        "internal_step NaN": (17, float("nan"), "internal_step"),
        "internal_step 0": (17, 0.0, "internal_step"),
        "internal_step -1": (17, -1.0, "internal_step"),
        "a NaN command": (34, float("nan"), "rotor_speed_command"),
        "a NaN state": (41, float("nan"), "not finite"),
        "mass 0": (0, 0.0, "mass"),
    }
    for name, (index, value, expected) in cases.items():
        bad = bytearray(blob)
        struct.pack_into("<d", bad, model + 8 * index, value)
        fails(inst, lambda: inst.deserializeFMUState(bytes(bad)), "fmi3DeserializeFMUState", expected)
    mode_at = 24 + struct.unpack_from("<I", blob, 20)[0] + 1
    for mode, label in ((2, "Event"), (3, "ContinuousTime"), (6, "Failed")):
        bad = bytearray(blob)
        bad[mode_at] = mode
        fails(inst, lambda: inst.deserializeFMUState(bytes(bad)), "fmi3DeserializeFMUState", label)
    # The untouched state still restores.
    restored = inst.deserializeFMUState(bytes(blob))
    inst.setFMUState(restored)
    inst.freeFMUState(restored)
    inst.freeInstance()


def test_a_step_into_a_non_finite_state_is_discarded_and_changes_nothing(fmu):
    inst = fmu.cs("stiff")
    # Rotational drag 100 N m s/rad on 4e-3 kg m^2 is a time constant of 40 us: RK4 at 1 ms explodes.
    fmu.set(inst, "rotational_drag", [100.0, 100.0, 100.0])
    fmu.set(inst, "initial_body_rates", [1.0, 0.0, 0.0])
    running(inst)
    before = fmu.get(inst, "body_rates")
    with pytest.raises(FMICallException) as e:
        for k in range(1000):
            inst.doStep(k * 1e-3, 1e-3)
            before = fmu.get(inst, "body_rates")
    assert e.value.status == 2, "fmi3Discard"
    assert "non-finite" in inst.log.text() and "the step was not taken" in inst.log.text(), inst.log.text()
    assert fmu.get(inst, "body_rates") == before, "a discarded step leaves the state as it was"
    inst.freeInstance()
