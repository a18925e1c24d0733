"""The registry of attitude laws written once against the back-end ops (issue 21's seam).

Each built-in law is a :class:`designer.laws.base.Law` (protocol, layouts, parameter table,
``init``/``step`` through :mod:`designer.backend`, casadi graphs by one helper): BSSMC with a
boundary layer and with sign, TC backward and forward Euler, ANFTSMC and PX4's cascade, each
held equal to its numpy class of :mod:`designer.sim.controllers` (their oracles) by
tests/test_laws_symbolic.py.  The paper's law, ``ctsmbaadc``, is :mod:`designer.law` until it
is written through this protocol; it is not in :data:`LAWS` yet.

A user's law (a :class:`Law` from a file or an entry point, :mod:`designer.laws.loading`) is
not built in: :func:`register` makes it known to this process by its name (:data:`USER_LAWS`)
so that the simulator finds its core, its label and its gains by that name as it finds a
built-in law's; :data:`LAWS` stays the built-in laws (what ``designer laws`` lists and the
names a user law may not take).
"""

from __future__ import annotations

from designer.laws.anftsmc import ANFTSMC
from designer.laws.base import Law
from designer.laws.bssmc import BSSMC, BSSMC_SIGN
from designer.laws.px4_cascade import PX4_CASCADE
from designer.laws.tc import TC, TC_EXPLICIT

LAWS: dict[str, Law] = {law.name: law for law in (BSSMC, BSSMC_SIGN, TC, TC_EXPLICIT,
                                                  ANFTSMC, PX4_CASCADE)}
# the user laws registered in this process (register), by name
USER_LAWS: dict[str, Law] = {}
PAPER_LAW = "ctsmbaadc"  # the paper's law (designer.law): no Law object, never a user law's name


def get(name: str) -> Law:
    """The built-in or registered law ``name``."""
    law = LAWS.get(name) or USER_LAWS.get(name)
    if law is None:
        known = ", ".join([*LAWS, *USER_LAWS])
        raise KeyError(f"unknown law {name!r}: choose from {known}")
    return law


def register(law: Law) -> Law:
    """Make the user law ``law`` known to this process by its name (a law registered before
    under that name is replaced: what is built from a law is keyed on the object, so nothing
    of the former one is reused); a built-in law's name is refused (ValueError)."""
    if not isinstance(law, Law):
        raise TypeError(f"register: a designer.laws.base.Law, not a {type(law).__name__}")
    if law.name in LAWS or law.name == PAPER_LAW:
        if LAWS.get(law.name) is law:
            return law
        raise ValueError(f"register: {law.name!r} is a built-in law's name: a user law needs "
                         "a name of its own")
    USER_LAWS[law.name] = law
    return law


def unregister(name: str) -> None:
    """Forget the user law ``name`` (nothing when none is registered by that name)."""
    USER_LAWS.pop(name, None)


__all__ = ["LAWS", "USER_LAWS", "Law", "get", "register", "unregister"]
