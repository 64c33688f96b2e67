"""Writes tests/data/sil_golden.json: SIL metrics of every controller on the study's runways
and on three cases the study never ran. Generated once, from commit 83a3dd2 (the pure-Python
plant and controllers, before the compiled kernels); test_speed_equivalence.py holds later
code to it within the tolerance it states. Run from the repository root:
    .venv/bin/python tests/data/make_sil_golden.py
"""

from __future__ import annotations

import json
from pathlib import Path

from controllers.base import controller_names
from hil.campaign import parse_campaign
from hil.runs.campaign import TIMING_METRICS
from hil.runs.sil import run_sil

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


def main() -> None:
    out = {}
    for label, sc in scenarios():
        for name in controller_names():
            m = run_sil(sc, name).metrics
            out[f"{label}/{name}"] = {k: v for k, v in m.items() if k not in TIMING_METRICS}
            print(label, name, m["max_abs_lateral_m"], m["end_reason"], flush=True)
    Path(__file__).with_name("sil_golden.json").write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")


if __name__ == "__main__":
    main()
