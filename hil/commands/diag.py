"""``hil diag``: a UDS tester (udsoncan on ISO-TP) for the ECU a diagnostic description names, on
any bus the rig opens: the emulated brake ECU of a run, ``hil brake-ecu --serve``, or a real ECU
on ``can0``. Exit 0 when the ECU answered, 1 when it did not (no answer within the tester's wait or P2*, a negative
response), 2 on bad input."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hil.bus.transport import open_bus, parse_bus_spec
from hil.commands._args import add_bus_argument, private_netns
from hil.errors import ConfigError

DEFAULT_MASK = 0x0F  # testFailed, this cycle, pending or confirmed: a DTC with something to say
SESSIONS = {"default": 0x01, "extended": 0x03}


def add_subparser(sub, common) -> None:
    p = sub.add_parser(
        "diag",
        parents=[common],
        help="read and clear an ECU's DTCs and read its data identifiers over UDS",
        description="A UDS tester (ISO 14229-1 on ISO-TP) for the ECU of --diag's description (default: "
        "the emulated brake ECU's, dbc/aog_diag.toml): 'dtc' lists its DTCs with their status bits and "
        "snapshots, 'clear' clears them, 'read' reads data identifiers, 'session' changes the diagnostic "
        "session. A table on stdout, or JSON with --json. Exit 0 when the ECU answered, 1 when it did not "
        "(no answer within the tester's wait or P2*, a negative response, named), 2 on bad input. On udp_multicast it "
        "runs inside a private network namespace: start it in the namespace the ECU's bus is in.",
    )
    add_bus_argument(p, help="the bus the ECU is on")
    p.add_argument("--diag", type=Path, default=None, metavar="FILE", help="the diagnostic description (default: dbc/aog_diag.toml)")
    p.add_argument("--json", action="store_true", help="JSON on stdout instead of the table")
    what = p.add_subparsers(dest="diag_command", metavar="{dtc,clear,read,session}", required=True)
    d = what.add_parser("dtc", help="the DTCs whose status matches --mask, with their snapshots")
    d.add_argument("--mask", default=f"{DEFAULT_MASK:#04x}",
                   help=f"status mask, e.g. 0x08 confirmed only, 0xFF every DTC (default: {DEFAULT_MASK:#04x})")
    c = what.add_parser("clear", help="ClearDiagnosticInformation: every DTC, or --dtc's")
    c.add_argument("--dtc", default=None, metavar="CODE", help="one DTC, e.g. C1012 (default: all)")
    r = what.add_parser("read", help="ReadDataByIdentifier: DIDs by name or number")
    r.add_argument("dids", nargs="+", metavar="DID", help="part_number, software_version, ecu_mode, counters, or 0xF187...")
    s = what.add_parser("session", help="DiagnosticSessionControl")
    s.add_argument("session", choices=tuple(SESSIONS))
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hil.diag.client import DiagError, Tester
    from hil.diag.description import dtc_number, load_description

    desc = load_description(args.diag)  # every input judged before a namespace or a socket
    mask = _mask(args.mask) if args.diag_command == "dtc" else None
    group = 0xFFFFFF
    if args.diag_command == "clear" and args.dtc:
        try:
            group = dtc_number(args.dtc)
        except ValueError as exc:
            raise ConfigError("--dtc", "dtc", str(exc).split(", got")[0], args.dtc) from None
    spec = parse_bus_spec(args.bus)
    if spec.interface == "udp_multicast" and (code := private_netns(args)) is not None:
        return code
    with open_bus(spec) as bus, Tester(bus, desc) as t:
        try:
            out = _ask(t, args, mask, group)
        except DiagError as exc:
            print(f"hil diag: {exc}", file=sys.stderr, flush=True)
            return 1
    if t.slowest_s > desc.p2_s * 1.5 and args.diag_command != "clear":  # a clear may take P2* (a pending answer first)
        print(f"hil diag: the ECU's slowest answer took {t.slowest_s * 1e3:.0f} ms, over its P2 {desc.p2_s * 1e3:g} ms "
              "(taken: the tester waits up to P2_client, hil.diag.client)", file=sys.stderr, flush=True)  # fmt: skip
    print(json.dumps(out, indent=2) if args.json else _table(args.diag_command, out), flush=True)
    return 0


def _ask(t, args, mask, group):
    if args.diag_command == "dtc":
        return {"mask": f"{mask:#04x}", "dtcs": t.dtcs(mask)}
    if args.diag_command == "clear":
        t.clear(group)
        return {"cleared": "all" if group == 0xFFFFFF else args.dtc}
    if args.diag_command == "read":
        return t.read(args.dids)
    return t.session(SESSIONS[args.session])


def _mask(text: str) -> int:
    try:
        value = int(text, 0)
    except ValueError:
        value = -1
    if not 0 < value <= 0xFF:
        raise ConfigError("--mask", "mask", "a status mask, 0x01-0xFF", text)
    return value


def _table(command: str, out: dict) -> str:
    if command != "dtc":
        return "\n".join(f"{k:18s} {v}" for k, v in out.items())
    rows = [f"{'DTC':6s} {'number':7s} {'status':6s} {'bits':60s} snapshot", "-" * 110]
    for d in out["dtcs"]:
        s = d.get("snapshot")
        snap = "-" if not s else (f"t {s['t_s']:.3f} s, {s['speed_mps']:.2f} m/s, cmd {s['cmd_left_Nm']:.0f}/{s['cmd_right_Nm']:.0f} N m, "
                                  f"applied {s['applied_left_Nm']:.0f}/{s['applied_right_Nm']:.0f} N m")  # fmt: skip
        rows.append(f"{d['code']:6s} {d['number']:7s} {d['status']:#06x} {', '.join(d['bits']):60s} {snap}")
    rows.append(f"{len(out['dtcs'])} DTC(s) with status & {out['mask']}")
    return "\n".join(rows)
