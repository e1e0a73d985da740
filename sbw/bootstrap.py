"""Set up a fresh machine and run: ``python3 -m sbw.bootstrap [demo|test|SBW ARGS...]``.

Standard library only (it runs before anything is installed):
  1. creates ``.venv`` beside the repository (once) and installs the project
     with its test, benchmark and foxglove extras into it (again only when
     pyproject.toml changed);
  2. compiles the numba kernels into their disk cache (``sbw.warm``; seconds when already
     cached, once per change of an equation otherwise), so no node compiles when it starts;
  3. ``test``: installs Debian's chromium (browser tests) and openssl (test
     certificates) when running as root and they are missing, then runs pytest in the venv (exit status 5,
     "no tests collected", is turned into a failure: an empty run proves nothing);
  4. anything else: runs ``sbw`` in the venv with those arguments (default: ``demo``).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / ".venv"
STAMP = VENV / ".installed-pyproject"
PYTEST_NO_TESTS = 5


def venv_bin(name: str) -> Path:
    return VENV / ("Scripts" if os.name == "nt" else "bin") / name


def log(message: str) -> None:
    print(f"[bootstrap] {message}", file=sys.stderr, flush=True)


def ensure_venv() -> None:
    if not venv_bin("python").exists():
        log(f"creating {VENV}")
        venv.create(VENV, with_pip=True)
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if STAMP.exists() and STAMP.read_text() == digest:
        return
    log("installing the project, its test tools, benchmark references and the Foxglove bridge into the venv")
    pip = [str(venv_bin("python")), "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run([*pip, "install", "-e", f"{ROOT}[test,bench,foxglove]"], check=True)
    STAMP.write_text(digest)


def ensure_debian_package(program: str, package: str, purpose: str) -> None:
    """Install ``package`` with apt-get when ``program`` is missing and we are root; else say what skips."""
    if shutil.which(program) or Path(f"/usr/bin/{program}").exists():
        return
    if os.geteuid() != 0 or not shutil.which("apt-get"):
        log(f"{program} missing and not root: {purpose} will skip")
        return
    log(f"installing Debian {package} for {purpose}")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    subprocess.run(["apt-get", "update", "-qq"], check=True, env=env)
    subprocess.run(["apt-get", "install", "-y", "-qq", package], check=True, env=env)


def run_tests(pytest_args: list[str]) -> int:
    ensure_debian_package("chromium", "chromium", "the browser tests")
    ensure_debian_package("openssl", "openssl", "the security tests (they make test certificates)")
    code = subprocess.run([str(venv_bin("python")), "-m", "pytest", *pytest_args], cwd=ROOT).returncode
    if code == PYTEST_NO_TESTS:
        log("pytest collected no tests: treating that as a failure")
        return 1
    return code


def warm_kernels() -> None:
    log("loading (or, after a change of an equation, compiling) the numba kernels")
    subprocess.run([str(venv_bin("python")), "-m", "sbw.warm"], cwd=ROOT, check=True)


def main(argv: list[str]) -> int:
    ensure_venv()
    warm_kernels()
    if argv[:1] == ["test"]:
        return run_tests(argv[1:])
    return subprocess.run([str(venv_bin("sbw")), *(argv or ["demo"])], cwd=ROOT).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
