import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

warnings.filterwarnings("ignore", category=RuntimeWarning)


@pytest.fixture(scope="session")
def hdd_spec():
    from dobgen.spec.parse import load_spec

    return load_spec(EXAMPLES / "hdd.toml")


@pytest.fixture(scope="session")
def hdd_design(hdd_spec):
    from dobgen.pipeline.design import design

    return design(hdd_spec)


def _design(name):
    from dobgen.pipeline.design import design
    from dobgen.spec.parse import load_spec

    return design(load_spec(EXAMPLES / f"{name}.toml"))


@pytest.fixture(scope="session")
def hdd_discrete():
    return _design("hdd_discrete")


@pytest.fixture(scope="session")
def ois_design():
    return _design("ois")


@pytest.fixture(scope="session")
def hdd_peak():
    return _design("hdd_peak")


@pytest.fixture(scope="session")
def hdd_convex():
    return _design("hdd_convex")


# --- the wheel (issue 12): built from a copy of this tree, installed in a fresh venv outside it.
# The fresh venv has no pip and no network: the wheel is installed with --no-deps by this venv's
# pip, and the dependencies come from this venv's site-packages through a .pth line (a path entry:
# the editable install's own .pth files there are not processed, so the only dobgen the fresh venv
# can import is the wheel's).


def _run_ok(cmd, cwd, timeout=1800):
    """Run a build/install step hermetically (no PYTHONPATH or venv of the caller leaks into it);
    the timeout is a hang guard, far above the step's time on a loaded machine."""
    import os
    import subprocess

    env = {
        **{
            k: v
            for k, v in os.environ.items()
            if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")
        },
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
    }
    r = subprocess.run(
        [str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env
    )
    assert r.returncode == 0, f"{cmd}: exit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


@pytest.fixture(scope="session")
def dobgen_wheel(tmp_path_factory):
    """Built from a copy of the tree (no stale build/, nothing written into the checkout)."""
    import shutil
    import sys

    out = tmp_path_factory.mktemp("wheel")
    src = out / "src"
    shutil.copytree(
        ROOT,
        src,
        ignore=shutil.ignore_patterns(
            ".git",
            ".venv",
            ".cache",
            "out",
            "build",
            "*.egg-info",
            "__pycache__",
            ".pytest_cache",
            "tests",
            "bench",
        ),
    )
    _run_ok(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            out,
            src,
        ],
        cwd=out,
    )
    (whl,) = out.glob("dobgen-*.whl")
    return whl


@pytest.fixture(scope="session")
def wheel_venv(dobgen_wheel, tmp_path_factory):
    """A fresh venv outside the tree with the wheel installed; deps from this venv."""
    import sys
    import sysconfig

    base = tmp_path_factory.mktemp("fresh")
    v = base / "venv"
    _run_ok([sys.executable, "-m", "venv", "--without-pip", v], cwd=base)
    py = v / "bin" / "python"
    purelib = _run_ok(
        [py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=base
    ).stdout.strip()
    (Path(purelib) / "dobgen_test_deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run_ok(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            py,
            "install",
            "-q",
            "--no-deps",
            "--no-index",
            dobgen_wheel,
        ],
        cwd=base,
    )
    return {"py": py, "bin": v / "bin", "base": base, "purelib": Path(purelib)}


# Markers by module (pyproject.toml lists them): `pytest -m "not slow"` is the quick loop while
# editing; scripts/test.sh and .ci/run run everything.
_MODULE_MARKS = {
    "test_sil": ("sil", "slow"),
    "test_sil_multi": ("sil",),  # its VM tests are marked slow in the module
    "test_pil": ("pil", "slow"),
    "test_package": ("wheel", "slow"),
    "test_population": ("slow",),
    "test_population_convex": ("slow",),
    "test_population_robust": ("slow",),
    "test_sweep": ("slow",),
    "test_verify": ("slow",),
    "test_prove": ("slow",),
    "test_misra": ("slow",),
    "test_multi_codegen": ("slow",),
}


def pytest_collection_modifyitems(config, items):
    for item in items:
        module = item.module.__name__.rsplit(".", 1)[-1] if item.module else ""
        for name in _MODULE_MARKS.get(module, ()):
            item.add_marker(getattr(pytest.mark, name))
