"""The integrator's state of one object: a record with one named field per fact.

Rules
-----
- Everything :class:`plant.Plant` remembers about one object between steps is a field
  of :class:`Body`: its state, its stop status, its support set and the cache of sets
  it has met, the constants and dynamics for the current wheel speeds, the certificates
  of the last support check, the switch history of the sliding-mode rule, the substeps
  of the last step (for the cell forces) and the bulk operators.
- The modules that decide (:mod:`plant.integrator`, :mod:`plant.certificates`,
  :mod:`plant.switching`, :mod:`plant.bulk`, :mod:`plant.cell_forces`) read and write
  these fields; a Body has no behaviour of its own.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .shapes import RigidObject

if TYPE_CHECKING:  # the records of the modules that use a Body are not imported here
    from .constants_of_motion import ConstantsOfMotion
    from .dynamics import Dynamics, LiftedConstants
    from .support_sets import SupportSet, SupportSets

__all__ = ["Body", "Substep"]


class Substep(NamedTuple):
    """One stretch of a step integrated on one support set (a whole step, or the part of
    a step before or after a support switch)."""

    sset: SupportSet  # the support set
    coeffs: LiftedConstants  # its constants for the step's wheel speeds (Coulomb: StickSlip)
    V_A: np.ndarray  # wheel speeds of the carrying cells
    start: tuple  # state at the start of the stretch
    h: float  # its length, s
    stages: tuple | None  # the RK4 stage values (dynamics.rk4), if they were kept


class Body:
    """Integrator state of one object (see the module docstring).

    Fixed: ``obj``, ``outline`` (``obj.outline``), ``W`` (its weight), ``inv_m``,
    ``inv_J`` (1 / mass, 1 / inertia), ``reach`` (a bound on the distance from the CM of every
    cell the certificates look at), ``sets`` (the support sets met,
    :class:`plant.support_sets.SupportSets`).

    State: ``s`` (x, y, theta, vx, vy, omega), ``status`` / ``stop_reason`` / ``stop_time``,
    ``sset`` (the current :class:`plant.support_sets.SupportSet`, None once stopped),
    ``n_changes`` (support-set changes so far).

    Wheel speeds: ``V_A`` / ``V_key`` (the carrying cells' wheel speeds and their bytes),
    ``coeffs`` (:class:`plant.dynamics.LiftedConstants`; for Coulomb friction the
    :class:`plant.stick_slip.StickSlip` data; None when they must be packed again),
    ``acc`` (the right-hand side; Coulomb: the same StickSlip), ``consts`` (the public
    :class:`plant.ConstantsOfMotion`, built on demand).

    Certificates: ``anchor`` (:class:`plant.certificates.Anchor`), ``lift``
    (:class:`plant.certificates.LiftCertificate`). Sliding mode: ``switches`` (the last two
    :class:`plant.switching.Switch`), ``chatter_until`` (step index until which the
    object is stepped the §3.5 way), ``n_chatter_steps`` (how often that began). Step size:
    ``n_sub`` (sub-steps per step, :mod:`plant.step_size`).

    Last step: ``substeps`` (list of :class:`Substep`). Bulk: ``bulk_ops``
    (:class:`plant.bulk.BulkOperators` of the current constants).
    """

    __slots__ = (
        "V_A",
        "V_key",
        "W",
        "acc",
        "anchor",
        "bulk_ops",
        "chatter_until",
        "coeffs",
        "consts",
        "inv_J",
        "inv_m",
        "lift",
        "n_changes",
        "n_chatter_steps",
        "n_sub",
        "obj",
        "outline",
        "reach",
        "s",
        "sets",
        "sset",
        "status",
        "stop_reason",
        "stop_time",
        "substeps",
        "switches",
    )

    def __init__(self, obj: RigidObject, state, reach: float, sets: SupportSets) -> None:
        self.obj = obj
        self.outline = obj.outline
        self.W = obj.weight
        self.inv_m = 1.0 / obj.mass
        self.inv_J = 1.0 / obj.J
        self.reach = reach
        self.sets = sets
        self.s: tuple = tuple(float(v) for v in state)
        self.status = "moving"
        self.stop_reason: str | None = None
        self.stop_time: float | None = None
        self.sset: SupportSet | None = None
        self.n_changes = 0
        self.V_A: np.ndarray | None = None
        self.V_key: bytes | None = None
        self.coeffs: LiftedConstants | None = None
        self.acc: Dynamics | None = None
        self.consts: ConstantsOfMotion | None = None
        self.anchor = None  # certificates.Anchor
        self.lift = None  # certificates.LiftCertificate
        self.switches: list = []  # switching.Switch
        self.chatter_until = 0
        self.n_chatter_steps = 0
        self.n_sub = 1  # RK4 sub-steps per step (plant.step_size)
        self.substeps: list[Substep] = []
        self.bulk_ops = None  # bulk.BulkOperators

    def __getstate__(self):
        state = {k: getattr(self, k) for k in self.__slots__}
        # the right-hand side is a function built from the constants: both are packed
        # again (to the same values) at the next step
        state["acc"] = state["coeffs"] = None
        return state

    def __setstate__(self, state) -> None:
        for k, v in state.items():
            setattr(self, k, v)
