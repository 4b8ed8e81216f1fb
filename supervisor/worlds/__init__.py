"""The world tasks: one module per kind of run, each a coroutine ``world(rs, nursery)``.

* :mod:`supervisor.worlds.ideal` — ideal actuators (``plant.actuators = "ideal"``), step by
  step: the wheels are exactly at the field's speeds, closed loop (eq. 53 + 59/65, ideal or
  camera sensing) or an open-loop field;
* :mod:`supervisor.worlds.open_loop` — ideal actuators and a constant open-loop field: the
  plant advances in blocks of many steps;
* :mod:`supervisor.worlds.emulated` — the full emulation: firmware on every cell, the
  network, motors, camera and the supervisor (:class:`supervisor.emulated.EmulatedArray`).

What they share (timers, recorder, stop rules, the ending of a run) is
:mod:`supervisor.runloop`; :func:`supervisor.orchestrator.world_for` picks one.
"""
