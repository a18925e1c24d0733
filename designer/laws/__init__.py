"""The registry of attitude laws written once against the back-end ops (issue 21's seam).

Each built-in law is a :class:`designer.laws.base.Law` (protocol, layouts, parameter table,
``init``/``step`` through :mod:`designer.backend`, casadi graphs by one helper): BSSMC with a
boundary layer and with sign, TC backward and forward Euler, ANFTSMC and PX4's cascade, each
held equal to its numpy class of :mod:`designer.sim.controllers` (their oracles) by
tests/test_laws_symbolic.py.  The paper's law, ``ctsmbaadc``, is :mod:`designer.law` until it
is written through this protocol; it is not in :data:`LAWS` yet.
"""

from __future__ import annotations

from designer.laws.anftsmc import ANFTSMC
from designer.laws.base import Law
from designer.laws.bssmc import BSSMC, BSSMC_SIGN
from designer.laws.px4_cascade import PX4_CASCADE
from designer.laws.tc import TC, TC_EXPLICIT

LAWS: dict[str, Law] = {law.name: law for law in (BSSMC, BSSMC_SIGN, TC, TC_EXPLICIT,
                                                  ANFTSMC, PX4_CASCADE)}


def get(name: str) -> Law:
    """The registered law ``name``."""
    try:
        return LAWS[name]
    except KeyError:
        raise KeyError(f"unknown law {name!r}: choose from {', '.join(LAWS)}") from None


__all__ = ["LAWS", "Law", "get"]
