"""The controller contract and the registry of controllers by name."""

from __future__ import annotations

import importlib
import inspect
from dataclasses import dataclass
from typing import Callable, Protocol

from controllers.types import Command, Measurement
from plant.params import AircraftParams


@dataclass(frozen=True)
class ControllerContext:
    """What a controller is told once, at construction; tuning is never read in the loop."""

    aircraft: AircraftParams  # its design model
    mu_left: float  # adhesion of each side, assumed estimated (paper, Section 3.2)
    mu_right: float
    target_decel_mps2: float
    control_period_s: float
    min_decel_mps2: float = 0.0  # the policy: braking given up for direction down to this floor
    runway_width_m: float | None = None  # published for every runway; mpc keeps its main gears inside
    # True only against a wall clock: then a solver may stop on its own time limit. Elsewhere
    # (SIL, lockstep) nothing may depend on time, so that runs repeat to the bit.
    realtime: bool = False


class Controller(Protocol):
    name: str

    def step(self, t_s: float, meas: Measurement) -> Command: ...


# name -> (module, class), imported only when asked for (as python-can's BACKENDS): listing
# the names costs nothing, and a controller's solver loads only in a process that runs it.
CONTROLLERS: dict[str, tuple[str, str]] = {
    "none": ("controllers.none", "NoControl"),
    "pilot": ("controllers.pilot", "MocmPilot"),
    "lqr": ("controllers.lqr", "RecedingHorizonLqr"),
    "mpc-paper": ("controllers.mpc_paper", "WeightedMpc"),
    "mpc": ("controllers.mpc", "ConstrainedMpc"),
}


def controller_names() -> list[str]:
    return list(CONTROLLERS)


def controller_class(name: str) -> Callable[..., Controller]:
    """The class registered as ``name``; KeyError for an unknown name."""
    module, cls = CONTROLLERS[name]
    return getattr(importlib.import_module(module), cls)


def make_controller(name_or_class, ctx: ControllerContext, **options) -> Controller:
    """A controller by its registered name, or from its class (a plugin, ``hil.plugins``);
    ``options`` go to its constructor (e.g. ``tuning=``)."""
    cls = controller_class(name_or_class) if isinstance(name_or_class, str) else name_or_class
    return cls(ctx, **options)


def contract_problem(cls) -> str | None:
    """What keeps ``cls`` from being a controller, in a few words; None if nothing does: a class
    built from a ``ControllerContext`` alone, with ``step(t_s, meas)``."""
    if not isinstance(cls, type):
        return f"not a class (a {type(cls).__name__})"
    step = getattr(cls, "step", None)
    if not callable(step):
        return "not a controller: no step(t_s, meas) method"
    try:
        inspect.signature(cls).bind(None)
    except TypeError as exc:
        return f"its constructor cannot be called as {cls.__name__}(ctx): {exc}"
    except ValueError:
        pass  # no signature to read (a builtin base): it is tried when the run builds it
    try:
        inspect.signature(step).bind(None, 0.0, None)
    except TypeError as exc:
        return f"step cannot be called as step(t_s, meas): {exc}"
    except ValueError:
        pass
    return None
