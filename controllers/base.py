"""The controller contract and the registry of controllers by name."""

from __future__ import annotations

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
    # True only against a wall clock: then a solver may stop on its own time limit. Elsewhere
    # (SIL, lockstep) nothing may depend on time, so that runs repeat to the bit.
    realtime: bool = False


class Controller(Protocol):
    name: str

    def step(self, t_s: float, meas: Measurement) -> Command: ...


_REGISTRY: dict[str, Callable[[ControllerContext], Controller]] = {}


def register(name: str):
    def deco(factory):
        _REGISTRY[name] = factory
        return factory

    return deco


def controller_names() -> list[str]:
    _load_all()
    return list(_REGISTRY)


def make_controller(name: str, ctx: ControllerContext, **options) -> Controller:
    """A controller by name; ``options`` go to its constructor (e.g. ``tuning=``)."""
    _load_all()
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise KeyError(name) from None
    return factory(ctx, **options)


def _load_all() -> None:
    # controllers register themselves on import; importing here keeps the registry complete
    import controllers.lqr  # noqa: F401
    import controllers.mpc  # noqa: F401
    import controllers.mpc_paper  # noqa: F401
    import controllers.none  # noqa: F401
    import controllers.pilot  # noqa: F401
