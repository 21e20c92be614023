"""The wheel: built from this tree, installed into a fresh venv outside it, used from outside it
(fixtures ``dobgen_wheel`` / ``wheel_venv`` in conftest; the SIL suite runs its harness from the
same install)."""

import json
import os
import subprocess
import zipfile
from email.parser import Parser
from pathlib import Path

from conftest import EXAMPLES, ROOT

ENV = {
    **os.environ,
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "DOBGEN_PROGRESS": "0",
}


def _run(cmd, cwd, timeout=300, **kw):
    r = subprocess.run(
        [str(c) for c in cmd],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
        env=kw.pop("env", ENV),
        **kw,
    )
    assert r.returncode == 0, f"{cmd}: exit {r.returncode}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    return r


def test_wheel_ships_data_metadata_and_every_package(dobgen_wheel):
    wheel = dobgen_wheel
    z = zipfile.ZipFile(wheel)
    names = set(z.namelist())
    for folder, pattern in (
        ("templates", "*.j2"),
        ("firmware", "*.[ch]"),
        ("firmware/pil", "*"),
        ("sil", "*"),
        ("examples", "*.toml"),
        ("examples", "*.csv"),
        ("examples", "*.ipynb"),
    ):
        for f in (ROOT / folder).glob(pattern):
            if f.is_file():
                assert f"dobgen/_data/{folder}/{f.name}" in names, (
                    f"{folder}/{f.name} missing from the wheel"
                )
    assert "dobgen/py.typed" in names and "dobgen/__main__.py" in names
    # every Python package of the source tree is in the wheel (the package list is explicit)
    for init in (ROOT / "generator" / "dobgen").rglob("__init__.py"):
        rel = init.relative_to(ROOT / "generator").as_posix()
        assert rel in names, f"package {init.parent.name} missing from the wheel"
    meta_name = next(n for n in names if n.endswith(".dist-info/METADATA"))
    meta = Parser().parsestr(z.read(meta_name).decode())
    assert meta["License-Expression"] == "BSD-3-Clause"
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert meta["Description-Content-Type"] == "text/markdown" and "dobgen" in meta.get_payload()
    assert any("Typing :: Typed" == c for c in meta.get_all("Classifier"))
    reqs = meta.get_all("Requires-Dist")
    core = [r for r in reqs if "extra ==" not in r]
    core_names = {r.split(">")[0].split("=")[0].split("<")[0].strip().lower() for r in core}
    assert not core_names & {"matplotlib", "python-can", "cantools", "slycot", "control"}, core
    for extra, dep in (
        ("plots", "matplotlib"),
        ("sil", "python-can"),
        ("sil", "cantools"),
        ("riccati", "slycot"),
        ("control", "control"),
    ):
        assert any(r.startswith(dep) and f'extra == "{extra}"' in r for r in reqs), (extra, dep)
    assert set(meta.get_all("Provides-Extra")) >= {
        "plots",
        "sil",
        "riccati",
        "control",
        "all",
        "dev",
        "docs",
    }


BLOCK_EXTRAS = r"""
import sys
for name in ("matplotlib", "slycot", "can", "cantools", "control"):
    # as if not installed: import fails, importlib.util.find_spec gives None
    sys.modules[name] = None
from dobgen.cli import main
main(prog_name="dobgen")
"""


def test_installed_wheel_core_only_runs_design_codegen_test_pil_from_outside(wheel_venv):
    """The wheel with no extra importable (matplotlib, slycot, python-can, cantools, python-control
    hidden), from its own example."""
    venv = wheel_venv
    base, py = venv["base"], venv["py"]
    work = base / "work"
    work.mkdir()
    (work / "core.py").write_text(BLOCK_EXTRAS)
    dobgen = [py, work / "core.py"]
    _run([*dobgen, "example", "hdd", "--out", work / "ex"], cwd=work)  # the wheel's own example
    spec = work / "ex" / "hdd.toml"
    assert spec.read_bytes() == (EXAMPLES / "hdd.toml").read_bytes()
    where = _run(
        [
            py,
            "-c",
            "import dobgen, dobgen.app.resources as r; print(dobgen.__file__); "
            "print(r.templates_dir()); print(r.firmware_dir()); print(r.sil_dir()); "
            "print(r.examples_dir())",
        ],
        cwd=work,
    ).stdout.split()
    for p in where:  # the wheel's files, nothing from the source tree
        assert Path(p).resolve().is_relative_to(venv["purelib"].resolve()), where
    assert "0.1.0" in _run([py, "-m", "dobgen", "--version"], cwd=work).stdout
    r = _run([*dobgen, "design", spec, "--out", work / "d"], cwd=work)
    assert "plots skipped" in r.stderr and "dobgen[plots]" in r.stderr
    assert (work / "d" / "design.json").exists() and not list((work / "d").glob("*.png"))
    assert (
        "slycot" in (work / "d" / "report.md").read_text()
    )  # the Riccati cross-check says why it did not run
    _run(
        [*dobgen, "codegen", work / "d" / "design.json", "--format", "q31", "--out", work / "c"],
        cwd=work,
    )
    c = work / "c"
    for f in ("sil_node.c", "dob_socketcan.c", "dob_link.c", "hdd_q31.c", "hdd_q31.dbc"):
        assert (c / f).exists(), f
    t = _run([*dobgen, "test", c], cwd=work).stdout
    assert " 0 failed" in t and "passed" in t
    p = _run([*dobgen, "pil", c, "--target", "m4f"], cwd=work).stdout
    assert "1 passed, 0 failed" in p
    r = subprocess.run(
        [str(x) for x in (*dobgen, "sil", c)],
        cwd=work,
        capture_output=True,
        text=True,
        timeout=120,
        env=ENV,
    )
    assert r.returncode == 2 and "dobgen[sil]" in r.stderr, r.stderr
    # python-control is an extra too: plain arrays work without it, its LTI objects name the extra
    api = _run(
        [
            py,
            "-c",
            "import sys; sys.modules['control'] = None\n"
            "from dobgen.api import state_space_arrays, to_control\n"
            "from dobgen.errors import MissingExtra\n"
            "from dobgen.lti import StateSpace\n"
            "print(state_space_arrays(([[0.0]], [[1.0]], [[2.0]], [[0.0]]))[2][0][0])\n"
            "try:\n    to_control(StateSpace([[0.0]], [[1.0]], [[2.0]], [[0.0]]))\n"
            "except MissingExtra as e:\n    print(e)\n",
        ],
        cwd=work,
    ).stdout
    assert api.splitlines()[0] == "2.0" and "pip install 'dobgen[control]'" in api, api
    # SIL with the extra: the node builds from the wheel's sil/ files and the VM finds its guest
    # files
    _run(["make", "-s", "-C", c, "sil"], cwd=work)
    assert (c / "build" / "sil_node").exists()
    ok = _run(
        [
            py,
            "-c",
            "from dobgen.verify.sil import vm; import json; print(json.dumps(vm.available()))",
        ],
        cwd=work,
    )
    assert json.loads(ok.stdout) == [True, ""]
    # the DBC written by codegen carries the spec's physical units
    import cantools

    db = cantools.database.load_file(str(c / "hdd_q31.dbc"))
    assert db.get_message_by_name("sensor").get_signal_by_name("y").unit == "rad"
    assert db.get_message_by_name("command").get_signal_by_name("u").unit == "A"
