"""The one check of a loaded session before it is replayed to the plant or calibrated.

Every loader (CSV, MCAP, CAN trace) returns a :class:`hil.io.session.Session`; what the
loaders accept as a file is not yet enough to judge a model by. ``check_session`` refuses,
with one line ``FILE: PLACE: PROBLEM``:

- a session that names another rig: the sidecar's (or MCAP's) ``profile`` must be the given
  profile, or a profile of the same rig (a variant, a calibrated copy); a name that does not
  resolve to a profile at all is refused too;
- fewer than 2 samples, or a time that is not finite and strictly increasing;
- a command that is not finite at some sample (``inf`` in a CSV cell; the loaders already
  hold empty cells);
- no measured channel of the rig, a measured channel with a ``±inf`` sample, with no finite
  sample, or with fewer than MIN_FINITE_SAMPLES finite samples: its error indices (fit %,
  correlation) would be NaN or rest on a handful of samples, and a verdict from them would
  be a guess.
"""

from __future__ import annotations

import numpy as np

from hil.profiles import load_profile
from hil.errors import HilError
from hil.io.session import Session

# Fewer finite samples than this on a measured channel is too few to judge: the fit % and the
# correlation of a few samples follow any one of them, and calibration's held-out part (the
# last 30 %) would hold one or two samples.
MIN_FINITE_SAMPLES = 10


def check_session(session: Session, profile) -> None:
    """Raise :class:`HilError` (one line) unless ``session`` can be replayed and judged
    against ``profile`` (see the module doc)."""
    src = session.source or session.name
    model = profile.model
    _check_profile(session, profile)
    t = np.asarray(session.t, dtype=float)
    if t.size < 2:
        raise HilError(f"{src}: -: {t.size} sample(s), a session needs at least 2")
    if not np.all(np.isfinite(t)):
        k = int(np.argwhere(~np.isfinite(t))[0][0])
        raise HilError(f"{src}: sample {k}: time {t[k]} is not finite")
    if not np.all(np.diff(t) > 0):
        k = int(np.argwhere(np.diff(t) <= 0)[0][0]) + 1
        raise HilError(f"{src}: sample {k}: time {t[k]:.6g} s is not after the previous sample")
    for name in model.inputs:
        if name not in session.commands:
            raise HilError(f"{src}: -: missing command '{name}'")
        u = np.asarray(session.commands[name], dtype=float)
        bad = ~np.isfinite(u)
        if bad.any():
            k = int(np.argwhere(bad)[0][0])
            raise HilError(f"{src}: t={t[k]:.6g} s (sample {k}): command '{name}' is {u[k]} "
                           f"(a command must be finite at every sample)")
    present = [c for c in model.channels if c in session.measurements]
    if not present:
        raise HilError(f"{src}: -: no measured channel of rig '{model.name}' "
                       f"(it measures {', '.join(model.channels)})")
    for name in present:
        y = np.asarray(session.measurements[name], dtype=float)
        inf = np.isinf(y)
        if inf.any():
            k = int(np.argwhere(inf)[0][0])
            raise HilError(f"{src}: t={t[k]:.6g} s (sample {k}): measurement '{name}' is {y[k]} "
                           f"(a missing sample is an empty cell)")
        n = int(np.isfinite(y).sum())
        if n == 0:
            raise HilError(f"{src}: channel '{name}': no finite sample (every sample missing)")
        if n < MIN_FINITE_SAMPLES:
            raise HilError(f"{src}: channel '{name}': {n} finite sample(s), too few to judge "
                           f"(at least {MIN_FINITE_SAMPLES})")


def _check_profile(session: Session, profile) -> None:
    named = session.profile
    if not named or str(named) == profile.name:
        return
    where = f"{session.meta.get('sidecar') or session.source or session.name}: profile"
    try:
        other = load_profile(str(named))
    except (HilError, OSError, ValueError):     # no such profile; a name no file can have
        raise HilError(f"{where}: the session names profile '{named}', which does not exist; "
                       f"this replay uses '{profile.name}' (rig '{profile.model.name}')") from None
    if other.model.name != profile.model.name:
        raise HilError(f"{where}: the session is of profile '{named}' (rig '{other.model.name}'), "
                       f"not of '{profile.name}' (rig '{profile.model.name}')")
