"""Native FMI binaries for the pythonfmu / pythonfmu3 FMUs: ``fmi2_cs.c`` (FMI 2.0
co-simulation) and ``fmi3.c`` (FMI 3.0 co-simulation and model exchange), both
built on ``sbc_native.c`` (what they share).

pythonfmu(3) stays the authoring layer (slave module, class, variables,
modelDescription); :func:`install_into_fmu` replaces the stock binary of a built
FMU (FMI 2: ``binaries/linux64/<modelIdentifier>.so``; FMI 3:
``binaries/x86_64-linux/<modelIdentifier>.so`` for the CoSimulation and the
ModelExchange identifier) by ours, compiled with the platform C compiler by
:func:`compile_binary`.  Where no compiler is found, ``compile_binary`` returns
False with a warning and the FMU keeps the stock binary (the documented fallback).

The binary finds its interpreter at instantiate (the running one, ``SBCONTROL_PYTHON``,
the Python that built it if it still exists, ``python3`` on PATH), checks the runtime
packages at the build's versions (:func:`requirements`) and loads that interpreter's
libpython, so a native host needs neither LD_PRELOAD nor environment variables and the
FMU runs on other machines; ``SBCONTROL_LIBPYTHON`` / ``PYTHONHOME`` override.
The Python side of the binaries is :mod:`fmus.native.helpers` (embedded at compile time).
Semantics (state machine, statuses, logging, FMU-state bytes, the fast array
protocol ``fmi2_get_real_into``/``fmi2_set_real_from``, FMI 3:
``fmi3_get_float64_into``/...): the header comments of ``fmi2_cs.c`` and ``fmi3.c``.
"""
from __future__ import annotations

import atexit
import functools
import hashlib
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import tempfile
import warnings
import zipfile
from pathlib import Path
from xml.etree import ElementTree

__all__ = ["HELPERS", "RUNTIME_PACKAGES", "SOURCES", "VERSION_SYMBOLS", "compile_binary",
           "find_compiler", "helper_header", "install_into_fmu", "is_native", "libpython",
           "requirements", "source_bytes"]

_HERE = Path(__file__).resolve().parent
COMMON = (_HERE / "sbc_native.h", _HERE / "sbc_native.c")
# the Python side, embedded as the C string HELPER_SOURCE (sbc_helpers_text.h, generated)
HELPERS = _HERE / "helpers.py"
WARNINGS = ("-Wall", "-Wextra", "-Wshadow", "-Wconversion", "-Wno-sign-conversion")
SOURCES = {2: _HERE / "fmi2_cs.c", 3: _HERE / "fmi3.c"}
# text of sbcontrol_fmi<v>_native_version in the binary
VERSION_SYMBOLS = {2: b"sbcontrol-fmi2-native", 3: b"sbcontrol-fmi3-native"}
PLATFORM_DIRS = {2: "linux64", 3: "x86_64-linux"}
# the binary reads GUID, variables and log categories from this copy (fmpy unzips only
# resources/ and binaries/)
MD_COPY = "resources/sbcontrol_native/modelDescription.xml"


def find_compiler():
    """Path of the platform C compiler ($CC, cc, gcc, clang) or None."""
    for name in filter(None, (os.environ.get("CC"), "cc", "gcc", "clang")):
        path = shutil.which(name)
        if path:
            return path
    return None


def libpython():
    """Path of this interpreter's shared libpython (None if Python is linked statically)."""
    name = sysconfig.get_config_var("LDLIBRARY") or ""
    if not (name.endswith(".so") or ".so." in name):
        return None
    for d in (sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LIBPL")):
        if d and (Path(d) / name).exists():
            return str(Path(d) / name)
    return None


def _c_string(text):
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


# what the slave imports, per FMI version (checked by the binary in an interpreter it
# starts: installed, same major version, at least the build's minor version)
RUNTIME_PACKAGES = {2: ("numpy", "scipy", "numba", "pythonfmu"),
                    3: ("numpy", "scipy", "numba", "pythonfmu3")}


def requirements(fmi=2):
    """``"name:major.minor ..."`` of the runtime packages at this interpreter's versions."""
    from importlib import metadata
    out = []
    for name in RUNTIME_PACKAGES[fmi]:
        try:
            version = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
        out.append(f"{name}:{'.'.join(version.split('.')[:2])}")
    return " ".join(out)


def _defines(fmi=2):
    """What the binary records about the Python that builds it (the interpreter, for an
    FMU that leaves this machine: found anew at instantiate, see fmi2_cs.c)."""
    lib = libpython() or ""
    soname = sysconfig.get_config_var("INSTSONAME") or ""
    sites = [p for p in site.getsitepackages() + [site.getusersitepackages()] if os.path.isdir(p)]
    return {"SBC_LIBPYTHON": lib, "SBC_LIBPYTHON_SONAME": soname if ".so" in soname else "",
            "SBC_PYTHONHOME": sys.base_prefix, "SBC_SITE_DIRS": os.pathsep.join(sites),
            "SBC_PYTHON": sys.executable, "SBC_REQUIRES": requirements(fmi)}


def source_bytes(fmi=2):
    """The C sources, header and Python helpers the FMI ``fmi`` binary is compiled from,
    concatenated."""
    return b"".join(p.read_bytes() for p in (SOURCES[fmi], *COMMON, HELPERS))


def helper_header(folder):
    """Write ``sbc_helpers_text.h`` (HELPER_SOURCE: the bytes of helpers.py as a C string)
    into ``folder``; returns its path."""
    data = HELPERS.read_bytes()
    lines = []
    for line in data.splitlines(keepends=True):
        text = "".join(chr(b) if 32 <= b < 127 and b not in (34, 92, 63) else f"\\{b:03o}"
                       for b in line)
        lines.append(f'    "{text}"')
    path = Path(folder) / "sbc_helpers_text.h"
    path.write_text("/* generated from fmus/native/helpers.py by compile_binary */\n"
                    "static const char HELPER_SOURCE[] =\n" + "\n".join(lines) + ";\n")
    return path


def compile_binary(out_path, cc=None, extra_flags=(), fmi=2):
    """Compile the FMI ``fmi`` (2 or 3) binary into the shared library ``out_path``.

    Returns True on success; False with a :class:`RuntimeWarning` when no C
    compiler is found or the compilation fails (keep the stock pythonfmu
    binary then).
    """
    if not sys.platform.startswith("linux"):
        warnings.warn("the native FMI binary is built for Linux only; keeping pythonfmu's",
                      RuntimeWarning, stacklevel=2)
        return False
    cc = cc or find_compiler()
    if cc is None:
        warnings.warn("no C compiler found (set CC); the FMU keeps the stock pythonfmu binary",
                      RuntimeWarning, stacklevel=2)
        return False
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    gen = Path(tempfile.mkdtemp(prefix="sbcontrol_native_src_"))
    helper_header(gen)
    cmd = [cc, "-O2", "-std=c99", "-fPIC", "-shared", "-fvisibility=hidden", *WARNINGS,
           f"-I{gen}", *[f"-D{k}={_c_string(v)}" for k, v in _defines(fmi).items()], *extra_flags,
           "-o", str(out_path), str(SOURCES[fmi]), str(COMMON[1]), "-ldl", "-lpthread", "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    except (OSError, subprocess.SubprocessError) as exc:
        warnings.warn(f"compiling the native FMI binary failed ({exc}); keeping pythonfmu's",
                      RuntimeWarning, stacklevel=2)
        return False
    finally:
        shutil.rmtree(gen, ignore_errors=True)
    if proc.returncode != 0:
        warnings.warn(f"compiling the native FMI binary failed; keeping pythonfmu's:\n"
                      f"{proc.stderr[-2000:]}", RuntimeWarning, stacklevel=2)
        return False
    return True


@functools.lru_cache(maxsize=None)
def _cached_binary(key, fmi):
    """One compiled binary per source/configuration and process (its folder is removed
    when the process exits: the FMUs carry copies)."""
    folder = Path(tempfile.mkdtemp(prefix="sbcontrol_native_"))
    atexit.register(shutil.rmtree, folder, True)
    path = folder / f"fmi{fmi}.so"
    return path if compile_binary(path, fmi=fmi) else None


def _binary(fmi):
    key = hashlib.sha256(source_bytes(fmi) + repr(sorted(_defines(fmi).items())).encode())
    return _cached_binary(key.hexdigest(), fmi)


def _identifiers(zf):
    """(FMI version, [modelIdentifier of each interface the binary must serve])."""
    root = ElementTree.fromstring(zf.read("modelDescription.xml"))
    version = root.get("fmiVersion")
    if version == "2.0":
        cs = root.find("CoSimulation")
        if cs is None:
            raise ValueError("the native FMI 2.0 binary implements co-simulation; this FMU "
                             "has no CoSimulation interface")
        return 2, [cs.get("modelIdentifier")]
    if version == "3.0":
        ids = [e.get("modelIdentifier") for e in (root.find("CoSimulation"),
                                                   root.find("ModelExchange")) if e is not None]
        if not ids:
            raise ValueError("the FMU has neither a CoSimulation nor a ModelExchange interface")
        return 3, sorted(set(ids))
    raise ValueError(f"the native binaries implement FMI 2.0 and FMI 3.0; this FMU is FMI "
                     f"{version}")


def _targets(zf):
    fmi, ids = _identifiers(zf)
    return fmi, [f"binaries/{PLATFORM_DIRS[fmi]}/{i}.so" for i in ids]


def is_native(fmu_path):
    """True if every binary of the FMU's platform folder is the sbcontrol native one."""
    with zipfile.ZipFile(fmu_path) as zf:
        fmi, targets = _targets(zf)
        names = zf.namelist()
        return all(t in names and VERSION_SYMBOLS[fmi] in zf.read(t) for t in targets)


def install_into_fmu(fmu_path):
    """Replace the stock binary (or binaries) of the built FMU ``fmu_path`` by the native one.

    Returns True if the FMU now carries the native binary, False (FMU
    unchanged, warning issued) if it could not be compiled.  Raises ValueError
    for an FMU that is neither FMI 2.0 co-simulation nor FMI 3.0.
    """
    fmu_path = Path(fmu_path)
    with zipfile.ZipFile(fmu_path) as zf:
        fmi, targets = _targets(zf)
    binary = _binary(fmi)
    if binary is None:
        return False
    data = binary.read_bytes()
    with zipfile.ZipFile(fmu_path) as zf:
        md = zf.read("modelDescription.xml")
        entries = [(info, zf.read(info.filename)) for info in zf.infolist()
                   if info.filename not in (*targets, MD_COPY)]
    tmp = fmu_path.with_name(fmu_path.name + ".native.tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as out:
        for info, content in entries:
            out.writestr(info, content)
        for target in targets:
            info = zipfile.ZipInfo(target, date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o755 << 16
            info.compress_type = zipfile.ZIP_DEFLATED
            out.writestr(info, data)
        out.writestr(zipfile.ZipInfo(MD_COPY, date_time=(1980, 1, 1, 0, 0, 0)), md,
                     zipfile.ZIP_DEFLATED)
    os.replace(tmp, fmu_path)
    return True
