"""Cost that holds at every optimization level: -O2 and -Os builds of the same generated C.

Every format x realization of hdd_discrete is built twice for Cortex-M4F (QEMU, `dobgen pil`'s
instruction trace, mean over random full-scale inputs) and both builds run bit-exact against
the Python model; the instruction counts of the two builds agree within 5 % (a ratio of two
builds in this run, no absolute timing), and q31 sos stays within the 200 instructions per
step the firmware budget allows.
"""

import shutil

import pytest

pytestmark = [
    pytest.mark.slow,
    pytest.mark.pil,
    pytest.mark.skipif(
        shutil.which("arm-none-eabi-gcc") is None or shutil.which("qemu-system-arm") is None,
        reason="arm-none-eabi-gcc and qemu-system-arm needed (scripts/setup.sh installs them)",
    ),
]

RATIO = 1.05
Q31_SOS_BUDGET = 200  # instructions per step on Cortex-M4F


@pytest.fixture(scope="module")
def generated(tmp_path_factory, hdd_discrete):
    from dobgen.codegen.generate import generate
    from dobgen.pipeline.design_json import write_json

    base = tmp_path_factory.mktemp("ccost")
    write_json(hdd_discrete, base / "design.json")
    dirs = {}

    def get(fmt, real):
        if (fmt, real) not in dirs:
            d = base / f"{fmt}-{real}"
            generate(base / "design.json", fmt, d, realization=real)
            dirs[(fmt, real)] = d
        return dirs[(fmt, real)]

    return get


@pytest.mark.parametrize("real", ["sos", "modal", "dense"])
@pytest.mark.parametrize("fmt", ["q31", "q15", "float32"])
def test_o2_and_os_cost_the_same(generated, fmt, real):
    from dobgen.verify.pil import run_pil

    d = generated(fmt, real)
    (o2,) = run_pil(d, ("m4f",), opt="-O2")
    (os_,) = run_pil(d, ("m4f",), opt="-Os")
    for r in (o2, os_):
        assert r.passed and r.mismatches == 0 and r.opt in ("-O2", "-Os"), r.console
    a, b = o2.instructions_per_step, os_.instructions_per_step
    assert max(a, b) / min(a, b) <= RATIO, (fmt, real, a, b)
    if (fmt, real) == ("q31", "sos"):
        assert max(a, b) <= Q31_SOS_BUDGET, (a, b)
