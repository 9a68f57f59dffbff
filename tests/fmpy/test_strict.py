"""Strict where the standards are strict (issue 25): non-finite derivatives and outputs are
discarded, not returned as OK; SetContinuousStates only in Continuous-Time Mode; FMI 2.0 refuses
an empty instance name, a value reference its XML does not declare and an inverted experiment at
once; a communication step too long for the FMU is fmi3Discard / fmi2Discard, named by the
function that was called. Both FMI versions."""

import ctypes

import pytest
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave

from helpers import Fmu, _instantiate2

DISCARD, ERROR = 2, 3


@pytest.fixture(scope="module")
def fmu(any_fmu_path):
    return Fmu(any_fmu_path)


def status_of(call):
    """The status a call returned: 0 when fmpy raised nothing."""
    try:
        call()
    except FMICallException as e:
        return e.status
    return 0


def refused(inst, call, status, *said):
    before = len(inst.log.messages)
    with pytest.raises(FMICallException) as e:
        call()
    assert e.value.status == status, f"status {e.value.status}, expected {status}"
    new = "\n".join(m for _, _, m in inst.log.messages[before:])
    for text in said:
        assert text in new, f"{text!r} not in log: {new!r}"


def initialized(fmu, inst):
    """`inst` through (FMI 2.0's experiment and) initialization."""
    if fmu.v2:
        inst.setupExperiment(startTime=0.0)
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    return inst


def me_in_continuous_time(fmu):
    inst = initialized(fmu, fmu.me())
    (inst.newDiscreteStates if fmu.v2 else inst.updateDiscreteStates)()
    inst.enterContinuousTimeMode()
    return inst


def states(inst):
    x = (ctypes.c_double * 16)()
    inst.getContinuousStates(x, 16)
    return list(x)


def derivatives_call(fmu, inst, dx):
    return lambda: (inst.getDerivatives if fmu.v2 else inst.getContinuousStateDerivatives)(dx, 16)


def test_non_finite_derivatives_and_outputs_are_discarded(fmu):
    inst = me_in_continuous_time(fmu)
    v = "fmi2" if fmu.v2 else "fmi3"
    x = states(inst)
    # Body rates of 1e200 rad/s: finite states whose gyroscopic terms (p q, q r) overflow to inf.
    extreme = x[:9] + [1e200] * 3 + x[12:]
    inst.setContinuousStates((ctypes.c_double * 16)(*extreme), 16)
    dx = (ctypes.c_double * 16)()
    refused(inst, derivatives_call(fmu, inst, dx), DISCARD, f"{v}GetDerivatives" if fmu.v2 else "fmi3GetContinuousStateDerivatives",
            "the derivative of continuous state", "inf", "outside the model's domain")
    # Every Float64 output read at that state is finite, or discarded naming the variable (this
    # model's outputs are states or clipped rotor speeds: finite whenever the states are).
    outputs = [var for var in fmu.md.modelVariables if var.causality == "output" and var.type in ("Real", "Float64")]
    discarded = []
    for var in outputs:
        values = []
        status = status_of(lambda: values.extend(fmu.get_reals(inst, [var.valueReference])))
        if status == 0:
            assert all(abs(v) < float("inf") for v in values), f"{var.name} = {values} returned OK"
        else:
            assert status == DISCARD, f"{var.name}: status {status}"
            assert var.name in inst.log.text()
            discarded.append(var.name)
    # Back to a sane state, everything is OK again.
    inst.setContinuousStates((ctypes.c_double * 16)(*x), 16)
    (inst.getDerivatives if fmu.v2 else inst.getContinuousStateDerivatives)(dx, 16)
    assert all(abs(d) < float("inf") for d in dx)
    inst.freeInstance()


def test_set_continuous_states_only_in_continuous_time_mode(fmu):
    inst = me_in_continuous_time(fmu)
    x = (ctypes.c_double * 16)(*states(inst))
    inst.setContinuousStates(x, 16)
    inst.enterEventMode()
    v = "fmi2" if fmu.v2 else "fmi3"
    refused(inst, lambda: inst.setContinuousStates(x, 16), ERROR, f"{v}SetContinuousStates", "not allowed in Event mode")
    inst.freeInstance()


def test_a_step_too_long_is_discarded_by_the_function_called(fmu):
    inst = initialized(fmu, fmu.cs())
    v = "fmi2" if fmu.v2 else "fmi3"
    other = "fmi3" if fmu.v2 else "fmi2"
    before = fmu.get(inst, "position")
    for step in (1e4, 1e12):
        n = len(inst.log.messages)
        refused(inst, lambda: inst.doStep(0.0, step), DISCARD, f"{v}DoStep: a communication step of", "at most 1000000", "the step was not taken")
        assert not any(f"{other}DoStep" in m for _, _, m in inst.log.messages[n:])
    assert fmu.get(inst, "position") == before
    inst.doStep(0.0, 0.01)  # and the instance still steps
    inst.freeInstance()


def fmi2_only(fmu):
    if not fmu.v2:
        pytest.skip("an FMI 2.0 rule")


def test_fmi2_refuses_an_empty_instance_name(fmu):
    fmi2_only(fmu)
    for name in ("", "   "):
        inst = FMU2Slave(guid=fmu.md.guid, unzipDirectory=fmu.dir, modelIdentifier="quadrotor", instanceName=name)
        from helpers import Log
        inst.log = Log()
        with pytest.raises(Exception, match="Failed to instantiate"):
            _instantiate2(inst, False)
        assert "instanceName is empty" in inst.log.text(), inst.log.text()


def test_fmi2_refuses_value_references_its_xml_does_not_declare(fmu):
    fmi2_only(fmu)
    declared = {v.valueReference for v in fmu.md.modelVariables}
    assert 0 not in declared, "FMI 2.0's XML declares no time variable"
    inst = fmu.cs()
    inst.setupExperiment(startTime=0.0)
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    refused(inst, lambda: inst.getReal([0]), ERROR, "fmi2GetReal", "unknown value reference 0")
    refused(inst, lambda: inst.setReal([0], [1.0]), ERROR, "fmi2SetReal", "unknown value reference 0")
    refused(inst, lambda: inst.getInteger([0]), ERROR, "unknown value reference 0")
    inst.freeInstance()


def test_fmi2_refuses_an_inverted_experiment_at_once(fmu):
    fmi2_only(fmu)
    inst = fmu.cs()
    refused(inst, lambda: inst.setupExperiment(startTime=1.0, stopTime=0.5), ERROR, "fmi2SetupExperiment", "stopTime = 0.5 is before startTime = 1")
    # The instance is still in Instantiated mode and takes a sane experiment.
    inst.setupExperiment(startTime=0.0, stopTime=1.0)
    inst.enterInitializationMode()
    inst.exitInitializationMode()
    inst.doStep(0.0, 0.01)
    inst.freeInstance()
