"""Everything that touches time, buses, files and people: profiles, CAN frames, the paced
loop, the bridge, the reference controller, logging, sessions, replay, calibration, CLI.

What a script needs is here (values in SI; time in simulated seconds unless a name says
``wall``)::

    import hil

    spec = hil.RunSpec.from_profile("forklift", bus="virtual", mode="fast", hold=True)
    with hil.Run(spec) as run:                   # built in order, closed in reverse
        run.start()                              # the loop, in its own thread
        run.control.call("fault", channel="p_cyl", kind="open_wire")
        run.control.call("advance", seconds=0.2)
        print(run.control.call("read", names=["sensor.p_cyl"])["values"])

- :func:`load_profile` (a name of a shipped profile or a path) -> :class:`Profile`;
- :class:`RunSpec`: what a run does, frozen (hil.runtime.spec);
- :class:`Run` / :func:`open_bench`: the run as a context manager (hil.runtime.run);
- :class:`Control`: the in-process control client of a run (``run.control``), and
  :class:`ControlClient` the same requests over a run's control socket
  (hil.runtime.control: ``fault``, ``clear``, ``set``, ``force``, ``release``,
  ``pause_link``, ``read``, ``history``, ``advance``, ``stop``);
- :class:`HilError`: every refusal and bad input, one line.

The names are imported when first used, so that ``import hil`` (and every ``hil.*``
module, which imports this package first) stays light: a live server or a controller
process does not load the bridge's dependencies it never calls.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING

from hil.errors import HilError

if TYPE_CHECKING:               # for type checkers and editors; at run time: __getattr__
    from hil.profiles import Profile, load_profile
    from hil.runtime.control import Control, ControlClient
    from hil.runtime.run import Run, open_bench
    from hil.runtime.spec import RunSpec

__all__ = ["Control", "ControlClient", "HilError", "Profile", "Run", "RunSpec", "load_profile",
           "open_bench"]

_WHERE = {"load_profile": "hil.profiles", "Profile": "hil.profiles",
          "RunSpec": "hil.runtime.spec", "Run": "hil.runtime.run",
          "open_bench": "hil.runtime.run", "Control": "hil.runtime.control",
          "ControlClient": "hil.runtime.control"}


def __getattr__(name: str):
    """``hil.NAME`` for the names of :data:`__all__`, from their module on first use."""
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module 'hil' has no attribute {name!r}")
    value = getattr(import_module(where), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
