"""Pose sensing from the cells' own presence sensors (``[sensing] source = "cells"``).

:mod:`supervisor.sensing.estimator` is the sans-io particle estimator of one object;
:mod:`supervisor.sensing.cells` the supervisor's sensor that feeds it from the cells'
presence reports; :mod:`supervisor.sensing.sensor_faults` the ``sensor_stuck`` /
``sensor_flip`` faults applied where the presence bits are read. docs/sensing.md explains
the design.
"""
