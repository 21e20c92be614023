import subprocess
import sys
import tomllib

import pytest

from dobgen.errors import SpecError
from dobgen.spec import parse_spec

from conftest import EXAMPLES


def base():
    return tomllib.loads((EXAMPLES / "hdd.toml").read_text())


@pytest.mark.parametrize("mutate, path, words", [
    (lambda d: d.update(colour="red"), "colour", "unknown key"),
    (lambda d: d["plant"]["sections"][1].update(freq_rad_s=1.0), "plant.sections[1].freq", "not both"),
    (lambda d: d["plant"]["sections"][1].pop("freq_hz"), "plant.sections[1].freq", "freq_hz (Hz) or freq_rad_s"),
    (lambda d: d["plant"]["sections"][0].update(kind="magic"), "plant.sections[0].kind", "valid choices"),
    (lambda d: d["plant"].update(nominal=["nope"]), "plant.nominal[0]", "no section named"),
    (lambda d: d["outer_loop"].update(gain_margin_db="big"), "outer_loop.gain_margin_db", "expected a number"),
    (lambda d: d["weight"]["base"].update(lower_db=3.0), "weight.base.lower_db", "below upper_db"),
    (lambda d: d.pop("sample_rate_hz"), "sample_rate_hz", "missing"),
    (lambda d: d["synthesis"].update(solver="MOSEK9"), "synthesis.solver", "valid choices"),
    (lambda d: d.update(name="Bad Name"), "name", "C identifier"),
])
def test_bad_spec_names_the_key(mutate, path, words):
    d = base()
    mutate(d)
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    assert e.value.path == path
    assert words in e.value.message


def test_cli_bad_spec_exits_nonzero_without_output(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((EXAMPLES / "hdd.toml").read_text().replace("zeta = 0.1", "zeta = 'x'"))
    out = tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "dobgen.cli", "design", str(bad), "--out", str(out)],
                       capture_output=True, text=True)
    assert r.returncode == 2
    assert "plant.sections[1].zeta" in r.stderr
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.toml"]


def test_cli_not_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed")
    r = subprocess.run([sys.executable, "-m", "dobgen.cli", "design", str(bad)], capture_output=True, text=True)
    assert r.returncode == 2 and "not valid TOML" in r.stderr


def test_unreachable_targets_are_refused(tmp_path):
    from dobgen.design import design
    from dobgen.errors import DesignError
    d = base()
    d["outer_loop"].update(gain_margin_db=40.0, phase_margin_deg=85.0)
    with pytest.raises(DesignError, match="targets not reachable"):
        design(parse_spec(d))
