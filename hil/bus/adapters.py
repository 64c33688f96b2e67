"""Any CAN adapter python-can knows, and python-can's own configuration.

Spec forms, besides the rig's own (``hil.bus.transport``)::

    INTERFACE:CHANNEL[,key=value...]   e.g. pcan:PCAN_USBBUS1,bitrate=500000, kvaser:0,
                                       slcan:/dev/ttyACM0,bitrate=500000, socketcan:can0,bitrate=500000
    context:NAME                       the [NAME] section of python-can's configuration file
                                       (~/can.conf, /etc/can.conf, ~/.can, ~/.canrc)

and ``auto`` takes python-can's configuration first: ``CAN_INTERFACE``, ``CAN_CHANNEL``,
``CAN_BITRATE`` (and ``CAN_CONFIG``, a JSON object of more keys) from the environment, or the file's
``[default]`` section.
Keys other than interface and channel go to ``can.Bus`` as keyword arguments (bitrate, fd,
data_bitrate, app_name, serial, ...), typed as python-can's own CLI types them. A resolved spec is
what child processes get, so every node opens the same bus whatever its environment.
"""

from __future__ import annotations

import os
from typing import Any

import can
from can.util import cast_from_string

from hil.errors import BusError, ConfigError

# what to install when python-can cannot load an interface's driver
DRIVERS = {
    "pcan": "PEAK's PCAN-Basic library (libpcanbasic on Linux, PCANBasic.dll on Windows)",
    "kvaser": "Kvaser CANlib (libcanlib.so from Kvaser's linuxcan, or the Windows driver)",
    "vector": "Vector's XL Driver Library (vxlapi, Windows only)",
    "ixxat": "the IXXAT VCI driver (Windows) or libixxat (Linux)",
    "slcan": "pyserial (pip install 'python-can[serial]')",
    "serial": "pyserial (pip install 'python-can[serial]')",
    "seeedstudio": "pyserial (pip install 'python-can[serial]')",
    "robotell": "pyserial (pip install 'python-can[serial]')",
    "gs_usb": "gs_usb and pyusb (pip install 'python-can[gs-usb]')",
    "canalystii": "canalystii (pip install 'python-can[canalystii]')",
    "neovi": "python-ics (pip install 'python-can[neovi]')",
    "nixnet": "NI-XNET and nixnet (pip install 'python-can[nixnet]')",
    "cantact": "cantact (pip install 'python-can[cantact]')",
    "etas": "ETAS' BOA library (Windows)",
    "systec": "SYS TEC's USB-CANmodul driver (Windows)",
    "usb2can": "8devices' usb2can driver (Windows) and pywin32",
}
_BOOL_KEYS = ("fd", "receive_own_messages", "single_handle")
_INT_KEYS = ("bitrate", "data_bitrate")


def options_from(items: dict[str, Any], source: str, key: str) -> tuple[tuple[str, Any], ...]:
    """Bus keyword arguments, typed and sorted (so a spec's text is one text)."""
    out = {}
    for k, v in items.items():
        if k in ("interface", "channel", "context") or v is None:
            continue
        if k in _INT_KEYS:
            try:
                v = int(v)
            except (TypeError, ValueError):
                raise ConfigError(source, key, f"{k}=an integer in bit/s", f"{k}={v}") from None
            if v <= 0:
                raise ConfigError(source, key, f"{k}=a positive bitrate in bit/s", f"{k}={v}")
        elif k in _BOOL_KEYS and isinstance(v, str):
            if v.lower() not in ("true", "false", "1", "0"):
                raise ConfigError(source, key, f"{k}=true or false", f"{k}={v}")
            v = v.lower() in ("true", "1")
        elif isinstance(v, str):
            v = cast_from_string(v)
        out[k] = v
    return tuple(sorted(out.items()))


def parse_options(text: str, source: str, key: str, spec_text: str) -> tuple[tuple[str, Any], ...]:
    items = {}
    for part in (p for p in text.split(",") if p):
        k, eq, v = part.partition("=")
        if not eq or not k.isidentifier():
            raise ConfigError(source, key, "INTERFACE:CHANNEL,key=value,... (e.g. pcan:PCAN_USBBUS1,bitrate=500000)", spec_text)
        items[k] = v
    return options_from(items, source, key)


def from_config(context: str | None, source: str, key: str, spec_text: str) -> tuple[str, str, tuple] | None:
    """(interface, channel, options) from python-can's environment and files; None when they name
    no interface (``context`` None: the environment and the [default] section)."""
    if context is None and not os.environ.get("CAN_INTERFACE") and not os.environ.get("CAN_CONFIG") and not _config_file():
        return None
    try:
        config = dict(can.util.load_config(context=context))
    except can.CanInterfaceNotImplementedError:
        if context is None:
            return None
        raise ConfigError(source, key, f"a section [{context}] naming an interface in python-can's configuration "
                          f"({', '.join(can.util.CONFIG_FILES)}) or CAN_INTERFACE_{context}", spec_text) from None  # fmt: skip
    except (ValueError, can.CanError) as exc:
        raise ConfigError(source, key, "python-can configuration it can read", f"{spec_text} ({exc})") from None
    interface, channel = config.get("interface"), config.get("channel")
    if not interface or channel is None:
        if context is None:
            return None
        raise ConfigError(source, key, f"interface and channel in the [{context}] section of python-can's configuration",
                          spec_text)  # fmt: skip
    return str(interface), str(channel), options_from(config, source, key)


def _config_file() -> str | None:
    return next((p for p in can.util.CONFIG_FILES if os.path.isfile(os.path.expanduser(p))), None)


def open_adapter(interface: str, channel: str, options: dict, filters) -> can.BusABC:
    """``can.Bus`` for any python-can interface. Any failure is one BusError line naming the bus and,
    where a driver or library is what is missing, what to install; python-can's own import-time
    warnings about that are held back (the line says it)."""
    import logging

    said = logging.getLogger("can")
    level = said.level
    said.setLevel(logging.ERROR)
    try:
        return can.Bus(interface=interface, channel=channel, can_filters=filters, **options)
    except Exception as exc:  # noqa: BLE001 - drivers fail in every way (NameError in python-can's kvaser without canlib)
        need = DRIVERS.get(interface, f"the driver python-can's {interface} interface needs")
        missing = isinstance(exc, (ImportError, NameError, can.CanInterfaceNotImplementedError)) or any(
            w in str(exc).lower() for w in ("library", "not found", "not installed", "unavailable", "no module"))
        hint = f"; the {interface} interface needs {need}" if missing else ""
        raise BusError(f"{interface}:{channel}: could not open the bus: {type(exc).__name__}: {exc}{hint}") from exc
    finally:
        said.setLevel(level)


def dbc_bitrate(dbc, attribute: str = "Baudrate") -> int | None:
    """The DBC's ``BA_ "Baudrate"`` (bit/s; "BaudrateCANFD": the FD data phase's), if it states one."""
    import cantools

    db = dbc if isinstance(dbc, cantools.database.can.Database) else cantools.database.load_file(str(dbc))
    attr = (getattr(db, "dbc", None) and db.dbc.attributes or {}).get(attribute)
    return None if attr is None else int(attr.value)


def fd_spec(spec, codec, source: str = "--bus"):
    """``spec`` opened for CAN FD where the codec carries an FD message (python-can's ``fd``
    option; a classical socket would never see those frames), checked against the supplier
    DBC's "BaudrateCANFD" where the spec gives a data bitrate. One line, exit 2, for a spec that
    says ``fd=false`` to such a codec."""
    if not codec.carries_fd:
        return spec
    options = dict(spec.options)
    fd_names = [n for n in codec.message_names() if codec.frame_format(n).startswith("CAN FD")]
    if options.get("fd") is False:
        raise ConfigError(source, "fd", f"fd=true: {', '.join(fd_names)} are CAN FD in {codec.where(fd_names[0])[0]}", str(spec))
    data_rate = options.get("data_bitrate")
    if data_rate is not None and codec.signal_map is not None:
        want = dbc_bitrate(codec.signal_map.dbc, "BaudrateCANFD")
        if want is not None and int(data_rate) != want:
            raise ConfigError(source, "data_bitrate", f"the DBC's data bitrate, {want} bit/s ({codec.signal_map.dbc}: BA_ "
                              "\"BaudrateCANFD\")", f"{data_rate} bit/s")  # fmt: skip
    return type(spec)(spec.interface, spec.channel, tuple(sorted({**options, "fd": True}.items())))


def check_bitrate(spec, dbc, source: str = "--bus") -> None:
    """A bus opened at another bitrate than its DBC's is refused before anything opens."""
    asked = dict(spec.options).get("bitrate")
    if asked is None:
        return
    want = dbc_bitrate(dbc)
    if want is not None and int(asked) != want:
        raise ConfigError(source, "bitrate", f"the DBC's bitrate, {want} bit/s ({dbc}: BA_ \"Baudrate\")", f"{asked} bit/s")
