"""The C++ tests (ctest), the example program and a find_package(star) consumer,
built by CMake into a temp dir.

Extra CMake flags come from STAR_CMAKE_FLAGS (cpp/run_sanitized_tests.sh runs this file
with the sanitizers and -Werror; .ci/run sets STAR_SKIP_CMAKE_TESTS=1 for the plain
test run, so CI builds the C++ once). Skipped when cmake is not on PATH.
"""

import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CMAKE = shutil.which("cmake")

pytestmark = pytest.mark.skipif(
    CMAKE is None or os.environ.get("STAR_SKIP_CMAKE_TESTS") == "1",
    reason="needs cmake (or STAR_SKIP_CMAKE_TESTS=1)",
)


def _run(args: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, **kw)


def _cmeel_prefixes() -> list[str]:
    """Where pip's cmeel-eigen put Eigen's CMake files (as CMakeLists.txt looks)."""
    return [str(Path(p) / "cmeel.prefix") for p in sys.path if (Path(p) / "cmeel.prefix").is_dir()]


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    build = tmp_path_factory.mktemp("cpp") / "build"
    flags = shlex.split(os.environ.get("STAR_CMAKE_FLAGS", ""))
    cfg = _run(
        [CMAKE, "-S", str(ROOT), "-B", str(build), "-DSTAR_BUILD_TESTS=ON"]
        + ["-DSTAR_BUILD_PYTHON=OFF", f"-DPython_EXECUTABLE={sys.executable}", *flags]
    )
    assert cfg.returncode == 0, cfg.stdout + cfg.stderr
    jobs = os.environ.get("STAR_JOBS", "2")
    bld = _run([CMAKE, "--build", str(build), "-j", jobs])
    assert bld.returncode == 0, bld.stdout[-4000:] + bld.stderr[-4000:]
    return build


def test_ctest_and_example(build):
    res = _run(["ctest", "--test-dir", str(build), "--output-on-failure"])
    assert res.returncode == 0, res.stdout[-4000:]
    ex = _run([str(build / "star_accelerator_example")])
    assert ex.returncode == 0
    assert "first inference (loads the network)" in ex.stdout and "loads 0" in ex.stdout


def test_installed_package_serves_find_package(build, tmp_path):
    prefix = tmp_path / "prefix"
    inst = _run([CMAKE, "--install", str(build), "--prefix", str(prefix)])
    assert inst.returncode == 0, inst.stdout + inst.stderr
    assert (prefix / "include" / "star" / "star.hpp").is_file()
    consumer = tmp_path / "consumer"
    paths = ";".join([str(prefix), *_cmeel_prefixes()])
    src = ROOT / "cpp" / "examples" / "find_package"
    cfg = _run([CMAKE, "-S", str(src), "-B", str(consumer), f"-DCMAKE_PREFIX_PATH={paths}"])
    assert cfg.returncode == 0, cfg.stdout + cfg.stderr
    bld = _run([CMAKE, "--build", str(consumer)])
    assert bld.returncode == 0, bld.stdout[-4000:] + bld.stderr[-4000:]
    run = _run([str(consumer / "star_consumer")])
    assert run.returncode == 0 and run.stdout.strip() == "sector 384 of 512", run.stdout
