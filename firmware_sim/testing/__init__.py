"""Running emulated drives for tests and for ``pmsm-drive --node-id 1,2,3``: one axis per node id.

- :mod:`.axes`: :class:`AxisCfg` and :class:`Axis` (a drive, its protocol face, its own bus connection and
  its pacing thread) and :func:`start_axes` for several axes on one bus.
"""

from firmware_sim.testing.axes import Axis, AxisCfg, make_face, parse_node_ids, start_axes

__all__ = ["Axis", "AxisCfg", "make_face", "parse_node_ids", "start_axes"]
