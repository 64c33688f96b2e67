"""The oracle's answer on the study's runway from 30 m/s, solved once for the tests that read it
(``test_oracle``, ``test_track``)."""

from __future__ import annotations

import pytest

from tests.conftest import hil, scenario_file

PAPER30 = {"initial.speed_mps": 30.0}  # the study's runway from 30 m/s: 1450 periods, about 30 s of IPOPT


@pytest.fixture(scope="session")
def paper30(tmp_path_factory):
    """The oracle's answer on PAPER30, solved once: (its folder, hil oracle's stdout, its scenario file)."""
    tmp = tmp_path_factory.mktemp("paper30")
    file = scenario_file(tmp, name="paper30", **PAPER30)
    p = hil("oracle", "--scenario", str(file), "--out", str(tmp / "oracle"), "--no-plot", ok=True, timeout=900)
    return tmp / "oracle", p.stdout, file
