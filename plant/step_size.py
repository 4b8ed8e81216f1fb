"""Step-size safety: how stiff the plant's equations are, how many sub-steps a step needs.

Rules
-----
- Everything that decides whether a plant step ``dt`` is safe for an object lives here:
  the stiffness rate of each friction model (:func:`stiffness`), the number of RK4
  sub-steps a step is split into (:func:`substeps`), and the refusal when that number
  would exceed ``MAX_SUBSTEPS`` (:func:`check_step`, a ``ValueError`` naming ``dt``, the
  limit and why). :class:`plant.Plant` and the scenario validation (``mdms validate``)
  both call it: one rule, one message.
- A step whose rate fits (``rate * dt <= RK4_LIMIT``) is one RK4 step, exactly as before;
  only a stiffer one is split into equal sub-steps.

Theory of operation
-------------------
RK4 is stable for ``h lambda`` inside its stability region, which contains the real
interval ``[-2.78, 0]`` and the left half disc of radius 2.5 about the origin; the plant
keeps ``h rate <= RK4_LIMIT = 2.5``. The rates, per object (mass m, inertia J about the
CM, weight W, rho the largest CM-to-vertex distance, so every support is within rho):

- viscous (eq. 17, 22): the translational damping ``mu W / m = mu g`` and the
  rotational damping ``mu sum N_i |r_i|^2 / J <= mu W rho^2 / J``;
- no-slip (eq. 28 and its torque): every wheel in contact back-drives the object with
  ``b^N`` (eq. 27): ``n b^N / m`` and ``b^N sum |r_i|^2 / J <= n b^N rho^2 / J``, with n at
  most the cells within rho of the CM (a disc count on the layout's spacing);
- Coulomb: none -- the friction is implicit in the stick-slip kick
  (:mod:`plant.stick_slip`), stable at any step; the traction limit only lowers the
  viscous and no-slip rates.

The field's spring (eq. 18: ``k_s`` is proportional to the wheel speeds) adds at most
``sqrt(|k_s| / m)``; the scenario validation keeps the wheel speeds to half a cell per
step, which keeps it below the damping rate of any step accepted here.
"""

from __future__ import annotations

import math

from .shapes import GRAVITY, RigidObject

__all__ = ["MAX_SUBSTEPS", "RK4_LIMIT", "check_step", "max_cells_under", "stiffness", "substeps"]

RK4_LIMIT = 2.5
"""Largest ``h * rate`` of one RK4 (sub-)step."""
MAX_SUBSTEPS = 32
"""Most RK4 sub-steps the plant takes per step before it refuses the step size."""


def max_cells_under(obj: RigidObject, spacing: float) -> int:
    """An upper bound on the cells of a lattice of ``spacing`` under ``obj`` at any pose:
    the lattice points in a disc of radius rho (``pi (rho + s / sqrt 2)^2 / s^2``)."""
    r = obj.outline.radius + spacing / math.sqrt(2.0)
    return max(3, math.ceil(math.pi * r * r / (spacing * spacing)))


def stiffness(
    obj: RigidObject, friction: str, mu: float, law=None, spacing: float = 1.0
) -> tuple[float, str]:
    """The largest rate (1/s) of ``obj``'s equations under ``friction`` and what it is:
    ``(rate, description)`` (module docstring). ``law`` is the no-slip motor law
    ``(K_m G / R_m, b^N)``; ``spacing`` the layout's (for the no-slip cell count)."""
    rho2 = obj.outline.radius_sq
    if friction == "viscous":
        trans = mu * GRAVITY
        rot = mu * obj.weight * rho2 / obj.J
        if rot > trans:
            return rot, f"the rotational damping mu W rho^2 / J = {rot:.3g} 1/s"
        return trans, f"the translational damping mu g = {trans:.3g} 1/s"
    if friction == "no-slip":
        n = max_cells_under(obj, spacing)
        b = law[1]
        trans = n * b / obj.mass
        rot = n * b * rho2 / obj.J
        what = "n b^N / m" if trans >= rot else "n b^N rho^2 / J"
        rate = max(trans, rot)
        return rate, (
            f"the no-slip motor coupling {what} = {rate:.3g} 1/s (b^N = {b:.3g} N s/m, up "
            f"to n = {n} wheels in contact, eq. 27-28)"
        )
    return 0.0, "none (the stick-slip kick is implicit)"


def substeps(rate: float, dt: float) -> int:
    """RK4 sub-steps per step of ``dt`` for a rate ``rate``: ``ceil(rate dt / RK4_LIMIT)``."""
    return max(1, math.ceil(rate * dt / RK4_LIMIT - 1e-12))


def check_step(
    obj: RigidObject, friction: str, mu: float, dt: float, law=None, spacing: float = 1.0
) -> int:
    """The sub-steps per step of ``obj`` (:func:`substeps`), or ``ValueError`` naming dt, the
    limit and why if that would exceed ``MAX_SUBSTEPS``."""
    rate, what = stiffness(obj, friction, mu, law, spacing)
    n = substeps(rate, dt)
    if n > MAX_SUBSTEPS:
        limit = MAX_SUBSTEPS * RK4_LIMIT / rate
        raise ValueError(
            f"dt: {dt:g} s is too large for {obj.name!r} under {friction} friction: "
            f"{what} needs RK4 steps of at most {RK4_LIMIT / rate:.3g} s, and the plant "
            f"splits a step into at most {MAX_SUBSTEPS}; use dt <= {limit:.3g} s"
        )
    return n
