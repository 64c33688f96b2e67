"""``hil sweep CAMPAIGN --oracle``: a campaign against the physical limit, as a user runs it (one
child process, a local dask cluster): one oracle case a point beside the controllers', each
controller row's verdict and gap in the tables, summary.md's section with the numbers the test
works out from the rows themselves, and a resume that solves nothing twice."""

from __future__ import annotations

import pandas as pd
import pytest

from tests.conftest import hil

pytestmark = pytest.mark.slow  # IPOPT solves of whole stops: tens of seconds each


CAMPAIGN = """
name = "limit"
base = "paper-0.9-0.3"
controllers = ["none", "mpc"]
[set]
"initial.speed_mps" = 15.0  # a short stop: the solve is what is tested, not its length
[grid]
"surface.mu_left,surface.mu_right" = [[0.9, 0.3], [0.05, 0.05]]
"""


def test_a_sweep_with_the_oracle_gives_each_point_a_verdict_and_each_controller_its_gap(tmp_path):
    file, out = tmp_path / "limit.toml", tmp_path / "out"
    file.write_text(CAMPAIGN)
    p = hil("sweep", str(file), "--oracle", "--dask", "local:1", "--out", str(out), ok=True, timeout=900)
    assert "6 cases (new): ran 6" in p.stdout, p.stdout
    rows = pd.read_parquet(out / "results.parquet")
    oracle = rows[rows.controller == "oracle"].set_index("surface.mu_right")
    # 0.9/0.3 at 2 m/s^2: even braking makes it, straight; ice cannot give 2 m/s^2: the bound decides, no solve
    assert oracle.loc[0.3, "oracle_verdict"] == "keepable" and oracle.loc[0.3, "max_abs_lateral_m"] < 0.01, oracle.loc[0.3].to_dict()
    assert oracle.loc[0.05, "oracle_verdict"] == "not_keepable" and oracle.loc[0.05, "oracle_status"].startswith("Deceleration_Bound")
    ctrl = rows[rows.controller != "oracle"]
    assert set(ctrl.oracle_verdict) == {"keepable", "not_keepable"}, ctrl.oracle_verdict.tolist()
    at = ctrl[ctrl["surface.mu_right"] == 0.3].set_index("controller")
    for name in ("none", "mpc"):
        want = at.loc[name, "max_abs_lateral_m"] - oracle.loc[0.3, "max_abs_lateral_m"]
        assert at.loc[name, "oracle_gap_m"] == pytest.approx(want, abs=1e-9), (name, at.loc[name, "oracle_gap_m"], want)
    assert ctrl[ctrl["surface.mu_right"] == 0.05].oracle_gap_m.isna().all(), "no gap where the oracle does not keep it"
    page = (out / "summary.md").read_text()
    section = page[page.index("## The envelope against the limit"):]
    assert "| `keepable` | 1 |" in section and "| `not_keepable` | 1 |" in section, section
    mpc_gap = at.loc["mpc", "oracle_gap_m"]
    assert f"| mpc | 1 | {mpc_gap:.3f} | {mpc_gap:.3f} | {mpc_gap:.3f} |" in section, section
    assert "`mpc` to the limit, over the 1 point the oracle keeps" in section and "Points no controller keeps" in section, section
    assert "| oracle |" not in page.split("## The envelope against the limit")[0], "the oracle is no controller in the ranking"
    # the same command again: every case, the oracle's too, is on disk
    q = hil("sweep", str(file), "--oracle", "--dask", "local:1", "--out", str(out), ok=True, timeout=300)
    assert "ran 0, reused 6" in q.stdout, q.stdout


def test_oracle_max_iter_without_oracle_or_below_one_is_one_line(tmp_path):
    for argv, key in ((["--oracle-max-iter", "5"], "--oracle-max-iter"), (["--oracle", "--oracle-max-iter", "0"], "--oracle-max-iter")):
        p = hil("sweep", "example", *argv, "--out", str(tmp_path / "o"), timeout=120)
        assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and key in p.stderr, p.stderr
        assert not (tmp_path / "o").exists()
