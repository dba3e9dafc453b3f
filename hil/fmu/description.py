"""An .fmu's modelDescription, read by FMPy, with every problem of the file as one line.

:func:`read` opens the archive (a broken or truncated zip, no ``modelDescription.xml``, XML
that does not parse or does not validate against the FMI schema, an FMI version other
than 2.0 or 3.0, no co-simulation interface: each one :class:`FmuError` naming the file and
the place) and returns a :class:`Description`: the variables by name, each with its unit in
SI (:class:`Unit`), and the start values checked against their own min and max.

Units come from the FMU's own unit definitions (``<Unit><BaseUnit kg=.. m=.. s=..
factor= offset=/>``): a value in the FMU's unit is ``factor * v + offset`` in SI base
units. The bench's units (hil.config.units) are matched by their exponents of kg, m, s, A,
K, mol, cd; the radian is dimensionless there, as the FMI standard allows (an FMU built
with pint writes ``rad/s`` as ``s-1``).
"""

from __future__ import annotations

import atexit
import math
import re
import shutil
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from hil.config.units import UNITS
from hil.errors import HilError

try:
    import fmpy
    import fmpy.fmi2
    import fmpy.fmi3
    from fmpy.model_description import ValidationError
except ImportError:                 # the extra `fmu` is not installed
    fmpy = None
    ValidationError = Exception

BASE = ("kg", "m", "s", "A", "K", "mol", "cd")
REAL_TYPES = ("Real", "Float64", "Float32")


class FmuError(HilError):
    """A problem of an .fmu file or of a profile's mapping onto it (one line)."""


def need_fmpy(where: str) -> None:
    if fmpy is None:
        raise FmuError(f"{where}: FMPy is not installed (the extra 'fmu': pip install "
                       f"'hil-bench-bridge[fmu]')")


@dataclass(frozen=True)
class Unit:
    """A unit as exponents of the SI base units (radian dropped) and the factor and offset
    that take a value in it to SI base units."""
    name: str
    exps: tuple[int, ...]
    factor: float = 1.0
    offset: float = 0.0
    declared: bool = True           # False: the FMU gives no unit (or a dimensionless one)

    def to_base(self, v: float) -> float:
        return v * self.factor + self.offset

    def from_base(self, v: float) -> float:
        return (v - self.offset) / self.factor

    def dimension(self) -> str:
        """The exponents as text, e.g. ``kg m-1 s-2``."""
        parts = [f"{b}{'' if e == 1 else e}" for b, e in zip(BASE, self.exps) if e]
        return " ".join(parts) or "1"


DIMENSIONLESS = (0,) * len(BASE)

# the bench's SI dimensions (hil.config.units) as (exponents, factor to SI base units)
_SYMBOLS = {
    "kg": ((1, 0, 0, 0, 0, 0, 0), 1.0), "m": ((0, 1, 0, 0, 0, 0, 0), 1.0),
    "s": ((0, 0, 1, 0, 0, 0, 0), 1.0), "A": ((0, 0, 0, 1, 0, 0, 0), 1.0),
    "K": ((0, 0, 0, 0, 1, 0, 0), 1.0), "rad": (DIMENSIONLESS, 1.0),
    "rev": (DIMENSIONLESS, 2.0 * math.pi), "-": (DIMENSIONLESS, 1.0),
    "counts": (DIMENSIONLESS, 1.0), "bit": (DIMENSIONLESS, 1.0),
    "N": ((1, 1, -2, 0, 0, 0, 0), 1.0), "Pa": ((1, -1, -2, 0, 0, 0, 0), 1.0),
    "J": ((1, 2, -2, 0, 0, 0, 0), 1.0), "W": ((1, 2, -3, 0, 0, 0, 0), 1.0),
    "V": ((1, 2, -3, -1, 0, 0, 0), 1.0), "ohm": ((1, 2, -3, -2, 0, 0, 0), 1.0),
    "H": ((1, 2, -2, -2, 0, 0, 0), 1.0), "Wb": ((1, 2, -2, -1, 0, 0, 0), 1.0),
    "F": ((-1, -2, 4, 2, 0, 0, 0), 1.0),
}
_TOKEN = re.compile(r"([A-Za-z\-]+)(?:\^(-?\d+))?")


def _parse_dim(dim: str) -> tuple[tuple[int, ...], float]:
    """``N*m*s/rad``, ``m^3/(s*Pa)``, ``1/s`` -> (exponents, factor to SI base units)."""
    exps = [0] * len(BASE)
    factor = 1.0
    num, _, den = dim.replace("(", "").replace(")", "").partition("/")
    for part, sign in ((num, 1), (den, -1)):
        for tok in filter(None, part.split("*")):
            if tok == "1":
                continue
            mt = _TOKEN.fullmatch(tok)
            if not mt or mt.group(1) not in _SYMBOLS:
                raise ValueError(f"unit dimension {dim!r}: cannot read {tok!r}")
            e, f = _SYMBOLS[mt.group(1)]
            n = sign * int(mt.group(2) or 1)
            exps = [a + n * b for a, b in zip(exps, e)]
            factor *= f ** n
    return tuple(exps), factor


def bench_unit(unit: str) -> Unit:
    """A unit of hil.config.units (``bar``, ``rpm``, ``L/min``) as a :class:`Unit`."""
    dim, f, off = UNITS[unit]
    exps, fd = _parse_dim(dim)
    return Unit(unit, exps, f * fd, off * fd)


def si_dim_unit(dim: str) -> Unit:
    """The bench's SI dimension ``dim`` (``Pa``, ``m^3/rev``) as a :class:`Unit`."""
    exps, fd = _parse_dim(dim)
    return Unit(dim, exps, fd, 0.0)


def bench_dims_for(u: Unit) -> list[str]:
    """The bench's SI dimensions with the exponents of ``u``, the one whose factor is
    nearest the unit's first (``m3/rev`` -> ``m^3/rev``, not ``m^3``: the radian drops out
    of the exponents, not of the factor)."""
    out = []
    for dim in sorted({v[0] for v in UNITS.values()}):
        exps, fd = _parse_dim(dim)
        if exps == u.exps:
            out.append((abs(math.log(fd / u.factor)) if u.factor > 0 else 0.0, dim))
    return [d for _, d in sorted(out)]


@dataclass
class Variable:
    name: str
    vr: int
    causality: str
    variability: str
    type: str
    unit: Unit
    start: float | None
    min: float | None
    max: float | None
    initial: str | None
    description: str = ""


@dataclass
class Description:
    path: Path
    fmi_version: str
    model_name: str
    guid: str
    model_identifier: str
    tool: str
    md: object                      # FMPy's ModelDescription
    variables: dict[str, Variable] = field(default_factory=dict)
    can_get_set_state: bool = False

    def where(self, place: str = "modelDescription.xml") -> str:
        return f"{self.path}: {place}"


def _units(md) -> dict[str, Unit]:
    out = {}
    for u in md.unitDefinitions or ():
        b = u.baseUnit
        if b is None:
            out[u.name] = Unit(u.name, DIMENSIONLESS, 1.0, 0.0, declared=bool(u.name))
            continue
        exps = tuple(int(getattr(b, k) or 0) for k in BASE)
        out[u.name] = Unit(u.name, exps, float(b.factor if b.factor is not None else 1.0),
                           float(b.offset or 0.0),
                           declared=exps != DIMENSIONLESS or u.name not in ("", "dimensionless"))
    return out


def _num(x):
    if x is None:
        return None
    try:
        return float(x)
    except (TypeError, ValueError):
        return None


def read(path: str | Path) -> Description:
    """The modelDescription of the .fmu at ``path`` (FmuError, one line, on any problem)."""
    p = Path(path)
    need_fmpy(str(p))
    if not p.is_file():
        raise FmuError(f"{p}: -: no such file")
    try:
        with zipfile.ZipFile(p) as zf:
            names = set(zf.namelist())
            if "modelDescription.xml" not in names:
                raise FmuError(f"{p}: modelDescription.xml: missing from the archive "
                               f"(an FMU is a zip with modelDescription.xml at its root)")
            bad = zf.testzip()
            if bad is not None:
                raise FmuError(f"{p}: {bad}: corrupt in the archive (CRC mismatch)")
    except zipfile.BadZipFile as e:
        raise FmuError(f"{p}: -: not a zip archive, or truncated ({e})") from None
    except (OSError, EOFError) as e:
        raise FmuError(f"{p}: -: cannot read the archive ({e})") from None
    try:
        md = fmpy.read_model_description(str(p))
    except ValidationError as e:
        first = (getattr(e, "problems", None) or [str(e)])[0]
        raise FmuError(f"{p}: modelDescription.xml: not valid FMI: {first}") from None
    except Exception as e:          # lxml's XMLSyntaxError, FMPy's own checks
        msg = " ".join(str(e).split())
        raise FmuError(f"{p}: modelDescription.xml: {msg or type(e).__name__}") from None
    if md.fmiVersion not in ("2.0",) and not str(md.fmiVersion).startswith("3."):
        raise FmuError(f"{p}: modelDescription.xml: FMI {md.fmiVersion}: the bench steps "
                       f"FMI 2.0 and 3.0 co-simulation FMUs")
    if md.coSimulation is None:
        kind = "model exchange only" if md.modelExchange is not None else "no interface"
        raise FmuError(f"{p}: modelDescription.xml: {kind}: the bench steps co-simulation "
                       f"FMUs (docs/fmu.md says why not model exchange)")
    units = _units(md)
    types = {t.name: t for t in md.typeDefinitions or ()}
    d = Description(path=p, fmi_version=str(md.fmiVersion), model_name=md.modelName or "",
                    guid=md.guid or "", model_identifier=md.coSimulation.modelIdentifier,
                    tool=md.generationTool or "", md=md,
                    can_get_set_state=bool(getattr(md.coSimulation, "canGetAndSetFMUstate", False)))
    for v in md.modelVariables:
        uname = v.unit
        if uname is None and v.declaredType is not None:
            uname = getattr(v.declaredType, "unit", None) or \
                getattr(types.get(getattr(v.declaredType, "name", "")), "unit", None)
        if uname is None or uname == "":
            unit = Unit(uname or "", DIMENSIONLESS, declared=False)
        elif uname in units:
            unit = units[uname]
        else:
            raise FmuError(f"{p}: modelDescription.xml: variable {v.name}: unit '{uname}' "
                           f"is not among its UnitDefinitions")
        var = Variable(name=v.name, vr=int(v.valueReference), causality=v.causality or "local",
                       variability=v.variability or "continuous", type=v.type,
                       unit=unit, start=_num(v.start), min=_num(v.min), max=_num(v.max),
                       initial=v.initial, description=v.description or "")
        if var.type in REAL_TYPES and var.start is not None:
            if var.min is not None and var.start < var.min or \
                    var.max is not None and var.start > var.max:
                raise FmuError(f"{p}: modelDescription.xml: variable {v.name}: start "
                               f"{var.start:g} outside its own range [{_fmt(var.min)}, "
                               f"{_fmt(var.max)}]")
        d.variables[v.name] = var
    return d


def extract(path: Path) -> str:
    """The FMU unzipped into a temporary folder (FMPy's extract), removed when the process
    ends; its folder."""
    need_fmpy(str(path))
    try:
        d = fmpy.extract(str(path))
    except Exception as e:
        raise FmuError(f"{path}: -: cannot extract ({e})") from None
    atexit.register(shutil.rmtree, d, True)
    return d


def _fmt(x) -> str:
    return "-inf" if x is None else f"{x:g}"


def info_lines(d: Description) -> list[str]:
    """What ``hil fmu info`` prints: the FMU and every variable, its unit and range."""
    out = [f"{d.path}: FMI {d.fmi_version} co-simulation, model {d.model_name!r}, "
           f"identifier {d.model_identifier}, by {d.tool or 'an unnamed tool'}"
           + (", can get and set its state" if d.can_get_set_state else ""),
           f"{'name':28} {'causality':11} {'variability':11} {'type':8} {'unit':14} "
           f"{'SI':18} {'start':>12} {'min':>12} {'max':>12}"]
    order = {"input": 0, "output": 1, "parameter": 2, "calculatedParameter": 3}
    for v in sorted(d.variables.values(), key=lambda v: (order.get(v.causality, 9), v.vr)):
        u = v.unit
        si = u.dimension() if u.declared else "-"
        if u.declared and (u.factor != 1.0 or u.offset):
            si += f" x{u.factor:g}" + (f"{u.offset:+g}" if u.offset else "")
        out.append(f"{v.name:28} {v.causality:11} {v.variability:11} {v.type:8} "
                   f"{(u.name or '-'):14} {si:18} {_opt(v.start):>12} {_opt(v.min):>12} "
                   f"{_opt(v.max):>12}")
    return out


def _opt(x) -> str:
    return "" if x is None else f"{x:g}"
