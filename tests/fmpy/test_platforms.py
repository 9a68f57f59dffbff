"""quadrotor.fmu for every common importer's platform (issue 25): one FMU (FMI 3.0 and one FMI 2.0)
carries x86_64-linux (glibc 2.17 floor), aarch64-linux and x86_64-windows binaries, built by
scripts/build-fmu-all-platforms. Each binary is tested, not just built: its exports counted, its
glibc symbol versions checked, and the same co-simulation flown through it by a small C master
(tests/platforms/master.c) built for its platform: natively, under qemu-user (aarch64) and under
wine (Windows, the master built with mingw-w64). Every platform must print the lines this host's
own build prints, bit for bit, in both FMI versions."""

import os
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import fmpy
import fmpy.validation
import pytest

from conftest import ROOT

HEADERS = ROOT / "vendor" / "fmi-sys" / "headers"
MASTER = ROOT / "tests" / "platforms" / "master.c"
SHIM = ROOT / "tests" / "platforms" / "bcryptprimitives.c"
HOST_LIBRARY = ROOT / "target" / "release" / "libquadrotor.so"
OUTPUTS = ["position_x", "position_y", "position_z", "attitude_phi", "attitude_theta", "attitude_psi",
           "body_rates_p", "body_rates_q", "body_rates_r", "rotor_speed_1", "rotor_speed_2", "rotor_speed_3", "rotor_speed_4"]
# Where each platform's binary sits in each version's FMU.
FOLDERS = {"3": {"x86_64-linux": "x86_64-linux", "aarch64-linux": "aarch64-linux", "x86_64-windows": "x86_64-windows"},
           "2": {"x86_64-linux": "linux64", "aarch64-linux": "aarch64-linux", "x86_64-windows": "win64"}}


def tool(*names):
    for name in names:
        found = shutil.which(name) or (name if os.path.isfile(name) and os.access(name, os.X_OK) else None)
        if found:
            return found
    pytest.fail(f"none of {names} is installed (scripts/test installs them)")


@pytest.fixture(scope="module")
def fmus():
    """{"3": path, "2": path}: the multi-platform FMUs (built unless QUADHIL_ALL_PLATFORMS names them)."""
    given = os.environ.get("QUADHIL_ALL_PLATFORMS")
    out = Path(given) if given else ROOT / "target" / "fmu" / "all-platforms"
    if not given:
        subprocess.run([str(ROOT / "scripts" / "build-fmu-all-platforms"), str(out)], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return {"3": out / "quadrotor.fmu", "2": out / "quadrotor-fmi2.fmu"}


@pytest.fixture(scope="module")
def unpacked(fmus, tmp_path_factory):
    dirs = {}
    for version, path in fmus.items():
        d = tmp_path_factory.mktemp(f"fmi{version}")
        with zipfile.ZipFile(path) as z:
            z.extractall(d)
        dirs[version] = d
    return dirs


def binary(unpacked, version, platform):
    suffix = "dll" if "windows" in platform else "so"
    return unpacked[version] / "binaries" / FOLDERS[version][platform] / f"quadrotor.{suffix}"


@pytest.fixture(scope="module")
def masters(tmp_path_factory):
    """The C master for each platform: host gcc, aarch64-linux-gnu-gcc, mingw-w64 (with the
    bcryptprimitives stand-in wine 8.0 lacks, next to it)."""
    d = tmp_path_factory.mktemp("masters")
    flags = ["-O2", "-Wall", "-Wextra", "-Werror", f"-I{HEADERS}"]
    built = {}
    for platform, cc, name, libs in (("x86_64-linux", "gcc", "master", ["-ldl"]), ("aarch64-linux", "aarch64-linux-gnu-gcc", "master-aarch64", ["-ldl"]),
                                     ("x86_64-windows", "x86_64-w64-mingw32-gcc", "master.exe", [])):
        out = d / name
        subprocess.run([tool(cc), *flags, "-o", str(out), str(MASTER), *libs], check=True)
        built[platform] = out
    subprocess.run([tool("x86_64-w64-mingw32-gcc"), "-O2", "-shared", "-o", str(d / "bcryptprimitives.dll"), str(SHIM), "-ladvapi32"], check=True)
    return built


def arguments(unpacked, version):
    root = ET.parse(unpacked[version] / "modelDescription.xml").getroot()
    token = root.get("instantiationToken") if version == "3" else root.get("guid")
    vr = {v.get("name"): v.get("valueReference") for v in root.find("ModelVariables")}
    commands = ",".join(vr[f"rotor_speed_command_{i}"] for i in range(1, 5))
    return [version, token, commands, ",".join(vr[n] for n in OUTPUTS)]


def fly(masters, platform, library, args, tmp_path):
    version, token, commands, outputs = args
    if platform == "x86_64-linux":
        command = [str(masters[platform]), version, str(library), token, commands, outputs]
        env = os.environ
    elif platform == "aarch64-linux":
        command = [tool("qemu-aarch64"), "-L", "/usr/aarch64-linux-gnu", str(masters[platform]), version, str(library), token, commands, outputs]
        env = os.environ
    else:
        # Windows looks next to the program for DLLs: the master, the FMU's DLL and the stand-in.
        here = masters[platform].parent
        dll = here / f"quadrotor-fmi{version}.dll"
        shutil.copyfile(library, dll)
        wine = tool("wine64", "/usr/lib/wine/wine64", "wine")
        command = [wine, str(masters[platform]), version, "Z:" + str(dll).replace("/", "\\"), token, commands, outputs]
        env = {**os.environ, "WINEPREFIX": str(tmp_path / "wine"), "WINEDEBUG": "-all"}
    run = subprocess.run(command, capture_output=True, text=True, timeout=600, env=env)
    assert run.returncode == 0, f"{platform}: exit {run.returncode}: {run.stderr[-2000:]}"
    return run.stdout.replace("\r\n", "\n").splitlines()


@pytest.mark.parametrize("version", ["3", "2"])
def test_one_fmu_carries_every_platform_and_validates(fmus, version):
    with zipfile.ZipFile(fmus[version]) as z:
        names = z.namelist()
    for platform, folder in FOLDERS[version].items():
        suffix = "dll" if "windows" in platform else "so"
        assert f"binaries/{folder}/quadrotor.{suffix}" in names
    assert fmpy.validation.validate_fmu(str(fmus[version])) == []


@pytest.mark.parametrize("platform", ["x86_64-linux", "aarch64-linux", "x86_64-windows"])
def test_every_binary_exports_the_75_fmi3_and_44_fmi2_functions(unpacked, platform):
    library = binary(unpacked, "3", platform)
    if "windows" in platform:
        table = subprocess.run([tool("x86_64-w64-mingw32-objdump"), "-p", str(library)], capture_output=True, text=True, check=True).stdout
        names = set(re.findall(r"\]\s+(fmi[23]\w+)", table[table.index("[Ordinal/Name Pointer] Table"):]))
    else:
        table = subprocess.run([tool("objdump"), "-T", str(library)], capture_output=True, text=True, check=True).stdout
        names = {line.split()[-1] for line in table.splitlines() if " .text" in line and line.split()[-1].startswith("fmi")}
    assert len({n for n in names if n.startswith("fmi3")}) == 75, sorted(names)
    assert len({n for n in names if n.startswith("fmi2")}) == 44, sorted(names)
    # FMI 2.0's FMU carries the same file.
    assert library.read_bytes() == binary(unpacked, "2", platform).read_bytes()


@pytest.mark.parametrize("platform", ["x86_64-linux", "aarch64-linux"])
def test_linux_binaries_need_no_glibc_above_2_17(unpacked, platform):
    table = subprocess.run([tool("objdump"), "-T", str(binary(unpacked, "3", platform))], capture_output=True, text=True, check=True).stdout
    versions = {tuple(int(p) for p in v.split(".")) for v in re.findall(r"GLIBC_([0-9.]+)", table)}
    assert versions, "the library links glibc"
    assert max(versions) <= (2, 17), f"needs GLIBC_{'.'.join(map(str, max(versions)))}"


@pytest.mark.parametrize("version", ["3", "2"])
def test_every_platform_flies_the_run_this_host_flies_bit_for_bit(unpacked, masters, version, tmp_path):
    args = arguments(unpacked, version)
    reference = fly(masters, "x86_64-linux", HOST_LIBRARY, args, tmp_path)
    assert reference[-1] == "ok" and len(reference) == 48, reference[-3:]
    # The FMU state saved at t = 20 s restores it: the restored outputs are that row's.
    assert reference[-2] == reference[20], "the restored state is the one saved at t = 20 s"
    # The run moves every output (a run that stood still would prove little).
    rows = [[float(x) for x in line.split(",")] for line in reference[:-2]]
    assert all(len({row[i] for row in rows}) > 2 for i in range(1, len(OUTPUTS) + 1))
    for platform in ("x86_64-linux", "aarch64-linux", "x86_64-windows"):
        lines = fly(masters, platform, binary(unpacked, version, platform), args, tmp_path)
        assert lines == reference, f"{platform} differs from this host's build"


def test_fmpy_simulates_the_multi_platform_fmu_as_the_host_one(fmus, fmu_path):
    """fmpy picks the glibc 2.17 library out of the multi-platform FMU; it computes what the
    host-linked one does."""
    kwargs = dict(stop_time=5.0, output_interval=0.01, output=OUTPUTS, start_values={"rotor_speed_command_1": 101.0, "rotor_speed_command_3": 99.5})
    multi = fmpy.simulate_fmu(str(fmus["3"]), **kwargs)
    host = fmpy.simulate_fmu(str(fmu_path), **kwargs)
    for name in OUTPUTS:
        assert (multi[name] == host[name]).all(), name
