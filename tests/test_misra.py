"""cppcheck's MISRA C:2012 addon on the generated firmware files and the runtime: no
violation of a required rule; the advisory ones are exactly those docs/proven_c.md lists."""

import re
import shutil
import subprocess

import pytest

from conftest import ROOT

pytestmark = pytest.mark.skipif(
    shutil.which("cppcheck") is None, reason="cppcheck not installed (scripts/setup.sh installs it)"
)

# MISRA C:2012 advisory rules (Appendix A of the guidelines); every other rule the addon
# reports is required or mandatory
ADVISORY = {
    "1.2",
    "2.3",
    "2.4",
    "2.5",
    "2.6",
    "2.7",
    "4.2",
    "5.9",
    "8.7",
    "8.9",
    "8.11",
    "8.13",
    "10.5",
    "11.4",
    "11.5",
    "12.1",
    "12.3",
    "12.4",
    "13.3",
    "13.4",
    "15.1",
    "15.4",
    "15.5",
    "17.5",
    "17.8",
    "18.5",
    "19.2",
    "20.1",
    "20.5",
    "20.10",
    "21.12",
}


@pytest.fixture(scope="module")
def generated(tmp_path_factory, hdd_discrete):
    from dobgen.codegen.generate import generate
    from dobgen.pipeline.design_json import write_json

    base = tmp_path_factory.mktemp("misra")
    dj = base / "design.json"
    write_json(hdd_discrete, dj)
    return {
        f: generate(dj, f, base / f, realization="sos") and base / f
        for f in ("q31", "q15", "float32")
    }


def _misra(d, files, defines=()):
    r = subprocess.run(
        [
            "cppcheck",
            "--addon=misra",
            "--std=c99",
            "-q",
            *defines,
            "--template={file}:{line}:{id}",
            *files,
        ],
        cwd=d,
        capture_output=True,
        text=True,
        timeout=600,
    )
    return [
        (m.group(1), m.group(2))
        for m in re.finditer(r"^(\S+?):\d+:misra-c2012-(\d+\.\d+)$", r.stderr + r.stdout, re.M)
    ]


def _documented_advisory():
    text = (ROOT / "docs" / "proven_c.md").read_text()
    return set(re.findall(r"^\| (\d+\.\d+) \| advisory \|", text, re.M))


@pytest.mark.parametrize("fmt", ["q31", "q15", "float32"])
@pytest.mark.parametrize("arch", ["host", "armv6m"])
def test_no_required_rule_violated(generated, fmt, arch):
    d = generated[fmt]
    ctrl = next(p.name for p in d.glob("hdd_discrete_*.c") if not p.name.startswith("test_"))
    found = _misra(
        d,
        [ctrl, "sil_adapter.c", "dob_link.c"],
        ("-D__ARM_ARCH_6M__=1",) if arch == "armv6m" else (),
    )
    assert found, "the addon reported nothing at all (it did not run?)"
    required = sorted({(f, r) for f, r in found if r not in ADVISORY})
    assert required == []
    assert {r for _, r in found} <= _documented_advisory()


def test_runtime_has_no_required_violation():
    """The hand-written runtime C beside the generated controller (the CAN link framing)."""
    fw = ROOT / "firmware"
    found = _misra(fw, ["dob_link.c"])
    assert sorted({(f, r) for f, r in found if r not in ADVISORY}) == []


def test_a_required_violation_is_reported(tmp_path):
    """The check can fail: an unused non-void result (Rule 17.7, required)."""
    (tmp_path / "bad.c").write_text(
        "#include <string.h>\nvoid f(char *a, const char *b);\n"
        "void f(char *a, const char *b) { memcpy(a, b, 1u); }\n"
    )
    assert ("bad.c", "17.7") in _misra(tmp_path, ["bad.c"])
