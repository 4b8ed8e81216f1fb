"""Physics of objects riding on a discrete actuator array (paper §2). numpy only, no trio.

Theory of operation
-------------------
- :mod:`plant.layout` — where the cells are (:class:`ArrayLayout`), with a bucket grid
  so that the cells under an object are found at a cost independent of array size.
- :mod:`plant.shapes` — object outlines (:class:`Shape`) and rigid objects
  (:class:`RigidObject`: mass, centre of mass, inertia); :mod:`plant.frames` — the
  object-frame / world-frame maps of a pose; :mod:`plant.outline` — the outline's
  boundary rule (``SUPPORT_TOL``) and crossing function.
- :mod:`plant.supports` — which cells lie under an object (:func:`supports`).
- :mod:`plant.normal_forces` — normal forces on spring supports, eq. 8-13, with
  lift-off (:func:`normal_forces`, :class:`TipOffError`).
- :mod:`plant.traction` — the per-cell reference: traction per cell (viscous eq. 14,
  Coulomb eq. 24, no-slip eq. 27-28) and the net wrench (:func:`wrench`,
  :func:`cell_forces`).
- :mod:`plant.constants_of_motion` — the lifted constants of motion of eq. 18 and 23
  (:class:`ConstantsOfMotion`); :mod:`plant.dynamics` — the lifted right-hand side and
  the RK4 step; :mod:`plant.stick_slip` — Coulomb friction with stiction per wheel axis
  (the implicit friction kick and its velocity-Verlet step).
- :mod:`plant.motion` — the public integrator (:class:`Plant`, :func:`simulate`,
  :class:`Trajectory`), recomputing constants only when the supports change (§3.5);
  behind it :mod:`plant.body` (per-object state), :mod:`plant.support_sets`,
  :mod:`plant.certificates`, :mod:`plant.switching`, :mod:`plant.integrator`,
  :mod:`plant.bulk` and :mod:`plant.cell_forces` (one job each; see
  :mod:`plant.motion`).
- :mod:`plant.drive` — motors and plant stepped together (:meth:`Plant.drive`, the
  coupled step of a full emulation), in one compiled call (``plant._drive``, optional:
  the Python reference gives the same bits) where it applies.
- :mod:`plant.contacts` — objects touching each other and fixed walls
  (:class:`Wall`): contact points, restitution and friction impulses, no overlap
  beyond ``CONTACT_TOL``.
- :mod:`plant.motor` — wheel and DC-motor dynamics, presence sensing
  (:class:`MotorParams`, :class:`WheelBank`, :func:`presence`; owned by the firmware
  package, re-exported here).
"""

from .constants_of_motion import ConstantsOfMotion
from .contacts import CONTACT_TOL, Wall
from .layout import ArrayLayout
from .motion import Plant, Trajectory, simulate
from .motor import MotorParams, WheelBank, presence
from .normal_forces import TipOffError, normal_forces
from .outline import SUPPORT_TOL
from .shapes import GRAVITY, RigidObject, Shape
from .supports import supports
from .traction import FRICTION_MODELS, NoSlipMotor, cell_forces, wrench

__all__ = [
    "CONTACT_TOL",
    "FRICTION_MODELS",
    "GRAVITY",
    "SUPPORT_TOL",
    "ArrayLayout",
    "ConstantsOfMotion",
    "MotorParams",
    "NoSlipMotor",
    "Plant",
    "RigidObject",
    "Shape",
    "TipOffError",
    "Trajectory",
    "Wall",
    "WheelBank",
    "cell_forces",
    "normal_forces",
    "presence",
    "simulate",
    "supports",
    "wrench",
]
