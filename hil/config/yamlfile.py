"""Read a YAML file (profile, sensor types, session sidecar) with the one-line error of
hil.errors: ``FILE: line N: not valid YAML (problem)``.

PyYAML follows YAML 1.1, where a float needs a dot and a signed exponent: ``1e308``,
``9.2e2`` and ``1.5e3`` would be strings. :class:`Loader` (a SafeLoader) reads them as the
floats they are in YAML 1.2 and in every other tool, so a profile may write them."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from hil.config.textfile import decode_text
from hil.errors import HilError


class Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """SafeLoader (libyaml's parser where PyYAML has it: a profile parses in milliseconds
    instead of about a second) that also reads ``1e3``, ``9.2e2``, ``-2E-5``, ``.5e3`` as
    floats."""


Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def parse_yaml(text: str):
    """The parsed document of a YAML text (numbers as :class:`Loader` reads them)."""
    return yaml.load(text, Loader=Loader)


def read_yaml(path: str | Path, error: type[HilError] = HilError):
    """The parsed document of ``path``; a file that cannot be read or parsed raises
    ``error`` with one line naming the file and the place."""
    path = Path(path)
    text = ""
    try:
        text, _ = decode_text(path.read_bytes(), str(path), error)
        return parse_yaml(text)
    except OSError as e:
        raise error(f"{path}: -: cannot read ({e.strerror})") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        pos = getattr(e, "position", None)          # a reader error (a character YAML refuses)
        where = (f"line {mark.line + 1}" if mark is not None else
                 f"line {text.count(chr(10), 0, pos) + 1}" if isinstance(pos, int) else "-")
        what = getattr(e, "problem", None) or getattr(e, "reason", None) or e
        ch = getattr(e, "character", None)
        if ch is not None:
            what = f"{what}: character U+{ch if isinstance(ch, int) else ord(ch):04X}"
        raise error(f"{path}: {where}: not valid YAML ({' '.join(str(what).split())})") from None
    except (ValueError, OverflowError, RecursionError) as e:   # e.g. a date 2024-13-45
        raise error(f"{path}: -: not valid YAML ({' '.join(str(e).split())})") from None
