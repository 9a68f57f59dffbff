"""Low-level fmpy access to quadrotor.fmu (FMI 3.0 or 2.0), with the FMU's log messages collected
per instance."""

from dataclasses import dataclass, field

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Model, FMU2Slave
from fmpy.fmi3 import FMU3Model, FMU3Slave

INPUTS = [f"rotor_speed_command_{i}" for i in range(1, 5)] + ["wind_force_x", "wind_force_y", "wind_force_z"]
# The plant's output record, as the FMU's scalar outputs.
RECORD = ([f"position_{a}" for a in "xyz"] + [f"velocity_{a}" for a in "xyz"] + [f"attitude_{a}" for a in ("phi", "theta", "psi")]
          + [f"body_rates_{a}" for a in "pqr"] + [f"rotor_speed_{i}" for i in range(1, 5)])


@dataclass
class Log:
    messages: list = field(default_factory=list)

    def __call__(self, env, *args):
        # FMI 3.0: (status, category, message); FMI 2.0: (instanceName, status, category, message).
        status, category, message = args[-3:]
        self.messages.append((status, category.decode(), message.decode()))

    def text(self) -> str:
        return "\n".join(m for _, _, m in self.messages)


class Fmu:
    """One unpacked FMU; hands out instances with their own log. Values are read and written by
    variable name, or by quantity name for all its scalars (position: position_x, _y, _z)."""

    def __init__(self, path):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.v2 = self.md.fmiVersion.startswith("2")

    def names(self, quantity) -> list:
        if quantity in self.vars:
            return [quantity]
        found = [n for n in self.vars if n.startswith(quantity + "_") and "_" not in n[len(quantity) + 1:]]
        assert found, f"no variable or quantity {quantity!r}"
        return found

    def vr(self, name) -> int:
        return self.vars[name].valueReference

    def vrs(self, quantity) -> list:
        return [self.vr(n) for n in self.names(quantity)]

    def cs(self, name="cs", logging_on=False):
        cls = FMU2Slave if self.v2 else FMU3Slave
        inst = cls(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        inst.log = Log()
        if self.v2:
            _instantiate2(inst, logging_on)
        else:
            inst.instantiate(loggingOn=logging_on, logMessage=inst.log)
        return inst

    def me(self, name="me"):
        cls = FMU2Model if self.v2 else FMU3Model
        inst = cls(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName=name)
        inst.log = Log()
        if self.v2:
            _instantiate2(inst, False)
        else:
            inst.instantiate(logMessage=inst.log)
        return inst

    def get_reals(self, inst, vrs):
        return list(inst.getReal(vrs)) if self.v2 else list(inst.getFloat64(vrs, len(vrs)))

    def set_reals(self, inst, vrs, values):
        if self.v2:
            inst.setReal(vrs, list(values))
        else:
            inst.setFloat64(vrs, list(values))

    def get(self, inst, quantity):
        return self.get_reals(inst, self.vrs(quantity))

    def set(self, inst, quantity, values):
        self.set_reals(inst, self.vrs(quantity), values)

    def flag(self, inst, name) -> bool:
        return bool(list(inst.getBoolean([self.vr(name)]))[0])

    def set_inputs(self, inst, command, wind=(0.0, 0.0, 0.0)):
        self.set_reals(inst, [self.vr(n) for n in INPUTS], list(command) + list(wind))

    def record(self, inst):
        return self.get_reals(inst, [self.vr(n) for n in RECORD])


def _instantiate2(inst, logging_on):
    """fmpy's FMI 2.0 instantiate with our collecting logger (fmpy's default prints instead)."""
    from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(inst.log)
    callbacks.allocateMemory = defaultCallbacks.allocateMemory
    callbacks.freeMemory = defaultCallbacks.freeMemory
    inst.instantiate(loggingOn=logging_on, callbacks=callbacks)


def input_table(command, wind, stop):
    """fmpy input signal: constant inputs over [0, stop]."""
    row = (*command, *wind)
    return np.array([(0.0, *row), (stop, *row)], dtype=[("time", "f8")] + [(n, "f8") for n in INPUTS])
