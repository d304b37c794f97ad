"""tf2check: shmtf checked against a real build of tf2 (ROS 2 Jazzy, tf2 0.36.4).

Two tools, both run with the interpreter of a virtual environment that holds a tf2 build made
outside this repository (see the README, "Checking against real tf2"):

* ``python -m shmtf.tools.tf2check.differential``: random trees and queries applied to real
  tf2 (tf2_py's ``BufferCore``), to shmtf (a ``TransformStore`` and a ``Buffer`` on a fresh
  segment) and to the pure-Python reference model ``shmtf.tools.tf2check.reference``; every
  answer of shmtf and of the model must be tf2's.
* ``python -m shmtf.tools.tf2check.runtests``: tf2's own Python tests, taken from a geometry2
  checkout, with shmtf standing in for tf2_ros, tf2_py, tf2_geometry_msgs and tf2_sensor_msgs.

Modules, one job each: ``locate`` (find the tf2 build and the geometry2 sources), ``scenario``
(seeded random operation sequences), ``sides`` (the three implementations behind one interface),
``compare`` (outcomes and their differences), ``differential`` and ``runtests`` (the two
commands), ``standin`` (the stand-in modules). Nothing here imports tf2 at import time.
"""

from __future__ import annotations

__all__: list[str] = []
