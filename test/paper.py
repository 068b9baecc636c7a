"""The paper's figures the tests hold the code to: the first of docs/model.md's two readings (the
bond graph as the paper simulated it, which reproduces Table 3), at 150 Vpp and 75 V offset."""

import pytest

TABLE3_ROW1 = {
    "psa": {"pp_m": 20.01e-6, "offset_m": 10.005e-6, "sensitivity_m_per_v": 0.1334e-6},
    "apa": {"pp_m": 127.86e-6, "offset_m": 63.93e-6, "sensitivity_m_per_v": 0.8524e-6},
    "pha": {"pp_m": 10.104e-3, "offset_m": 5.052e-3, "sensitivity_m_per_v": 67.36e-6},
}


def assert_table3_row1(summary, rel=0.01):
    """A Table 3 summary (as ``table3`` and ``--json`` give it) of the paper's Fig. 2 drive:
    the drive and every stage's pp, offset and sensitivity within ``rel`` of docs/model.md."""
    assert summary["voltage"]["pp_v"] == pytest.approx(150.0, rel=rel)
    assert summary["voltage"]["offset_v"] == pytest.approx(75.0, rel=rel)
    for stage, expected in TABLE3_ROW1.items():
        for key, value in expected.items():
            assert summary["stages"][stage][key] == pytest.approx(value, rel=rel), (stage, key)
