"""Where each part of ``mpc``'s quadratic programme sits: its variables and its rows, by name.

Variables (all scaled, ``controllers/mpc.py``): the input blocks ``[delta_r, Mt]`` one after
the other, then the braking given up per block (``given_up``), then the edge band's slack
(only with ``edges``) and the grip rows' slack. Rows of ``A``: a box on every variable, the
rudder's block-to-block moves, two rows under each block's given-up braking (``lost``), two per
prediction step for the edge band (only with ``edges``: off by default, and rows that bind
nothing still cost OSQP their work), two per block for the main gears' grip (the last two sets
rebuilt each period: they depend on the speed).
"""

from __future__ import annotations

from dataclasses import dataclass

from controllers.refmodel import N_INPUTS


@dataclass(frozen=True)
class ProgrammeLayout:
    n_blocks: int  # input blocks
    n_steps: int  # prediction steps
    edges: bool = False  # the runway's edges as soft bounds (MpcTuning.edge_cost > 0 on a runway of known width)

    # ---- variables
    @property
    def n_inputs(self) -> int:
        return N_INPUTS * self.n_blocks

    @property
    def given_up(self) -> slice:
        return slice(self.n_inputs, self.n_inputs + self.n_blocks)

    @property
    def edge(self) -> int | None:
        return self.n_inputs + self.n_blocks if self.edges else None

    @property
    def grip(self) -> int:
        return self.n_inputs + self.n_blocks + self.edges

    @property
    def slacks(self) -> slice:
        """The edge slack (if any) and the grip slack."""
        return slice(self.n_inputs + self.n_blocks, self.grip + 1)

    @property
    def n_vars(self) -> int:
        return self.grip + 1

    def input_of(self, block: int, which: int) -> int:
        """The variable of input ``which`` (0 rudder, 1 Mt) in ``block``."""
        return N_INPUTS * block + which

    # ---- rows
    @property
    def moves(self) -> slice:
        return slice(self.n_vars, self.n_vars + self.n_blocks - 1)

    @property
    def lost(self) -> slice:
        return slice(self.moves.stop, self.moves.stop + 2 * self.n_blocks)

    @property
    def edge_rows(self) -> slice:
        return slice(self.lost.stop, self.lost.stop + 2 * self.n_steps * self.edges)

    @property
    def grip_rows(self) -> slice:
        return slice(self.edge_rows.stop, self.edge_rows.stop + 2 * self.n_blocks)

    @property
    def n_rows(self) -> int:
        return self.grip_rows.stop
