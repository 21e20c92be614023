"""An unstable DO is said on the terminal and in the report, and gets no C code.

The first-order motor of tests/specs/dcmotor_targets.toml designed in continuous time gives a
DO with a pole in the right half plane; its minimal, balanced realization silently loses that
mode (and with it most of the DO's low-frequency response), so code generation must compare
the realization with the design's DO and refuse.
"""

import json
import os
import re
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import ROOT
from dobgen.codegen.generate import check_realized_do, refuse_unstable
from dobgen.errors import CodegenError
from dobgen.lti import StateSpace

FS = 10000.0


def _dt(A, B, C, D=0.0):
    return StateSpace(
        np.atleast_2d(A), np.atleast_2d(B), np.atleast_2d(C), np.atleast_2d(D), 1 / FS
    )


def _real(do: StateSpace, c: StateSpace | None = None):
    c = c or _dt([[0.5]], [[1.0]], [[1.0]])
    return SimpleNamespace(fs=FS, DO=SimpleNamespace(sys=do), C=SimpleNamespace(sys=c))


def test_a_realization_that_drops_the_dos_unstable_mode_is_refused_with_its_pole():
    z_u = np.exp(9.0 / FS)  # s = +9 rad/s
    design = _dt(np.diag([z_u, 0.5]), [[0.01], [1.0]], [[1.0, 1.0]])
    dropped = _dt([[0.5]], [[1.0]], [[1.0]])  # the stable part only
    with pytest.raises(CodegenError, match="the DO is unstable") as e:
        check_realized_do(design, _real(dropped))
    s = float(re.search(r"s = ([+-][0-9.]+)", str(e.value)).group(1))
    assert abs(s - 9.0) < 1e-3 and "no C is generated" in str(e.value)
    # the same DO realized with its mode passes this check and is refused as unstable
    check_realized_do(design, _real(design))
    with pytest.raises(CodegenError, match=r"the DO is unstable: pole at z = 1\.000900"):
        refuse_unstable(_real(design))


def test_a_faithful_stable_realization_passes():
    design = _dt(np.diag([0.9, 0.5]), [[1.0], [1.0]], [[1.0, -0.5]])
    T = np.array([[2.0, 1.0], [0.5, 1.0]])  # the same DO in other coordinates
    Ti = np.linalg.inv(T)
    other = _dt(Ti @ design.A @ T, Ti @ design.B, design.C @ T)
    check_realized_do(design, _real(other))
    refuse_unstable(_real(other))
    with pytest.raises(CodegenError, match="internal: the realized DO differs"):
        check_realized_do(design, _real(_dt(np.diag([0.9, 0.5]), [[1.0], [1.0]], [[1.0, 0.5]])))


@pytest.mark.slow
def test_continuous_motor_design_with_an_unstable_do_warns_and_gets_no_c(tmp_path):
    spec = tmp_path / "spec.toml"
    text = (ROOT / "tests" / "specs" / "dcmotor_targets.toml").read_text()
    spec.write_text(text.replace('domain = "discrete"', 'domain = "continuous"'))
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "DOBGEN_PROGRESS": "0"}
    out = tmp_path / "design"
    r = subprocess.run(
        [sys.executable, "-m", "dobgen", "design", str(spec), "--out", str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=1200,
    )
    assert r.returncode == 0, r.stderr
    d = json.loads((out / "design.json").read_text())
    # independent: the continuous DO has a pole in the right half plane
    Kc = StateSpace.from_dict(d["systems"]["C_DO"])
    s_max = float(np.max(np.linalg.eigvals(Kc.A).real))
    assert s_max > 0
    assert "warning: the DO itself is unstable" in r.stdout + r.stderr
    report = (out / "report.md").read_text()
    assert "**Warning:** the DO itself is unstable" in report
    s_rep = float(re.search(r"s = ([+-][0-9.]+)", report).group(1))
    assert abs(s_rep - s_max) <= 0.01 * s_max  # tustin: fs ln z is s to (s T)^2
    if d["metrics"]["pes_improvement_pct"] == "nan":  # not established; the reader refuses it
        d["metrics"]["pes_improvement_pct"] = 0.0  # (requested separately): not under test here
        (out / "design.json").write_text(json.dumps(d))
    r = subprocess.run(
        [sys.executable, "-m", "dobgen", "codegen", str(out / "design.json"), "--format",
         "float32", "--out", str(tmp_path / "c")],
        capture_output=True, text=True, env=env, timeout=1200,
    )  # fmt: skip
    assert r.returncode == 4 and "the DO is unstable" in r.stderr, r.stderr
    assert "no C is generated" in r.stderr and not (tmp_path / "c").exists()
