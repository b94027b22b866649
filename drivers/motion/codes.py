"""GRBL 1.1 error and alarm code tables, in GRBL's own words.

The tables are the CSV files GRBL ships in its repository (``doc/csv/error_codes_en_US.csv``
and ``doc/csv/alarm_codes_en_US.csv``, gnea/grbl), copied verbatim as package data. Each
row is ``code, short message (the v1.0 text), description``.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
from importlib import resources


@dataclasses.dataclass(frozen=True)
class Code:
    """One row of a GRBL code table."""

    number: int
    message: str
    description: str


def _load(name: str) -> dict[int, Code]:
    text = resources.files(__package__).joinpath(name).read_text(encoding="utf-8")
    table: dict[int, Code] = {}
    for row in csv.reader(io.StringIO(text)):
        if len(row) < 3 or not row[0].strip().isdigit():
            continue  # header line
        number = int(row[0])
        table[number] = Code(number, row[1].strip(), ",".join(row[2:]).strip())
    return table


@functools.cache
def error_codes() -> dict[int, Code]:
    """GRBL ``error:N`` codes (1..38)."""
    return _load("grbl_error_codes_en_US.csv")


@functools.cache
def alarm_codes() -> dict[int, Code]:
    """GRBL ``ALARM:N`` codes (1..9)."""
    return _load("grbl_alarm_codes_en_US.csv")


def _say(code: Code) -> str:
    """GRBL's message and description, said once.

    The description alone when it already starts with the message: ``ALARM:8`` reads
    "Homing fail. Pull off travel failed...", not "Homing fail: Homing fail. Pull off...".
    """
    if code.description.lower().startswith(code.message.lower()):
        return code.description
    return f"{code.message}: {code.description}"


def error_text(number: int) -> str:
    """GRBL's text for ``error:number`` ("message: description")."""
    code = error_codes().get(number)
    if code is None:
        return f"unknown error code {number} (not in the GRBL 1.1 table)"
    return _say(code)


def alarm_text(number: int) -> str:
    """GRBL's text for ``ALARM:number`` ("message: description", said once)."""
    code = alarm_codes().get(number)
    if code is None:
        return f"unknown alarm code {number} (not in the GRBL 1.1 table)"
    return _say(code)


def alarm_name(number: int) -> str:
    """GRBL's short name for ``ALARM:number`` ("Hard limit", "Homing fail")."""
    code = alarm_codes().get(number)
    return code.message if code is not None else f"alarm {number}"


#: alarms after which GRBL itself says the machine position is likely lost
POSITION_LOST_ALARMS = frozenset({1, 3, 6, 7, 8, 9})
