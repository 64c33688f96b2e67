"""The SIL references of tests/sil/test_speed_equivalence.py: metrics of every controller on the
study's runways and on three cases the study never ran.

- ``sil_golden.json``, generated once from commit 83a3dd2 (the pure-Python plant and
  controllers, before the compiled kernels): ``none`` and ``pilot`` are still held to it.
- ``sil_reference.json``: the laws that changed since (the rig's brakes deliver Mt*, ``lqr``
  looks 1 s ahead), written by ``--reference`` at the commit it names, so a change that moves
  ``lqr``, ``mpc-paper`` or ``mpc`` shows as a diff of this file.

Run from the repository root:
    .venv/bin/python tests/data/make_sil_golden.py              # sil_golden.json (history: do not)
    .venv/bin/python tests/data/make_sil_golden.py --reference  # sil_reference.json
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from controllers.base import controller_names
from hil.campaigns.grid import TIMING_METRICS
from hil.config.campaign import parse_campaign
from hil.sil.loop import run_sil

# base scenario + overrides, as a campaign's grid would give them
CASES = {
    "paper-0.9-0.3": {},
    "paper-0.9-0.7": {},
    "split-0.6-0.08-fast": {"surface.mu_left": 0.6, "surface.mu_right": 0.08, "initial.speed_mps": 68.0,
                            "braking.target_decel_mps2": 1.8},
    "crosswind-weathercock": {"wind.crosswind_mps": -8.0, "model.weathercock": True, "initial.heading_deg": 1.5},
    "offset-uniform-0.5": {"surface.mu_left": 0.5, "surface.mu_right": 0.5, "initial.lateral_offset_m": 4.0},
}


def scenarios():
    for label, overrides in CASES.items():
        base = label if label.startswith("paper") else "paper-0.9-0.3"
        camp = parse_campaign({"base": base, "controllers": ["none"], "set": overrides}, label)
        yield label, camp.cases[0].scenario


REFERENCE_LAWS = ("lqr", "mpc-paper", "mpc")


def main(reference: bool) -> None:
    out = {}
    for label, sc in scenarios():
        for name in REFERENCE_LAWS if reference else controller_names():
            m = run_sil(sc, name).metrics
            out[f"{label}/{name}"] = {k: v for k, v in m.items() if k not in TIMING_METRICS}
            print(label, name, m["max_abs_lateral_m"], m["end_reason"], flush=True)
    if reference:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
        doc = {"written_at": f"{commit} (uncommitted changes on top, if any, are the ones committed with this file)",
               "metrics": out}  # fmt: skip
        Path(__file__).with_name("sil_reference.json").write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    else:
        Path(__file__).with_name("sil_golden.json").write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main(reference="--reference" in sys.argv[1:])
