"""The tester: udsoncan's client on can-isotp's stack, on any bus the rig opens, for the ECU the
diagnostic description names (the emulated brake ECU, or a real one on ``can0``).

Every failure is one ``DiagError`` line: no answer within the tester's wait (or P2* after a
response pending), a negative response by its code and name, an answer that is not one.

The wait is ISO 14229-2's P2_client_max, not the ECU's P2: the ECU's P2 (P2_server_max) plus
what the bus and the host add (its delta P2). ``P2_CLIENT_S`` is udsoncan's default for it,
1 s. An answer later than the ECU's P2 is taken, and how late the slowest was is said
(``slowest_answer_ms``): a slow ECU is a finding, and a host that ran the tester late (the vcan
tier's emulated CPU, given only the host's idle CPU, missed 75 ms twice) must not
turn a read into "no answer".
"""

from __future__ import annotations

import time

import can

from hil.diag.description import Description, dtc_code
from hil.diag.dtc import status_names
from hil.diag.server import NRC, SNAPSHOT_DIDS, SNAPSHOT_RECORD, parse_snapshot
from hil.errors import HilError

P2_CLIENT_S = 1.0  # udsoncan.configs.default_client_config["p2_timeout"]
SERVICE_NAMES = {0x10: "DiagnosticSessionControl", 0x11: "ECUReset", 0x14: "ClearDiagnosticInformation",
                 0x19: "ReadDTCInformation", 0x22: "ReadDataByIdentifier", 0x3E: "TesterPresent"}  # fmt: skip


class DiagError(HilError):
    """The ECU did not give the answer asked for: ``exit_code`` 1 (it is the ECU's word, not bad input)."""

    exit_code = 1


class Tester:
    """``with Tester(bus, desc) as t: t.dtcs(0x08)``: one tester on ``bus`` for the ECU of ``desc``."""

    def __init__(self, bus: can.BusABC, desc: Description):
        self.bus, self.desc = bus, desc
        self._client = self._stack = None
        self.retries = 0  # requests asked again after no answer within the wait
        self.slowest_s = 0.0  # the longest a request took to its final answer (a pending answer between)

    def __enter__(self) -> Tester:
        import isotp
        import udsoncan
        from udsoncan.client import Client
        from udsoncan.connections import PythonIsoTpConnection

        d = self.desc
        addr = isotp.Address(isotp.AddressingMode.Normal_11bits, txid=d.request_id, rxid=d.response_id)
        self._stack = isotp.CanStack(self.bus, address=addr, params={"tx_padding": d.padding, "tx_data_min_length": 8,
                                                                      "stmin": 0, "blocksize": 0})  # fmt: skip
        config = dict(udsoncan.configs.default_client_config)
        codecs = {did.id: _codec(did.name, d) for did in d.dids}
        codecs.update({SNAPSHOT_DIDS[0]: ">H", SNAPSHOT_DIDS[1]: ">HH", SNAPSHOT_DIDS[2]: ">HH", SNAPSHOT_DIDS[3]: ">I"})
        # P2 and P2* from the description, and a whole request may take P2* besides its transfer
        config.update(p2_timeout=self.wait_s, p2_star_timeout=d.p2_star_s * 1.5, request_timeout=d.p2_star_s * 2 + 2 * self.wait_s,
                      data_identifiers=codecs, dtc_snapshot_did_size=2)  # fmt: skip
        self._client = Client(PythonIsoTpConnection(self._stack), config=config)
        self._client.open()
        return self

    @property
    def wait_s(self) -> float:
        """How long the tester waits for an answer (P2_client_max): never less than 1.5 x the ECU's P2."""
        return max(P2_CLIENT_S, self.desc.p2_s * 1.5)

    def __exit__(self, *exc) -> None:
        if self._client is not None:
            self._client.close()

    def dtcs(self, mask: int = 0xFF, snapshots: bool = True) -> list[dict]:
        """Every DTC whose status has a bit of ``mask``: code, number, status, its bits' names, and
        its snapshot (None where it has none) when ``snapshots``."""
        resp = self._ask(0x19, lambda c: c.get_dtc_by_status_mask(mask))
        out = []
        for dtc in resp.service_data.dtcs:
            status = dtc.status.get_byte_as_int()
            row = {"code": dtc_code(dtc.id), "number": f"{dtc.id:06X}", "status": status, "bits": status_names(status)}
            if snapshots:
                row["snapshot"] = self.snapshot(dtc.id)
            out.append(row)
        return out

    def snapshot(self, number: int) -> dict | None:
        resp = self._ask(0x19, lambda c: c.get_dtc_snapshot_by_dtc_number(number, record_number=SNAPSHOT_RECORD))
        raw = bytes(resp.original_payload)
        # 59 04 DTC(3) status, then record number, count, and the record's DIDs and values
        return parse_snapshot(raw[8:]) if len(raw) > 8 else None

    def clear(self, group: int = 0xFFFFFF) -> None:
        self._ask(0x14, lambda c: c.clear_dtc(group))

    def read(self, names: list[str]) -> dict:
        by_name = {d.name: d.id for d in self.desc.dids}
        ids = []
        for n in names:
            if n in by_name:
                ids.append(by_name[n])
            else:
                try:
                    ids.append(int(n, 16) if n.lower().startswith("0x") else int(n))
                except ValueError:
                    raise DiagError(f"{n}: not a data identifier of {self.desc.source} ({', '.join(by_name)})") from None
        codecs = self._client.config["data_identifiers"]
        for i in ids:
            codecs.setdefault(i, _raw_codec())  # one the description does not list: asked all the same, the ECU has the word
        resp = self._ask(0x22, lambda c: c.read_data_by_identifier(ids))
        names_of = {v: k for k, v in by_name.items()}
        return {names_of.get(i, f"{i:#06x}"): _plain(v) for i, v in resp.service_data.values.items()}

    def session(self, number: int) -> dict:
        resp = self._ask(0x10, lambda c: c.change_session(number))
        return {"session": number, "p2_ms": resp.service_data.p2_server_max * 1e3 if resp.service_data.p2_server_max else None}

    def tester_present(self) -> None:
        self._ask(0x3E, lambda c: c.tester_present())

    def _ask(self, sid: int, call):
        from udsoncan import exceptions as ex

        name = SERVICE_NAMES.get(sid, f"{sid:#04x}")
        try:
            try:
                return self._timed(call)
            except ex.TimeoutException:
                # no answer within the wait: asked once more, as testers do (ISO 14229-2 lets the
                # client repeat a request); a late answer to the first is dropped with the receive queue
                self.retries += 1
                return self._timed(call)
        except ex.NegativeResponseException as e:
            code = e.response.code
            raise DiagError(f"{name}: negative response {code:#04x} {NRC.get(code, e.response.code_name)}") from None
        except ex.TimeoutException:
            raise DiagError(f"{name}: no answer from {self.desc.request_id:#05x} on the response id {self.desc.response_id:#05x} "
                            f"within {self.wait_s * 1e3:g} ms (its P2 {self.desc.p2_s * 1e3:g} ms; P2* {self.desc.p2_star_s * 1e3:g} ms "
                            "after a response pending), asked twice") from None
        except (ex.InvalidResponseException, ex.UnexpectedResponseException) as e:
            raise DiagError(f"{name}: an answer that is not one: {e}") from None


    def _timed(self, call):
        t0 = time.monotonic()
        out = call(self._client)
        self.slowest_s = max(self.slowest_s, time.monotonic() - t0)
        return out


def _codec(name: str, d: Description):
    import udsoncan

    if name == "part_number":
        return udsoncan.AsciiCodec(len(d.part_number))
    if name == "software_version":
        return udsoncan.AsciiCodec(len(d.software_version))
    if name == "ecu_mode":
        return ">BB"
    if name == "counters":
        return ">IIII"
    return _raw_codec()  # a DID the tester does not know the layout of: its bytes, as hex


def _raw_codec():
    """udsoncan's codec for a DID of unknown length: the rest of the response, as hex."""
    import udsoncan

    class Raw(udsoncan.DidCodec):
        def encode(self, *args):
            raise DiagError("writing a data identifier is not what hil diag does")

        def decode(self, payload: bytes) -> str:
            return bytes(payload).hex()

        def __len__(self):
            raise udsoncan.DidCodec.ReadAllRemainingData

    return Raw()


def _plain(v):
    return list(v) if isinstance(v, tuple) else v


def read_for_run(bus_spec: str, *, clear: bool = False, desc: Description | None = None) -> dict:
    """What ``hil run --diag`` writes as dtcs.json: every DTC (mask 0xFF) with its snapshot, and
    with ``clear`` the read after a ClearDiagnosticInformation; ``error`` where the ECU did not
    answer. Opens its own bus on ``bus_spec`` (this process is in the run's namespace)."""
    from hil.bus.transport import open_bus, parse_bus_spec
    from hil.diag.description import load_description

    desc = desc or load_description()
    doc: dict = {"read_by": "hil diag's tester (UDS on ISO-TP), at the run's end", "ecu": f"{desc.request_id:#05x}", "mask": "0xff",
                 "dtcs": [], "after_clear": None, "error": None, "slowest_answer_ms": None, "p2_ms": desc.p2_s * 1e3}  # fmt: skip
    try:
        with open_bus(parse_bus_spec(bus_spec)) as bus, Tester(bus, desc) as t:
            try:
                doc["dtcs"] = t.dtcs(0xFF)
                if clear:
                    t.clear()
                    doc["after_clear"] = t.dtcs(0xFF, snapshots=False)
            finally:
                doc["slowest_answer_ms"] = round(t.slowest_s * 1e3, 1)
    except (HilError, OSError) as exc:
        doc["error"] = str(exc)
    return doc
