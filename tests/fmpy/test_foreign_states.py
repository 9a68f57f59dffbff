"""FMU states only from this FMU: a foreign, freed or another instance's state, and an instance
pointer the FMU never made, are refused with fmi3Error / fmi2Error and a log message; the host
never crashes and the instance is unchanged (issue 25). The fuzzing runs in a child process
(fuzz_states.py) so that a crash is a failed assertion here, not a lost test session."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
CASES = 500 + 2 + 1 + 2 + 1  # random addresses, zeroed and junk memory, freed, others', an instance


@pytest.mark.parametrize("seed", [1, 2])
def test_foreign_freed_and_zeroed_states_are_refused(any_fmu_path, seed):
    run = subprocess.run([sys.executable, str(HERE / "fuzz_states.py"), str(any_fmu_path), str(seed)], cwd=HERE, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, f"the host died (exit {run.returncode}): {run.stderr[-2000:]}"
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["accepted"] == [], report["accepted"]
    assert report["refused"] == CASES
    # Each refusal is four calls (set, size, get into it, free), each logged.
    assert report["errors_logged"] >= 4 * CASES
    assert report["steps"] == CASES, "the instance kept stepping after every refusal"
    assert report["mass_unchanged"] and report["finite"]
    assert report["own_state"] == [0, 0, 0], "the instance's own states still get, set and free"
