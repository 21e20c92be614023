import numpy as np

from dobgen.hinf.weights import build_weight
from dobgen.lti import siso
from dobgen.spec.parse import PeakSpec, WeightSpec


def _db(x):
    return 20 * np.log10(abs(x))


def test_paper_w_base_is_minus_14_db_at_1hz(hdd_spec):
    W = build_weight(hdd_spec.weight)
    assert abs(_db(1 / siso(W, np.array([2 * np.pi * 1.0]))[0]) - (-14.0)) < 0.05
    # and tends to M = 0 dB at high frequency
    assert abs(_db(1 / siso(W, np.array([2 * np.pi * 1e6]))[0])) < 0.01


def test_w_base_independent_formula():
    ws = WeightSpec(upper_db=6.0, lower_db=-20.0, bandwidth_rad_s=300.0, order=2)
    W = build_weight(ws)
    M, A, wb, n = 10**0.3, 10**-1.0, 300.0, 2
    for w in (1.0, 100.0, 300.0, 3000.0):
        s = 1j * w
        ref = ((s / M ** (1 / n) + wb) / (s + wb * A ** (1 / n))) ** n
        assert abs(siso(W, np.array([w]))[0] - ref) < 1e-9 * abs(ref)


def test_w_peak_depth_at_its_frequency():
    peaks = (PeakSpec(2 * np.pi * 50, 0.1, -20.0), PeakSpec(2 * np.pi * 400, 0.05, -12.0))
    ws = WeightSpec(upper_db=0.0, lower_db=-1e-9, bandwidth_rad_s=1.0, order=1, peaks=peaks)
    W = build_weight(ws)
    for p in peaks:
        got = _db(1 / siso(W, np.array([p.w_rad_s]))[0])
        assert abs(got - p.depth_db) < 0.01
    # far from the peaks the weight is ~1
    assert abs(_db(siso(W, np.array([2 * np.pi * 1e5]))[0])) < 0.05
