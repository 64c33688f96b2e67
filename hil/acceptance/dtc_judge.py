"""DTC predicates (hil.config.dtc_rule) judged on a run's ``dtcs.json``: what the launcher's tester
read from the brake ECU over UDS at the end of the run (``hil run --diag``), and the run's bus.log
for the timed ones.

A timed predicate puts the DTC's confirmation on the bus's clock: its snapshot's time is the
ECU's run time, from the first WHEEL_SPEEDS frame it took, so the confirmation lies that long
after the first WHEEL_SPEEDS frame of bus.log (the ECU takes a frame within a poll of the
recorder's: a few ms, which the predicate's limit is far above).
"""

from __future__ import annotations

import json
from pathlib import Path

from hil.acceptance.judge import Judged, _trigger

CONFIRMED = 0x08
SOMETHING_TO_SAY = 0x0F  # testFailed, this cycle, pending, confirmed


def judge_dtcs(rules: tuple, read_path: Path, frames: list | None, codec) -> list[Judged]:
    if not Path(read_path).exists():
        return [Judged(r.text, False, None, True, "", why=f"no {Path(read_path).name}: the run read no DTCs") for r in rules]
    read = json.loads(Path(read_path).read_text())
    if read.get("error"):
        return [Judged(r.text, False, None, True, "", why=f"the ECU's DTCs could not be read: {read['error']}") for r in rules]
    dtcs = {d["code"]: d for d in read.get("dtcs", [])}
    confirmed = sorted(c for c, d in dtcs.items() if d["status"] & CONFIRMED)
    out = []
    for r in rules:
        if r.kind == "none":
            extra = [c for c in confirmed if c not in r.codes]
            out.append(Judged(r.text, not extra, len(extra), 0, "DTCs", quantity="DTCs confirmed" + (f" but {', '.join(r.codes)}" if r.codes else ""),
                              op="==", why="" if not extra else f"confirmed: {', '.join(extra)}"))  # fmt: skip
        elif r.kind == "cleared":
            after = read.get("after_clear")
            if after is None:
                out.append(Judged(r.text, False, None, True, "", why="the run did not clear its DTCs (hil run --diag read-clear)"))
                continue
            left = [d["code"] for d in after if d["status"] & SOMETHING_TO_SAY]
            out.append(Judged(r.text, not left, len(left), 0, "DTCs", quantity="DTCs with a status after the clear", op="==",
                              why="" if not left else f"still there after the clear: {', '.join(left)}"))  # fmt: skip
        else:
            out.append(_confirmed(r, dtcs.get(r.codes[0]), frames, codec))
    return out


def _confirmed(r, d: dict | None, frames: list | None, codec) -> Judged:
    code = r.codes[0]
    if d is None or not d["status"] & CONFIRMED:
        said = "not reported" if d is None else f"status {d['status']:#04x} ({', '.join(d['bits']) or 'no bit'})"
        return Judged(r.text, False, False, True, "", quantity=f"{code} confirmed", op="==", why=f"{code} not confirmed: {said}")
    if r.trigger is None:
        return Judged(r.text, True, True, True, "", quantity=f"{code} confirmed", op="==")
    shown = {"quantity": f"{code} confirmed after {r.trigger.text}", "op": "<=", "unit": r.unit}
    limit = round(r.limit_s * r.scale, 9)
    snap = d.get("snapshot")
    if not snap or not frames:
        return Judged(r.text, False, None, limit, why=f"{code} has no snapshot to time it by" if not snap else "no bus.log frames", **shown)
    sound = [(f.timestamp, dec) for f, dec in ((f, codec.decode(f)) for f in frames) if dec.ok]
    t0, why = _trigger(r.trigger, sound, codec, frames[-1].timestamp)
    if t0 is None:
        return Judged(r.text, False, None, limit, why=why, **shown)
    first = next((t for t, dec in sound if dec.name == "WHEEL_SPEEDS"), None)
    at = first + snap["t_s"]
    took = round((at - t0) * r.scale, 3)
    if took < 0:
        return Judged(r.text, False, took, limit, why=f"{code} was confirmed {-took:g} {r.unit} before {r.trigger.text}", **shown)
    return Judged(r.text, took <= limit, took, limit, **shown)
