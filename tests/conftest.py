import warnings
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

warnings.filterwarnings("ignore", category=RuntimeWarning)


@pytest.fixture(scope="session")
def hdd_spec():
    from dobgen.spec import load_spec
    return load_spec(EXAMPLES / "hdd.toml")


@pytest.fixture(scope="session")
def hdd_design(hdd_spec):
    from dobgen.design import design
    return design(hdd_spec)


def _design(name):
    from dobgen.design import design
    from dobgen.spec import load_spec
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
