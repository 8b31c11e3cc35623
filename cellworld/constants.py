"""The simulator's fixed constants (arena units, seconds), shared by the Python engine and the C kernel.

They live in their own module so that :mod:`cellworld.kernel.backend` reads them without importing
:mod:`cellworld.engine` (which imports the kernel): no import circle.
"""
from __future__ import annotations

import math

DT = 0.025                         # s, one physics substep
ENV_STEP_S = 0.25                  # s, one env step
DEST_WAIT = 10                     # model steps of the predator's destination / plan wait counters
WAYPOINT_THRESHOLD = 0.01          # arena units: a waypoint counts as reached
START_POSE = (0.05, 0.5, 0.0)      # prey start (x, y, heading in degrees)
GOAL_XY = (1.0, 0.5)
PREDATOR_SPAWN_HEADING = 180.0     # degrees
MOUSE_BODY = ((0.015, 0.0), (0.0, 0.005), (-0.015, 0.0), (0.0, -0.005))
ROBOT_BODY = ((0.02, 0.013), (-0.02, 0.013), (-0.02, -0.013), (0.02, -0.013), (0.025, -0.01), (0.025, 0.01))
_DEG = math.pi / 180.0  # math.radians
_RAD = 180.0 / math.pi  # math.degrees
