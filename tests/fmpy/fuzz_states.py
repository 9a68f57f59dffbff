"""Child process of test_foreign_states.py: hands quadrotor.fmu FMU states and instances it never
made (random addresses, zeroed and junk memory, freed states, another instance's, a freed
instance's) through its C functions, as a careless host would, and prints what came back as JSON.
A crash ends this process, not the test session: the parent asserts the exit status.

    python3 fuzz_states.py FMU SEED
"""

import ctypes
import json
import random
import sys

from helpers import Fmu

ERROR = 3


def main(path, seed):
    fmu = Fmu(path)
    v = "fmi2" if fmu.v2 else "fmi3"
    state_word = "FMUstate" if fmu.v2 else "FMUState"
    insts = [fmu.cs(name) for name in ("fuzz", "other", "doomed")]
    for inst in insts:
        if fmu.v2:
            inst.setupExperiment(startTime=0.0)
        inst.enterInitializationMode()
        inst.exitInitializationMode()
    fuzz, other, doomed = insts
    lib = ctypes.CDLL(fuzz.dll._name)
    vp = ctypes.c_void_p

    def fn(name, *args):
        f = getattr(lib, f"{v}{name}")
        f.argtypes = list(args)
        f.restype = ctypes.c_int
        return f

    set_state = fn(f"Set{state_word}", vp, vp)
    get_state = fn(f"Get{state_word}", vp, ctypes.POINTER(vp))
    free_state = fn(f"Free{state_word}", vp, ctypes.POINTER(vp))
    size_of = fn(f"Serialized{state_word}Size", vp, vp, ctypes.POINTER(ctypes.c_size_t))
    if fmu.v2:
        do_step = fn("DoStep", vp, ctypes.c_double, ctypes.c_double, ctypes.c_int)
        step = lambda c, t: do_step(c, t, 0.001, 1)  # noqa: E731
    else:
        do_step = fn("DoStep", vp, ctypes.c_double, ctypes.c_double, ctypes.c_bool, *[ctypes.POINTER(ctypes.c_bool)] * 3, ctypes.POINTER(ctypes.c_double))
        flags = [ctypes.c_bool() for _ in range(3)]
        last = ctypes.c_double()
        step = lambda c, t: do_step(c, t, 0.001, True, *[ctypes.byref(f) for f in flags], ctypes.byref(last))  # noqa: E731
    me = fuzz.component.value if hasattr(fuzz.component, "value") else fuzz.component
    t = 0.0
    report = {"refused": 0, "accepted": [], "steps": 0, "errors_logged": 0}
    mass_before = fmu.get(fuzz, "mass")

    def refused(pointer, what):
        nonlocal t
        size = ctypes.c_size_t()
        slot = vp(pointer)
        statuses = [set_state(me, pointer), size_of(me, pointer, ctypes.byref(size)), get_state(me, ctypes.byref(slot))]
        unchanged = slot.value == pointer
        statuses.append(free_state(me, ctypes.byref(slot)))
        unchanged = unchanged and slot.value == pointer
        if all(s == ERROR for s in statuses) and unchanged:
            report["refused"] += 1
        else:
            report["accepted"].append(f"{what}: {statuses}, slot changed: {not unchanged}")
        if step(me, t) == 0:
            report["steps"] += 1
            t += 0.001

    rng = random.Random(seed)
    for k in range(500):
        r = rng.getrandbits(64)
        pointer = [r % 4096 + 1, r & ~7 & (2**64 - 1), r | 1, r % (1 << 47)][k % 4]
        refused(pointer, f"random {pointer:#x}")
    buffers = [ctypes.create_string_buffer(4096), ctypes.create_string_buffer(bytes(rng.getrandbits(8) for _ in range(4096)))]
    for name, buffer in zip(("zeroed 4 KiB", "junk 4 KiB"), buffers):
        refused(ctypes.addressof(buffer), name)
    # A state freed, then passed again.
    slot = vp()
    assert get_state(me, ctypes.byref(slot)) == 0
    freed = slot.value
    assert free_state(me, ctypes.byref(slot)) == 0 and not slot.value
    refused(freed, "a freed state")
    # Another live instance's state, and a state whose instance was freed.
    theirs, doomed_state = vp(), vp()
    assert get_state(other.component, ctypes.byref(theirs)) == 0
    assert get_state(doomed.component, ctypes.byref(doomed_state)) == 0
    refused(theirs.value, "another instance's state")
    doomed.freeInstance()
    refused(doomed_state.value, "a state of a freed instance")
    # An instance passed as a state.
    refused(other.component.value if hasattr(other.component, "value") else other.component, "an instance")
    # Instances it never made, or freed.
    for k in range(200):
        pointer = rng.getrandbits(47) & ~7
        if step(pointer, 0.0) != ERROR:
            report["accepted"].append(f"{v}DoStep on instance {pointer:#x}")
    doomed_ptr = doomed.component.value if hasattr(doomed.component, "value") else doomed.component
    if step(doomed_ptr, 0.0) != ERROR:
        report["accepted"].append(f"{v}DoStep on a freed instance")
    report["mass_unchanged"] = fmu.get(fuzz, "mass") == mass_before
    report["errors_logged"] = sum(1 for status, _, m in fuzz.log.messages if status == ERROR and state_word in m)
    report["finite"] = all(x == x for x in fmu.record(fuzz))
    # The instance's own states still work.
    slot = vp()
    report["own_state"] = [get_state(me, ctypes.byref(slot)), set_state(me, slot.value), free_state(me, ctypes.byref(slot))]
    fuzz.freeInstance()
    other.freeInstance()
    print(json.dumps(report))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]))
