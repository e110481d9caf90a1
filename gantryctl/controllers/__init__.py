"""Controllers for the crane: input shapers, PID, Mamdani fuzzy, LQR, MPC, the time-optimal
bound and C export (one module per concept).

Every feedback controller follows :class:`gantryctl.controllers.base.Controller`: a callable
``(t, y) -> u`` with named ``sensors`` (the order of ``y``), named ``inputs`` (the order of
``u``), a ``sample_time`` [s] and ``reset()``. The simulators take such a callable as an
argument and import no controller.
"""
