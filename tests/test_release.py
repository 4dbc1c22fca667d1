"""What the wheel ships (issue 14): models/MANIFEST, and the installed star/models against it."""

from pathlib import Path

import pytest

from star.paths import models_dir

SOURCE_MODELS = Path(__file__).resolve().parents[1] / "models"
#: The installed star/models must stay well under 21 MB (measured 19.6 MB: 14.6 MB with
#: the 1 MiB memory-rich networks and the P = 16 Panda pool, then 4.9 MB for the UR5e's
#: complete pool, the third arm issue 27 asks to ship; the complete pools are 16 MB).
MAX_INSTALLED_BYTES = 21_000_000
# a rewritten partition switches between its two names, and so does an inner actor
# (star.pool.partition_file)
PARTITIONS = tuple(
    f"partition_[0-9][0-9][0-9][0-9]{inner}{alt}.npz"
    for inner in ("", ".inner")
    for alt in ("", ".b")
)
POOL_FILES = ("pool.json", "search.json", "MODEL.md", *PARTITIONS)


def manifest_files(models: Path) -> set[str]:
    """The files (relative to models/) that models/MANIFEST names: CMakeLists.txt's
    install rule, read the same way."""
    out: set[str] = set()
    for line in (models / "MANIFEST").read_text().splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("pool "):
            globs = [f"pools/{line[5:]}/{g}" for g in POOL_FILES]
        else:
            globs = [line]
        found = {str(p.relative_to(models)) for g in globs for p in models.glob(g) if p.is_file()}
        assert found, f"models/MANIFEST line {line!r} names no file"
        out |= found
    return out


def needs_source():
    if not (SOURCE_MODELS / "MANIFEST").is_file():
        pytest.skip("needs the source tree's models/")


def test_manifest_names_release_artefacts_only():
    needs_source()
    files = manifest_files(SOURCE_MODELS)
    assert not [f for f in files if "/train/" in f or f.endswith((".csv", ".pt"))]
    from star.kinematics.robots import load_robot
    from star.pool import WeightPool

    for name, robot, P in (
        ("panda-32KiB-fp32-ppo-P128", "panda", 128),
        ("drv90l-8KiB-fp32-ppo-P512", "drv90l", 512),
        ("ur5e-32KiB-fp32-ppo-P128", "ur5e", 128),
    ):  # the complete design-point pools ship whole
        pool = WeightPool.load(SOURCE_MODELS / "pools" / name, load_robot(robot))
        assert pool.P == P and len(pool.finished()) == P
        assert {f"pools/{name}/{pool.info(i)['file']}" for i in range(P)} <= files
    for f in ("panda.xml", "drv90l.xml", "ur5e.xml", "baselines/panda-memrich-ppo.npz"):
        assert f in files
    assert sum((SOURCE_MODELS / f).stat().st_size for f in files) < MAX_INSTALLED_BYTES


def test_manifest_ships_every_file_its_pools_name():
    import json

    needs_source()
    ship = manifest_files(SOURCE_MODELS)
    pools = [f for f in ship if f.startswith("pools/") and f.endswith("/pool.json")]
    assert pools
    for f in pools:
        meta = json.loads((SOURCE_MODELS / f).read_text())
        folder = f.rsplit("/", 1)[0]
        entries = [*meta["partitions"].values()]
        entries += [e["inner"] for e in entries if "inner" in e]
        named = {f"{folder}/{e['file']}" for e in entries}
        assert named <= ship, f"{folder}: {sorted(named - ship)[:3]} would not be installed"
        stray = {s for s in ship if s.startswith(folder + "/partition_")} - named
        assert not stray, f"{folder}: ships {sorted(stray)[:3]}, which pool.json does not name"


def test_installed_models_hold_the_manifest_and_nothing_else():
    needs_source()
    installed = models_dir()
    if installed.resolve() == SOURCE_MODELS.resolve():
        pytest.skip("an editable install reads the source tree's models/")
    have = {str(p.relative_to(installed)) for p in installed.rglob("*") if p.is_file()}
    assert have == manifest_files(SOURCE_MODELS)
    assert sum((installed / f).stat().st_size for f in have) < MAX_INSTALLED_BYTES


def test_cmake_package_version_is_the_python_version():
    import re

    root = Path(__file__).resolve().parents[1]
    py = re.search(r'(?m)^version = "([^"]+)"', (root / "pyproject.toml").read_text())
    cm = re.search(r"project\(star VERSION (\S+)", (root / "CMakeLists.txt").read_text())
    assert py is not None and cm is not None and cm.group(1) == py.group(1)


def test_package_holds_the_c_example():
    """`star example c` writes star/examples/pool_example.c of an installed wheel
    (CMakeLists.txt installs cpp/examples/pool_example.c there), the source tree's file in
    an editable install: the same bytes either way."""
    import star
    from star.cli.example import EXAMPLES, example_path

    root = SOURCE_MODELS.parent
    package = Path(star.__file__).resolve().parent
    for name in EXAMPLES["c"]:
        path = example_path(name)
        if package != root / "python" / "star":  # an installed wheel
            assert path == package / "examples" / name
        if (root / "cpp" / "examples" / name).is_file():
            assert path.read_bytes() == (root / "cpp" / "examples" / name).read_bytes()
