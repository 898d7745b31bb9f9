"""Numbers and JSON from a user's file, made safe to use and to quote in an error message.

Shared by every reader of user files (recordings, schedules, set-point curves, membrane calibrations,
golden vectors and results). Imports nothing of the kit but its error type.
"""

from __future__ import annotations

import json
import math
import re
import sys
from pathlib import Path

import numpy as np

from ref.errors import KitError

SHORT_VALUE_CHARS = 20  # a value longer than this is shown as its first 20 characters and "..."


def finite_float(x: object) -> float | None:
    """``x`` as a finite float, or None: nan, +-inf and an integer beyond a double's range
    (``float(10**400)`` raises OverflowError) are all "not a finite number"."""
    try:
        f = float(x)  # type: ignore[arg-type]
    except OverflowError:
        return None
    return f if math.isfinite(f) else None


def short_value(x: object, limit: int = SHORT_VALUE_CHARS) -> object:
    """``x`` for a message: a number, text or structure too long to read (a 400-digit integer, a JSON list
    where an object belongs) abbreviated to ``limit`` characters; a short one as it is."""
    if isinstance(x, (bool, np.bool_, float, np.floating)) or x is None:
        return x
    if isinstance(x, (int, np.integer)):
        try:
            text = str(x)
        except ValueError:  # beyond Python's 4300-digit int-to-text limit
            return f"<integer of {int(x).bit_length()} bits>"
        return x if len(text) <= limit else text[:limit] + "..."
    if isinstance(x, str):
        return x if len(x) <= limit else x[:limit] + "..."
    try:
        text = repr(x)
    except ValueError:  # a structure holding an integer beyond the int-to-text limit
        return f"<{type(x).__name__} too large to show>"
    return x if len(text) <= limit else text[:limit] + "..."


def parse_json_text(text: str, file: str | Path, what: str = "", field: str | None = None) -> object:
    """``json.loads`` of a user's file (or of its ``field``, JSON inside a binary header), every failure a
    KitError naming the file: a syntax error, NaN/Infinity (not JSON), an integer of more than 4300 digits
    (Python's int-conversion limit, a ValueError) and nesting deeper than the recursion limit. ``what``
    prefixes the NaN message."""
    def _no_const(name: str) -> None:
        raise KitError(f"{what}holds {name}, which is not JSON", file=file, field=field)

    try:
        return json.loads(text, parse_constant=_no_const)
    except json.JSONDecodeError as exc:
        raise KitError(f"not JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})", file=file,
                       field=field) from None
    except ValueError:  # the only other ValueError json.loads raises: the int-conversion limit
        where, key = _long_integer_at(text)
        raise KitError(f"not valid JSON: number out of range (an integer of more than "
                       f"{sys.get_int_max_str_digits()} digits{where})", file=file,
                       field=field if field is not None else key) from None
    except RecursionError:
        raise KitError("JSON nested too deeply", file=file, field=field) from None


_STRING = re.compile(r'"(?:[^"\\]|\\.)*"')
_KEY_BEFORE = re.compile(r'"((?:[^"\\]|\\.)*)"\s*:\s*$')


def _long_integer_at(text: str) -> tuple[str, str | None]:
    """Where the first integer json.loads cannot convert stands (", line L, column C") and the key it is the
    value of, if it is one (a value in a list has none): the field an error can name without a parse."""
    # an integer, not a float's digits (json converts those without the limit)
    blank = _STRING.sub(lambda s: '"' + " " * (len(s.group()) - 2) + '"', text)  # digits inside text are no number
    m = re.search(r"(?<![\d.])-?\d{%d,}(?![\d.eE])" % (sys.get_int_max_str_digits() + 1), blank)
    if m is None:
        return "", None
    line = text.count("\n", 0, m.start()) + 1
    col = m.start() - (text.rfind("\n", 0, m.start()) + 1) + 1
    key = _KEY_BEFORE.search(text, max(0, m.start() - 400), m.start())
    return f", line {line}, column {col}", (key.group(1) if key else None)
