#!/usr/bin/env python3
"""Set up nfs_ros's environment on a fresh machine: a venv, ROS 2 Jazzy, and the colcon build.

Standard library only: this runs before any dependency exists. `./nfs` calls `ensure`, which
does nothing (in a few milliseconds) while the inputs of the set-up are unchanged, and otherwise
redoes what changed:

1. a `.venv` with every dependency at the pins of tools/constraints.txt;
2. the two workarounds of shared/notes/ros-jazzy-from-pypi.md: the wheels' CMake export files
   name the build host's Python include and numpy paths (rewritten to this machine's), and rosidl
   finds its type supports through AMENT_PREFIX_PATH / CMAKE_PREFIX_PATH pointed at the venv;
3. `colcon build` of `nfs_interfaces` (msg_defs/) and `nfs_ros` (the repository root).

Where `/opt/ros/jazzy/setup.bash` exists, that ROS is used instead of the wheels.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import sysconfig
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / ".venv"
# One stamp per stage, so that a changed .msg rebuilds without reinstalling the venv.
VENV_STAMP = VENV / ".nfs-venv-stamp"
BUILD_STAMP = ROOT / "install" / ".nfs-build-stamp"
SYSTEM_ROS = Path("/opt/ros/jazzy/setup.bash")
# The wheels were built in a manylinux container; their CMake files point there.
BUILD_HOST_PY_INCLUDE = "/opt/python/cp311-cp311/include/python3.11"
BUILD_HOST_NUMPY_INCLUDE = (
    "/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"
)
# Debian packages a bare Debian 12 may lack: venv support, headers, a compiler for rosidl's C.
APT_PACKAGES = ("python3-venv", "python3-dev", "build-essential", "cmake")


class SetupError(Exception):
    """A set-up step failed; the message is the one line the user sees."""


def say(message: str) -> None:
    print(f"nfs setup: {message}", file=sys.stderr, flush=True)


def venv_inputs() -> list[Path]:
    """Files whose change means the venv must be made again."""
    return [
        ROOT / "tools" / "constraints.txt",
        ROOT / "tools" / "requirements.in",
        ROOT / "tools" / "setup_env.py",
    ]


def build_inputs() -> list[Path]:
    """Files whose change means colcon must build again."""
    files = [ROOT / "package.xml", ROOT / "setup.py", ROOT / "setup.cfg"]
    return files + sorted(p for p in (ROOT / "msg_defs").rglob("*") if p.is_file())


def digest_of(files: list[Path]) -> str:
    digest = hashlib.sha256()
    digest.update(f"{sys.version_info[:2]} system_ros={SYSTEM_ROS.exists()}".encode())
    for path in files:
        digest.update(str(path.relative_to(ROOT)).encode())
        digest.update(path.read_bytes() if path.exists() else b"<missing>")
    return digest.hexdigest()


def is_current(stamp: Path, digest: str) -> bool:
    return stamp.exists() and stamp.read_text().strip() == digest


def run(cmd: list[str], what: str, env: dict[str, str] | None = None) -> None:
    """Run one step, its output kept in a log; a failure is one line naming the log."""
    log_dir = ROOT / "log"
    log_dir.mkdir(exist_ok=True)
    log_path = log_dir / f"setup-{what.split()[0]}.log"
    with log_path.open("w") as log:
        result = subprocess.run(cmd, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT)
    if result.returncode != 0:
        tail = log_path.read_text(errors="replace").strip().splitlines()[-1:] or [""]
        raise SetupError(
            f"{what} failed (exit {result.returncode}): {tail[0][:200]} [see {log_path}]"
        )


def missing_system_tools() -> list[str]:
    missing = [tool for tool in ("cc", "c++", "cmake", "make") if shutil.which(tool) is None]
    include = Path(sysconfig.get_paths()["include"]) / "Python.h"
    if not include.exists():
        missing.append("Python.h")
    try:
        import ensurepip  # noqa: F401
    except ImportError:
        missing.append("ensurepip")
    return missing


def ensure_system_tools() -> None:
    missing = missing_system_tools()
    if not missing:
        return
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        raise SetupError(
            f"missing {', '.join(missing)}: install {' '.join(APT_PACKAGES)} (Debian) and re-run"
        )
    say(f"installing Debian packages for {', '.join(missing)}: {' '.join(APT_PACKAGES)}")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    run(["apt-get", "update", "-q"], "apt-get update", env)
    run(["apt-get", "install", "-y", "-q", *APT_PACKAGES], "apt-get install", env)


def venv_python() -> Path:
    return VENV / "bin" / "python"


def create_venv() -> None:
    if VENV.exists():
        shutil.rmtree(VENV)
    say(f"creating {VENV.relative_to(ROOT)} with {sys.executable}")
    flags = ["--system-site-packages"] if SYSTEM_ROS.exists() else []
    run([sys.executable, "-m", "venv", *flags, str(VENV)], "venv creation")
    say("installing pinned dependencies (tools/constraints.txt), about a minute on a cold cache")
    started = time.monotonic()
    requirements = ROOT / "tools" / "requirements.in"
    constraints = ROOT / "tools" / "constraints.txt"
    pip = [str(venv_python()), "-m", "pip", "install", "--disable-pip-version-check", "-q"]
    if SYSTEM_ROS.exists():
        # The system ROS provides rclpy and the build tools; pip brings only pure-Python ones.
        names = [
            line.split("#")[0].strip()
            for line in requirements.read_text().splitlines()
            if line.split("#")[0].strip() and not line.startswith("ros-jazzy-")
        ]
        run([*pip, "-c", str(constraints), *names], "pip install")
    else:
        run([*pip, "-r", str(requirements), "-c", str(constraints)], "pip install")
    say(f"dependencies installed in {time.monotonic() - started:.0f} s")


def patch_wheel_cmake_paths() -> None:
    """Workaround 1: point the wheels' CMake exports at this machine's Python and numpy headers."""
    numpy_include = subprocess.run(
        [str(venv_python()), "-c", "import numpy; print(numpy.get_include())"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    py_include = subprocess.run(
        [str(venv_python()), "-c", "import sysconfig; print(sysconfig.get_paths()['include'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    patched = 0
    for cmake_file in (VENV / "share").rglob("*.cmake"):
        text = cmake_file.read_text(errors="surrogateescape")
        if "/opt/python/cp311-cp311" not in text:
            continue
        text = text.replace(BUILD_HOST_NUMPY_INCLUDE, numpy_include)
        text = text.replace(BUILD_HOST_PY_INCLUDE, py_include)
        cmake_file.write_text(text, errors="surrogateescape")
        patched += 1
    say(f"rewrote build-host include paths in {patched} CMake files")


def build_env() -> dict[str, str]:
    """Workaround 2: rosidl finds type supports through the ament index of the venv prefix."""
    env = dict(os.environ)
    prefix = str(VENV)
    env["VIRTUAL_ENV"] = prefix
    env["PATH"] = f"{VENV / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["AMENT_PREFIX_PATH"] = prefix
    env["CMAKE_PREFIX_PATH"] = prefix
    env.pop("PYTHONPATH", None)
    return env


def colcon_build() -> None:
    say("colcon build of nfs_interfaces (msg_defs/) and nfs_ros")
    started = time.monotonic()
    for stale in ("build", "install"):
        shutil.rmtree(ROOT / stale, ignore_errors=True)
    colcon_args = [
        "build",
        "--base-paths",
        ".",
        "msg_defs",
        "--symlink-install",
        "--event-handlers",
        "console_direct-",
        "--cmake-args",
        f"-DPython3_EXECUTABLE={venv_python()}",
        "-DBUILD_TESTING=OFF",
    ]
    if SYSTEM_ROS.exists():
        cmd = ["bash", "-c", f"source {SYSTEM_ROS} && colcon {' '.join(colcon_args)}"]
        env = dict(os.environ, PATH=f"{VENV / 'bin'}{os.pathsep}{os.environ.get('PATH', '')}")
    else:
        cmd = [str(VENV / "bin" / "colcon"), *colcon_args]
        env = build_env()
    run(cmd, "colcon build", env)
    say(f"colcon build done in {time.monotonic() - started:.0f} s")


def ensure() -> None:
    venv_digest = digest_of(venv_inputs())
    build_digest = digest_of(build_inputs() + venv_inputs())
    venv_ok = is_current(VENV_STAMP, venv_digest) and venv_python().exists()
    if venv_ok and is_current(BUILD_STAMP, build_digest):
        return
    started = time.monotonic()
    say("first run or changed inputs: setting up (later runs skip this)")
    if not venv_ok:
        ensure_system_tools()
        create_venv()
        if not SYSTEM_ROS.exists():
            patch_wheel_cmake_paths()
        VENV_STAMP.write_text(venv_digest + "\n")
    colcon_build()
    BUILD_STAMP.write_text(build_digest + "\n")
    say(f"set-up complete in {time.monotonic() - started:.0f} s")


def main(argv: list[str]) -> int:
    command = argv[1] if len(argv) > 1 else "ensure"
    try:
        if command == "ensure":
            ensure()
        elif command == "force":
            VENV_STAMP.unlink(missing_ok=True)
            ensure()
        else:
            raise SetupError(f"unknown set-up command '{command}' (ensure, force)")
    except SetupError as exc:
        say(f"error: {exc}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
