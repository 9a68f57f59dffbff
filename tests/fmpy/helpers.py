"""Low-level fmpy access to quadrotor.fmu, with the FMU's log messages collected per instance."""

from dataclasses import dataclass, field

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Model, FMU3Slave

INPUTS = [f"rotor_speed_command_{i}" for i in range(1, 5)] + ["wind_force_x", "wind_force_y", "wind_force_z"]


@dataclass
class Log:
    messages: list = field(default_factory=list)

    def __call__(self, env, status, category, message):
        self.messages.append((status, category.decode(), message.decode()))

    def text(self) -> str:
        return "\n".join(m for _, _, m in self.messages)


class Fmu:
    """One unpacked FMU; hands out instances with their own log."""

    def __init__(self, path):
        self.md = read_model_description(str(path))
        self.dir = extract(str(path))
        self.vars = {v.name: v for v in self.md.modelVariables}

    def vr(self, name) -> int:
        return self.vars[name].valueReference

    def size(self, name) -> int:
        return int(np.prod(self.vars[name].shape)) if self.vars[name].shape else 1

    def cs(self, name="cs", logging_on=False):
        inst = FMU3Slave(guid=self.md.guid, unzipDirectory=self.dir,
                         modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        inst.log = Log()
        inst.instantiate(loggingOn=logging_on, logMessage=inst.log)
        return inst

    def me(self, name="me"):
        inst = FMU3Model(guid=self.md.guid, unzipDirectory=self.dir,
                         modelIdentifier=self.md.modelExchange.modelIdentifier, instanceName=name)
        inst.log = Log()
        inst.instantiate(logMessage=inst.log)
        return inst

    def get(self, inst, name):
        return list(inst.getFloat64([self.vr(name)], self.size(name)))

    def set(self, inst, name, values):
        inst.setFloat64([self.vr(name)], list(values))

    def set_inputs(self, inst, command, wind=(0.0, 0.0, 0.0)):
        inst.setFloat64([self.vr(n) for n in INPUTS], list(command) + list(wind))


def input_table(command, wind, stop):
    """fmpy input signal: constant inputs over [0, stop]."""
    row = (*command, *wind)
    return np.array([(0.0, *row), (stop, *row)], dtype=[("time", "f8")] + [(n, "f8") for n in INPUTS])
