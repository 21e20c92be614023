import subprocess
import sys
import tomllib

import pytest

from conftest import EXAMPLES, ROOT
from dobgen.errors import SpecError
from dobgen.spec.parse import parse_spec


def base():
    return tomllib.loads((EXAMPLES / "hdd.toml").read_text())


@pytest.mark.parametrize(
    "mutate, path, words",
    [
        (lambda d: d.update(colour="red"), "colour", "unknown key"),
        (
            lambda d: d["plant"]["sections"][1].update(freq_rad_s=1.0),
            "plant.sections[1].freq",
            "not both",
        ),
        (
            lambda d: d["plant"]["sections"][1].pop("freq_hz"),
            "plant.sections[1].freq",
            "freq_hz (Hz) or freq_rad_s",
        ),
        (
            lambda d: d["plant"]["sections"][0].update(kind="magic"),
            "plant.sections[0].kind",
            "valid choices",
        ),
        (lambda d: d["plant"].update(nominal=["nope"]), "plant.nominal[0]", "no section named"),
        (
            lambda d: d["outer_loop"].update(gain_margin_db="big"),
            "outer_loop.gain_margin_db",
            "expected a number",
        ),
        (
            lambda d: d["weight"]["base"].update(lower_db=3.0),
            "weight.base.lower_db",
            "below upper_db",
        ),
        (lambda d: d.pop("sample_rate_hz"), "sample_rate_hz", "missing"),
        (lambda d: d["synthesis"].update(solver="MOSEK9"), "synthesis.solver", "valid choices"),
        (lambda d: d.update(name="Bad Name"), "name", "C identifier"),
    ],
)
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
    r = subprocess.run(
        [sys.executable, "-m", "dobgen.cli", "design", str(bad), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 8  # spec error (2 is a usage error)
    assert "plant.sections[1].zeta" in r.stderr
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.toml"]


def test_cli_not_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed")
    r = subprocess.run(
        [sys.executable, "-m", "dobgen.cli", "design", str(bad)], capture_output=True, text=True
    )
    assert r.returncode == 8 and "not valid TOML" in r.stderr


def test_unreachable_targets_are_refused(tmp_path):
    from dobgen.errors import DesignError
    from dobgen.pipeline.design import design

    d = base()
    d["outer_loop"].update(gain_margin_db=40.0, phase_margin_deg=85.0)
    with pytest.raises(DesignError, match="targets not reachable") as e:
        design(parse_spec(d))
    # the message gives what the search reached and the poles it found
    assert (
        "best found fc" in str(e.value)
        and "controller poles [" in str(e.value)
        and " Hz, zeta " in str(e.value)
    )


# --- names: long names, runtime-file names ---------------------------------


@pytest.mark.parametrize(
    "name, words",
    [
        ("a" * 300, "300 characters long; at most 40"),
        ("dob_rows", "collides with dobgen's runtime and generated files"),
        ("sil_node", "collides"),
        ("test_x", "collides"),
        ("makefile", "collides"),
        ("_hidden", "does not start with '_'"),
    ],
)
def test_bad_names_are_refused(name, words):
    d = base()
    d["name"] = name
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    assert e.value.path == "name" and words in e.value.message
    assert len(str(e.value)) < 400  # a 300-character name is not echoed in full


# --- sampling: causes named before any solve ------------------------------


def _nyquist(mutate):
    d = base()
    mutate(d)
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    return e.value


def test_weight_bandwidth_above_nyquist():
    e = _nyquist(lambda d: d["weight"]["base"].update(bandwidth_hz=6000.0))
    assert e.path == "weight.base.bandwidth" and "Nyquist 5340 Hz" in e.message


def test_crossover_above_half_the_sample_rate():
    e = _nyquist(
        lambda d: d.update(sample_rate_hz=1500.0) or d["weight"]["base"].update(bandwidth_hz=50.0)
    )
    assert e.path == "outer_loop.crossover" and "twice" in e.message and "1828" in e.message


def test_nominal_mode_above_nyquist():
    def m(d):
        d["plant"]["nominal"] = ["actuator", "baseline_hf"]

    e = _nyquist(m)
    assert e.path == "plant.nominal" and "'baseline_hf'" in e.message and "13000 Hz" in e.message


def test_peak_above_nyquist():
    e = _nyquist(
        lambda d: d["weight"].update(peaks=[{"freq_hz": 7000.0, "zeta": 0.05, "depth_db": -20.0}])
    )
    assert e.path == "weight.peaks[0].freq"


def test_plant_modes_above_nyquist_are_a_note_not_an_error():
    from dobgen.spec.parse import sampling_notes

    notes = sampling_notes(
        parse_spec(base())
    )  # the paper's HDD: 8.5 and 13 kHz modes, Nyquist 5.34 kHz
    assert len(notes) == 1 and "8500, 13000 Hz" in notes[0] and "aliased" in notes[0]


# --- sizes: a 124th-order plant is refused at once ------------------------


def test_high_order_plant_is_refused_up_front():
    import time

    d = base()
    d["plant"]["sections"] += [
        {"name": f"m{k}", "kind": "poles2", "freq_hz": 20000.0 + 100 * k, "zeta": 0.2}
        for k in range(59)
    ]  # 6 + 118 = 124 states
    t = time.perf_counter()
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    assert time.perf_counter() - t < 5.0  # not a timing benchmark: 25 minutes would hang the suite
    assert (
        e.value.path == "plant.sections"
        and "order 124" in e.value.message
        and "at most" in e.value.message
    )
    assert "n^6" in e.value.message  # the reason is stated


def test_high_order_state_space_nominal_is_refused():
    n = 14
    A = [[-1.0 if i == j else (1.0 if j == i + 1 else 0.0) for j in range(n)] for i in range(n)]
    ss = {"A": A, "B": [[0.0]] * (n - 1) + [[1.0]], "C": [[1.0] + [0.0] * (n - 1)]}
    d = base()
    d["plant"] = {"state_space": ss, "nominal_state_space": ss}
    d["outer_loop"] = {
        "method": "poles",
        "controller_poles": [{"freq_hz": 100.0 * (k + 1)} for k in range(n)],
        "estimator_poles": [{"freq_hz": 300.0 * (k + 1)} for k in range(n)],
    }
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    assert e.value.path == "plant.nominal_state_space" and "order 14; at most 12" in e.value.message


# --- poles of any order ---------------------------------------------------


def test_pole_lists_count_orders_and_accept_real_poles():
    from dobgen.spec.parse import PolePair, RealPole

    d = base()
    d["outer_loop"] = {
        "method": "poles",
        "controller_poles": [{"freq_hz": 600.0}, {"real_rad_s": -5000.0}],
        "estimator_poles": [{"freq_hz": 2500.0, "zeta": 0.7}],
    }
    ol = parse_spec(d).outer_loop
    assert ol.controller_poles == (RealPole(2 * 3.141592653589793 * 600.0), RealPole(5000.0))
    assert ol.estimator_poles[0] == PolePair(2 * 3.141592653589793 * 2500.0, 0.7)
    d["outer_loop"]["controller_poles"] = [{"freq_hz": 600.0}]
    with pytest.raises(SpecError, match="has order 2, these poles add up to order 1"):
        parse_spec(d)
    d["outer_loop"]["controller_poles"] = [{"real_rad_s": 5.0}, {"freq_hz": 1.0}]
    with pytest.raises(SpecError, match="must be stable"):
        parse_spec(d)


@pytest.mark.parametrize(
    "mutate, path, words",
    [
        (
            lambda d: d["plant"]["sections"][0].update(gain=1e300),
            "plant.sections[0]",
            "coefficients overflow",
        ),
        (
            lambda d: d["plant"]["sections"][1].update(freq_hz=1e-300),
            "plant.sections[1]",
            "underflows to 0",
        ),
        (
            lambda d: d["plant"]["sections"][2].update(zero_freq_hz=1e-300),
            "plant.sections[2].zero_freq",
            "underflows",
        ),
        (lambda d: d["weight"]["base"].update(upper_db=1e300), "weight.base.upper_db", "<= 300.0"),
    ],
)
def test_overflowing_numbers_are_spec_errors(mutate, path, words):
    """Every value of the examples mutated to extremes: each is a SpecError, not a crash."""
    d = base()
    mutate(d)
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    assert e.value.path == path and words in e.value.message


def test_plant_that_cannot_be_realized_is_a_design_error():
    from dobgen.errors import DesignError
    from dobgen.plant.build import build_plant

    d = tomllib.loads((ROOT / "tests" / "specs" / "dcmotor_targets.toml").read_text())
    d["plant"]["sections"][1]["num"] = [1e30]
    with pytest.raises(DesignError, match="cannot be realized numerically"):
        build_plant(parse_spec(d))


def test_one_state_state_space_nominal_parses_with_targets():
    """A first-order state-space nominal: no "needs a 2nd-order nominal" circle."""
    d = base()
    d["plant"] = {
        "state_space": {
            "A": [[-20.0, 1.0], [0.0, -12566.37]],
            "B": [[0.0], [12566.37]],
            "C": [[1000.0, 0.0]],
        },
        "nominal_state_space": {"A": [[-20.0]], "B": [[1.0]], "C": [[1000.0]]},
    }
    d["outer_loop"] = {"method": "targets", "crossover_hz": 100.0, "phase_margin_deg": 75.0}
    d["weight"]["base"]["bandwidth_hz"] = 20.0
    sp = parse_spec(d)
    assert sp.outer_loop.nominal_order == 1 and sp.outer_loop.gain_margin_db is None


def test_every_table_error_is_reported_in_one_pass():
    """Five mistakes in five tables: one SpecError naming all five, the first as before."""
    d = base()
    d["name"] = "Bad Name"
    d["plant"]["sections"][1]["zeta"] = "x"
    d["weight"]["base"]["lower_db"] = 300.0
    d["synthesis"]["solver"] = "MOSEK9"
    d["colour"] = "red"
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    paths = [p for p, _ in e.value.errors]
    assert paths == [
        "name",
        "plant.sections[1].zeta",
        "weight.base.lower_db",
        "synthesis.solver",
        "colour",
    ]
    assert e.value.path == "name" and "C identifier" in e.value.message
    text = str(e.value)
    assert text.startswith("5 spec errors:") and all(f"at {p}:" in text for p in paths)
    with pytest.raises(SpecError) as e:  # an empty spec: every required key at once
        parse_spec({})
    assert [p for p, _ in e.value.errors] == [
        "name",
        "sample_rate_hz",
        "plant",
        "outer_loop",
        "weight",
    ]


def test_one_error_keeps_its_single_line_message():
    d = base()
    d["synthesis"]["solver"] = "MOSEK9"
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    assert str(e.value) == (
        "spec error at synthesis.solver: got 'MOSEK9'; valid choices: CLARABEL, SCS"
    )
    assert e.value.errors == [(e.value.path, e.value.message)]


def _specs():
    from dobgen.errors import DobgenError
    from dobgen.spec.parse import load_spec

    out = []
    for p in sorted(EXAMPLES.glob("*.toml")) + sorted((ROOT / "tests" / "specs").glob("*.toml")):
        try:
            load_spec(p)
        except DobgenError:  # another tool's format (the multi-actuator examples)
            continue
        out.append(p)
    return out


def test_json_schema_accepts_every_spec_and_knows_every_key_the_parser_reads(monkeypatch):
    """The shipped JSON Schema validates every spec the parser accepts, refuses an unknown key,
    and lists every key the parser reads (recorded while parsing them all)."""
    import re

    import jsonschema

    from dobgen.spec import reader
    from dobgen.spec.json_schema import spec_schema
    from dobgen.spec.parse import load_spec

    schema = spec_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    check = jsonschema.Draft202012Validator(schema)
    read: dict[str, set] = {}
    finish = reader.Table.finish

    def record(self):
        read.setdefault(re.sub(r"\[\d+\]", "[]", self.path), set()).update(self.used)
        return finish(self)

    monkeypatch.setattr(reader.Table, "finish", record)
    specs = _specs()
    assert len(specs) >= 10
    for p in specs:
        load_spec(p)
        errors = [e.message for e in check.iter_errors(tomllib.loads(p.read_text()))]
        assert not errors, (p.name, errors)

    def node(path):
        n = schema
        for part in path.split(".") if path else []:
            many = part.endswith("[]")
            n = n["properties"][part.removesuffix("[]")]
            if many:
                n = n["items"]
        return n

    assert len(read) > 15
    for path, keys in read.items():
        assert keys <= set(node(path)["properties"]), (path, keys - set(node(path)["properties"]))
    bad = tomllib.loads((EXAMPLES / "hdd.toml").read_text())
    bad["weight"]["base"]["colour"] = "red"
    assert any("colour" in e.message for e in check.iter_errors(bad))


def test_cli_schema_prints_the_schema():
    import json

    from dobgen.spec.json_schema import spec_schema

    r = subprocess.run(
        [sys.executable, "-m", "dobgen.cli", "schema"], capture_output=True, text=True, timeout=60
    )
    assert r.returncode == 0 and json.loads(r.stdout) == spec_schema()


def test_a_biproper_plant_or_nominal_is_a_spec_error():
    """Eq. 16 needs D = 0: a plant or nominal model without roll-off is refused at load."""
    d = base()
    d["plant"]["sections"][0] = {
        "name": "actuator",
        "kind": "tf",
        "num": [1, 2, 3],
        "den": [1, 2, 4],
    }
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    assert e.value.path == "plant.nominal" and "relative degree 0" in e.value.message
    d = tomllib.loads((ROOT / "tests" / "specs" / "dcmotor_targets.toml").read_text())
    d["plant"] = {
        "state_space": {"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.5]]},
        "nominal_state_space": {"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]]},
    }
    with pytest.raises(SpecError) as e:
        parse_spec(d)
    assert e.value.path == "plant.state_space.D"
