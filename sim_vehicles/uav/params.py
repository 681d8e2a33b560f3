"""The simulated UAV's parameters (PX4 names) and their PARAM_VALUE wire encoding (bytewise)."""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

REAL32 = 9  # MAV_PARAM_TYPE_REAL32
INT32 = 6  # MAV_PARAM_TYPE_INT32


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: PX4 name (<= 16 chars), MAVLink type, bounds, whether PARAM_SET may write."""

    name: str
    param_type: int
    minimum: float
    maximum: float
    writable: bool
    doc: str


SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("MPC_XY_VEL_MAX", REAL32, 0.1, 20.0, True, "max speed (m/s)"),
    ParamSpec("MPC_ACC_HOR_MAX", REAL32, 0.1, 20.0, True, "max acceleration (m/s^2)"),
    ParamSpec("COM_OF_LOSS_T", REAL32, 0.1, 60.0, True,
              "offboard loss timeout, mission seconds without setpoints before HOLD"),
    ParamSpec("MIS_TAKEOFF_ALT", REAL32, 0.1, 100.0, True, "takeoff altitude above origin (m)"),
    ParamSpec("MAV_SYS_ID", INT32, 1, 255, False, "MAVLink system id (read-only here)"),
    ParamSpec("MAV_SIGN_CFG", INT32, 0, 2, False,
              "MAVLink 2 signing: 0 off, 2 required on every link (set by the command line)"),
    ParamSpec("SIM_SIG_REJECT", INT32, 0, 2**31 - 1, False,
              "frames rejected for a missing or wrong signature (counter)"),
    ParamSpec("SIM_RX_BAD", INT32, 0, 2**31 - 1, False,
              "malformed or unknown frames dropped (counter)"),
)
_BY_NAME = {s.name: s for s in SPECS}


class ParamError(ValueError):
    """A parameter set was refused; ``code`` is the MAV_PARAM_ERROR value."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def to_wire(value: float, param_type: int) -> float:
    """PARAM_VALUE.param_value: floats as-is, integers bytewise in the float's 4 bytes (PX4)."""
    if param_type == INT32:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def from_wire(wire: float, param_type: int) -> float:
    """Inverse of :func:`to_wire`."""
    if param_type == INT32:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


class ParamTable:
    """Current values in ``SPECS`` order. Writable ones go through ``on_set(name, value)``,
    read-only ones are read through ``getters`` (live values such as counters)."""

    def __init__(self, values: dict[str, float], on_set: Callable[[str, float], None],
                 getters: dict[str, Callable[[], float]] | None = None) -> None:
        self._values = {s.name: float(values.get(s.name, 0.0)) for s in SPECS}
        self._on_set = on_set
        self._getters = dict(getters or {})

    def __len__(self) -> int:
        return len(SPECS)

    def index_of(self, name: str) -> int:
        return [s.name for s in SPECS].index(name)

    def get(self, name: str) -> float:
        if name in self._getters:
            return float(self._getters[name]())
        return self._values[name]

    def entry(self, key: str | int) -> tuple[int, ParamSpec, float] | None:
        """(index, spec, value) by name or index, None if there is no such parameter."""
        if isinstance(key, int):
            if not 0 <= key < len(SPECS):
                return None
            spec = SPECS[key]
        else:
            spec = _BY_NAME.get(key)
            if spec is None:
                return None
        return self.index_of(spec.name), spec, self.get(spec.name)

    def set_wire(self, name: str, wire_value: float, wire_type: int) -> float:
        """Apply a PARAM_SET; returns the new value or raises :class:`ParamError`."""
        spec = _BY_NAME.get(name)
        if spec is None:
            raise ParamError(f"no parameter {name!r}", 1)
        if not spec.writable:
            raise ParamError(f"{name} is read-only", 5)
        value = from_wire(wire_value, spec.param_type if wire_type != REAL32 else REAL32)
        if not math.isfinite(value) or not spec.minimum <= value <= spec.maximum:
            raise ParamError(f"{name} = {value} outside [{spec.minimum}, {spec.maximum}]", 2)
        self._values[name] = value
        self._on_set(name, value)
        return value
