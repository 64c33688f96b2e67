"""Controllers from outside the rig: what ``--controller`` names.

- a built-in name (``controllers.base.CONTROLLERS``: ``none``, ``pilot``, ``lqr``, ``mpc-paper``,
  ``mpc``);
- a name an installed package registers in the entry-point group ``aog_hil.controllers``
  (``template-pd = "my_pkg.law:PdLaw"`` in its ``pyproject.toml``);
- ``module:Class``, a module on the path (``my_pkg.law:PdLaw``);
- ``path/to/file.py:Class``, a file loaded as it is, nothing installed;
- ``SCHEME:REST``, where an installed package registers SCHEME in the entry-point group
  ``aog_hil.controller_schemes`` (a function ``(REST, key) -> ControllerSpec``): the rig's own
  is ``track:DIR``, the full-state tracker of the trajectory ``hil oracle`` wrote in DIR
  (``hil.oracle.tracking``, registered in ``pyproject.toml``; SIL only). So this module knows
  no such provider, and imports none of them.

A spec that does not give a controller is one ``ConfigError`` naming it and why (the module
does not import, no such class, not a controller, a constructor or ``step`` that cannot be
called as the contract says: docs/controllers.md), before anything runs. Each process resolves
the spec itself (the nodes get it on their command line), so a file path is made absolute here.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

from controllers.base import CONTROLLERS, ControllerContext, contract_problem, controller_class, make_controller
from controllers.guard import GuardedController, last_line
from hil.errors import ConfigError, Said

ENTRY_POINT_GROUP = "aog_hil.controllers"
SCHEME_GROUP = "aog_hil.controller_schemes"


@dataclass(frozen=True)
class ControllerSpec:
    spec: str  # what another process is given to resolve the same controller
    name: str  # what metrics, tables and recordings call it
    cls: type
    builtin: bool


def registered() -> dict[str, str]:
    """Every controller by name that needs no path: the built-ins, then the installed plugins
    (name -> where it comes from)."""
    out = {name: f"{module}:{cls}" for name, (module, cls) in CONTROLLERS.items()}
    for ep in _entry_points():
        out.setdefault(ep.name, ep.value)
    return out


def _entry_points():
    return metadata.entry_points(group=ENTRY_POINT_GROUP)


def resolve(spec, key: str = "--controller") -> ControllerSpec:
    """The controller ``spec`` names (or ``spec`` itself, a class, from Python); ConfigError
    (``key`` in its message) if it names none."""
    if isinstance(spec, type):
        return _checked(ControllerSpec(f"{spec.__module__}:{spec.__qualname__}", vars(spec).get("name") or spec.__name__,
                                       spec, False), key)  # fmt: skip
    spec = str(spec).strip()
    if spec in CONTROLLERS:
        return ControllerSpec(spec, spec, controller_class(spec), True)
    scheme, colon, rest = spec.partition(":")
    if colon and (provider := _schemes().get(scheme)) is not None:
        return provider.load()(rest, key)
    eps = {ep.name: ep for ep in _entry_points()}
    if spec in eps:
        try:
            cls = eps[spec].load()
        except Exception as exc:  # noqa: BLE001 - whatever the plugin's import raises
            raise ConfigError(key, "controller", f"the plugin {spec!r} ({eps[spec].value}) to import",
                              Said(last_line(exc))) from None  # fmt: skip
        return _checked(ControllerSpec(spec, spec, cls, False), key)
    where, sep, attr = spec.rpartition(":")
    if not sep or not where or not attr:
        names = ", ".join(registered())
        raise ConfigError(key, "controller", f"one of {names}, or module:Class, or path/to/file.py:Class", spec)
    if where.endswith(".py") or "/" in where or "\\" in where:
        path = Path(where).expanduser().resolve()
        module = _load_file(path, spec, key)
        spec = f"{path}:{attr}"
    else:
        try:
            module = importlib.import_module(where)
        except Exception as exc:  # noqa: BLE001
            raise ConfigError(key, "controller", f"an importable module {where!r}", Said(last_line(exc))) from None
    cls = getattr(module, attr, None)
    if cls is None:
        raise ConfigError(key, "controller", f"a class {attr!r} in {where}", Said(f"no such name in {where}"))
    return _checked(ControllerSpec(spec, vars(cls).get("name") or attr if isinstance(cls, type) else attr, cls, False), key)


def build_controller(spec: str, ctx: ControllerContext, key: str = "--controller", **options) -> GuardedController:
    """The controller ``spec`` names, built for ``ctx`` and behind the guard (controllers/guard.py).
    A plugin whose constructor raises is a ConfigError naming it; a built-in's is the rig's bug."""
    found = resolve(spec, key)
    try:
        inner = make_controller(found.cls, ctx, **options)
    except Exception as exc:  # noqa: BLE001
        if found.builtin:
            raise
        raise ConfigError(key, "controller", f"{found.spec} to build from the ControllerContext", Said(last_line(exc))) from None
    guarded = GuardedController(inner, ctx.aircraft.rudder.angle_limit_rad, ctx.aircraft.main_gear.max_brake_torque_Nm)
    guarded.name = found.name
    return guarded


def _schemes() -> dict:
    return {ep.name: ep for ep in metadata.entry_points(group=SCHEME_GROUP)}


def _load_file(path: Path, spec: str, key: str):
    if not path.is_file():
        raise ConfigError(key, "controller", f"an existing Python file {path}", Said(f"no such file ({spec})"))
    # one module name per file, so two plugins named law.py do not replace each other
    name = f"aog_hil_plugin_{path.stem}_{hashlib.sha1(str(path).encode()).hexdigest()[:8]}"
    if name in sys.modules:
        return sys.modules[name]
    loader = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(loader)
    sys.modules[name] = module
    try:
        loader.loader.exec_module(module)
    except Exception as exc:  # noqa: BLE001
        del sys.modules[name]
        raise ConfigError(key, "controller", f"{path} to import", Said(last_line(exc))) from None
    return module


def _checked(found: ControllerSpec, key: str) -> ControllerSpec:
    problem = contract_problem(found.cls)
    if problem:
        raise ConfigError(key, "controller", f"a controller class ({found.spec})", Said(problem))
    return found
