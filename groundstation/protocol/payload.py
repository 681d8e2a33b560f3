"""One JSON payload engine for every Zenoh key space, with a registry payload modules register into.

Every payload is one UTF-8 JSON object ``{"v": 1, "kind": KIND, ...fields}``. A payload
module (:mod:`~groundstation.protocol.swarm`, :mod:`~groundstation.protocol.sim`,
:mod:`~groundstation.protocol.picture`) declares a frozen dataclass with a ``KIND`` and
registers it with the type of each field and the key it travels on; this module then
encodes, decodes and describes it (JSON Schema 2020-12, as MCAP records it). Decoding is
strict: wrong version or kind, a missing or unknown field, a wrong type, a NaN or
infinity, a vector of the wrong length all raise :class:`PayloadError` (a ``ValueError``)
naming the reason; nothing else is ever raised. A new field means a new version.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields
from enum import StrEnum
from typing import Any

VERSION = 1
#: Larger payloads are refused unread (no valid payload of the default size comes near it).
MAX_PAYLOAD_BYTES = 65536
#: Payloads whose decoding (or refusal) a process remembers: a drill's scorer, scene and
#: recorder receive each sample, and decoding is a pure function of the bytes, so each
#: sample is parsed and validated once (the decoded objects are frozen; no reader mutates).
DECODED_MEMO = 8192


class PayloadError(ValueError):
    """A payload cannot be decoded (or encoded); the message says why."""


@dataclass(frozen=True)
class FieldType:
    """How one field is checked (``check(value, where) -> value``), written to JSON and described."""

    name: str
    check: Callable[[Any, str], Any]
    schema: dict[str, Any]
    to_json: Callable[[Any], Any] | None = None


def _num(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PayloadError(f"{name}: expected a number, got {type(value).__name__}")
    try:
        x = float(value)
    except OverflowError:
        raise PayloadError(f"{name}: number out of range") from None
    if not math.isfinite(x):
        raise PayloadError(f"{name}: expected a finite number, got {x}")
    return x


def _typed(accepts: Callable[[Any], bool], expected: str) -> Callable[[Any, str], Any]:
    """A checker that passes a value ``accepts`` approves and refuses others naming ``expected``."""

    def check(value: Any, name: str) -> Any:
        if not accepts(value):
            raise PayloadError(f"{name}: expected {expected}, got {value!r:.40}")
        return value

    return check


_text = _typed(lambda v: isinstance(v, str), "a string")
_str = _typed(lambda v: isinstance(v, str) and v != "", "a non-empty string")
_int = _typed(lambda v: isinstance(v, int) and not isinstance(v, bool), "an integer")
_bool = _typed(lambda v: isinstance(v, bool), "true or false")


def _vec3(value: Any, name: str) -> tuple[float, float, float]:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise PayloadError(f"{name}: expected [x, y, z], got {value!r:.60}")
    return (_num(value[0], f"{name}[0]"), _num(value[1], f"{name}[1]"),
            _num(value[2], f"{name}[2]"))


def _neighbours(value: Any, name: str) -> dict[str, float]:
    if not isinstance(value, dict):
        raise PayloadError(f"{name}: expected an object {{id: quality}}")
    out = {}
    for k, q in value.items():
        _str(k, f"{name} key")
        q = _num(q, f"{name}[{k!r:.30}]")
        if not 0.0 <= q <= 1.0:
            raise PayloadError(f"{name}[{k!r:.30}]: quality {q} outside [0, 1]")
        out[k] = q
    return out


def _num_map(value: Any, name: str) -> dict[str, float]:
    if not isinstance(value, dict):
        raise PayloadError(f"{name}: expected an object {{name: number}}")
    return {_str(k, f"{name} key"): _num(x, f"{name}[{k!r:.30}]") for k, x in value.items()}


def _vec3_map(value: Any, name: str) -> dict[str, tuple[float, float, float]]:
    if not isinstance(value, dict):
        raise PayloadError(f"{name}: expected an object {{id: [x, y, z]}}")
    return {_str(k, f"{name} key"): _vec3(p, f"{name}[{k!r:.30}]") for k, p in value.items()}


def _strs(value: Any, name: str) -> tuple[str, ...]:
    if not isinstance(value, list | tuple):
        raise PayloadError(f"{name}: expected a list of ids")
    return tuple(_str(v, f"{name}[{i}]") for i, v in enumerate(value))


def _pairs(value: Any, name: str) -> tuple[tuple[str, str], ...]:
    if not isinstance(value, list | tuple):
        raise PayloadError(f"{name}: expected a list of [id, id] pairs")
    pairs = []
    for i, p in enumerate(value):
        if not isinstance(p, list | tuple) or len(p) != 2:
            raise PayloadError(f"{name}[{i}]: expected [id, id], got {p!r:.40}")
        a, b = _str(p[0], f"{name}[{i}][0]"), _str(p[1], f"{name}[{i}][1]")
        if a == b:
            raise PayloadError(f"{name}[{i}]: a link needs two different vehicles")
        pairs.append((a, b))
    return tuple(pairs)


_NUMBER = {"type": "number"}
_VEC3_SCHEMA = {"type": "array", "items": _NUMBER, "minItems": 3, "maxItems": 3,
                "description": "[x, y, z] ENU metres (or m/s) about the mission origin"}
STR = FieldType("str", _str, {"type": "string", "minLength": 1})
TEXT = FieldType("text", _text, {"type": "string"})
NUM = FieldType("num", _num, _NUMBER)
OPTNUM = FieldType("optnum", lambda v, n: None if v is None else _num(v, n),
                   {"type": ["number", "null"]})
INT = FieldType("int", _int, {"type": "integer"})
BOOL = FieldType("bool", _bool, {"type": "boolean"})
VEC3 = FieldType("vec3", _vec3, _VEC3_SCHEMA, list)
NEIGHBOURS = FieldType("neighbours", _neighbours, {
    "type": "object", "additionalProperties": {"type": "number", "minimum": 0, "maximum": 1},
    "description": "heard radios {vehicle_id: link quality in [0, 1]}"}, dict)
VEC3_MAP = FieldType("vec3_map", _vec3_map, {
    "type": "object", "additionalProperties": _VEC3_SCHEMA,
    "description": "{vehicle_id: [x, y, z] ENU metres}"}, lambda v: {k: list(p) for k, p in v.items()})
NUM_MAP = FieldType("num_map", _num_map, {
    "type": "object", "additionalProperties": _NUMBER,
    "description": "{name: number}"}, dict)
STRS = FieldType("strs", _strs, {"type": "array", "items": {"type": "string", "minLength": 1}}, list)
PAIRS = FieldType("pairs", _pairs, {"type": "array", "items": {
    "type": "array", "items": {"type": "string", "minLength": 1}, "minItems": 2, "maxItems": 2}},
    lambda v: [list(p) for p in v])


def one_of(vocabulary: type[StrEnum]) -> FieldType:
    """A string field restricted to the members of a ``StrEnum`` (decoded to the member)."""
    values = tuple(m.value for m in vocabulary)

    def check(value: Any, name: str) -> StrEnum:
        if not isinstance(value, str) or value not in values:
            raise PayloadError(f"{name}: expected one of {values}, got {value!r:.40}")
        return vocabulary(value)

    return FieldType(vocabulary.__name__, check, {"type": "string", "enum": list(values)}, str)


@dataclass(frozen=True)
class Spec:
    """A registered payload: its class, the key it travels on and its fields in order."""

    cls: type
    kind: str
    key: str
    fields: tuple[tuple[str, FieldType], ...]
    max_bytes: int

    @property
    def allowed(self) -> frozenset[str]:
        return frozenset(n for n, _ in self.fields) | {"v", "kind"}


_REGISTRY: dict[str, Spec] = {}


def register(cls: type, field_types: dict[str, FieldType], *, key: str,
             max_bytes: int = MAX_PAYLOAD_BYTES) -> type:
    """Register payload class ``cls`` (a frozen dataclass with a ``KIND``) under its kind.

    ``field_types`` gives every dataclass field its :class:`FieldType`; ``key`` is the
    key expression it travels on, as the docs show it (``swarm/<team>/<vehicle>/state``).
    """
    names = [f.name for f in fields(cls)]
    if set(names) != set(field_types):
        raise TypeError(f"{cls.__name__}: field types for {sorted(field_types)} but fields {names}")
    kind = cls.KIND
    if kind in _REGISTRY and _REGISTRY[kind].cls is not cls:
        raise TypeError(f"payload kind {kind!r} registered twice")
    _REGISTRY[kind] = Spec(cls, kind, key, tuple((n, field_types[n]) for n in names), max_bytes)
    return cls


def registry() -> dict[str, Spec]:
    """Every registered payload, by kind (import the payload modules first)."""
    return dict(_REGISTRY)


def spec_of(kind: str | type) -> Spec:
    """The :class:`Spec` of a ``KIND`` string or a payload class; PayloadError if unknown."""
    if isinstance(kind, type):
        spec = _REGISTRY.get(getattr(kind, "KIND", None))
        if spec is not None and spec.cls is kind:
            return spec
    elif isinstance(kind, str) and kind in _REGISTRY:
        return _REGISTRY[kind]
    raise PayloadError(f"unknown payload kind {kind!r}")


def _build(spec: Spec, doc: Any) -> Any:
    if not isinstance(doc, dict):
        raise PayloadError(f"{spec.kind}: expected a JSON object")
    v = doc.get("v")
    if type(v) is not int or v != VERSION:
        raise PayloadError(f"{spec.kind}: unsupported version {v!r:.20} (expected {VERSION})")
    if doc.get("kind") != spec.kind:
        raise PayloadError(f"expected kind {spec.kind!r}, got {doc.get('kind')!r:.40}")
    allowed = spec.allowed
    if len(doc) > len(allowed) or not allowed.issuperset(doc):
        unknown = sorted(str(k) for k in doc if k not in allowed)
        raise PayloadError(f"{spec.kind}: unknown field {unknown[0][:40]!r}")
    values = {}
    for name, ftype in spec.fields:
        if name not in doc:
            raise PayloadError(f"{spec.kind}: missing field {name!r}")
        values[name] = ftype.check(doc[name], f"{spec.kind}.{name}")
    return spec.cls(**values)


def encode(obj: Any, *, validate: bool = True) -> bytes:
    """Payload object -> UTF-8 JSON bytes; raises PayloadError if it would not decode.

    ``validate=False`` skips the field checks (not the NaN check): a fast path
    for high-rate streams built by the sender itself from numbers it computed.
    """
    spec = spec_of(type(obj))
    doc: dict[str, Any] = {"v": VERSION, "kind": spec.kind}
    for name, ftype in spec.fields:
        value = getattr(obj, name)
        doc[name] = ftype.to_json(value) if ftype.to_json is not None and value is not None \
            else value
    if validate:
        _build(spec, doc)  # the same checks as decode: never send what a receiver refuses
    try:
        return json.dumps(doc, separators=(",", ":"), allow_nan=False).encode()
    except (TypeError, ValueError) as exc:
        raise PayloadError(f"{spec.kind}: cannot encode: {exc}") from None


def _reject_constant(name: str) -> float:
    raise PayloadError(f"non-finite number {name} in payload")


def _load(data: bytes | bytearray | memoryview, what: str, max_bytes: int) -> Any:
    try:
        if len(data) > max_bytes:
            raise PayloadError(f"{what}: payload too large ({len(data)} bytes)")
        text = bytes(data).decode("utf-8")
    except PayloadError:
        raise
    except (TypeError, ValueError):
        raise PayloadError(f"{what}: payload is not UTF-8 bytes") from None
    try:
        return json.loads(text, parse_constant=_reject_constant)
    except PayloadError:
        raise
    except (ValueError, RecursionError, OverflowError) as exc:
        raise PayloadError(f"{what}: malformed JSON: {str(exc)[:80]}") from None


def _checked(spec: Spec, doc: Any) -> Any:
    try:
        return _build(spec, doc)
    except PayloadError:
        raise
    except (TypeError, ValueError, RecursionError) as exc:  # defensive: never leak others
        raise PayloadError(f"{spec.kind}: invalid payload: {str(exc)[:80]}") from None


def decode(kind: str | type, data: bytes | bytearray | memoryview) -> Any:
    """Bytes -> payload object of ``kind`` (a ``KIND`` string or a payload class).

    Raises
    ------
    PayloadError
        On anything malformed, and on nothing else.
    """
    spec = spec_of(kind)
    if len(data) > spec.max_bytes:
        raise PayloadError(f"{spec.kind}: payload too large ({len(data)} bytes)")
    return _remembered(_decode_one, spec.kind, bytes(data))


def decode_any(data: bytes | bytearray | memoryview, kinds: Iterable[str | type]) -> Any:
    """Bytes -> a payload of whichever of ``kinds`` its ``"kind"`` names; PayloadError otherwise."""
    names = tuple(spec_of(k).kind for k in kinds)
    if len(data) > max(spec_of(k).max_bytes for k in names):
        raise PayloadError(f"{'/'.join(names)}: payload too large ({len(data)} bytes)")
    return _remembered(_decode_any, names, bytes(data))


def _remembered(fn: Callable[[Any, bytes], Any], kinds: Any, data: bytes) -> Any:
    obj, error = _memo(fn, kinds, data)
    if error is not None:
        raise PayloadError(error)
    return obj


@functools.lru_cache(maxsize=DECODED_MEMO)
def _memo(fn: Callable[[Any, bytes], Any], kinds: Any, data: bytes) -> tuple[Any, str | None]:
    """(payload, None) or (None, the PayloadError's message) of ``fn(kinds, data)``."""
    try:
        return fn(kinds, data), None
    except PayloadError as exc:
        return None, str(exc)


def _decode_one(kind: str, data: bytes) -> Any:
    spec = spec_of(kind)
    return _checked(spec, _load(data, spec.kind, spec.max_bytes))


def _decode_any(kinds: tuple[str, ...], data: bytes) -> Any:
    specs = {s.kind: s for s in (spec_of(k) for k in kinds)}
    doc = _load(data, "/".join(specs), max(s.max_bytes for s in specs.values()))
    kind = doc.get("kind") if isinstance(doc, dict) else None
    if not isinstance(kind, str) or kind not in specs:
        raise PayloadError(f"unknown payload kind {kind!r:.20} (expected one of {sorted(specs)})")
    spec = specs[kind]
    if len(data) > spec.max_bytes:
        raise PayloadError(f"{kind}: payload too large ({len(data)} bytes)")
    return _checked(spec, doc)


def json_schema(kind: str | type) -> dict[str, Any]:
    """JSON Schema (draft 2020-12) of payload ``kind`` (a ``KIND`` string or a payload
    class), e.g. for recording it in MCAP files; raises PayloadError for an unknown kind."""
    spec = spec_of(kind)
    props: dict[str, Any] = {"v": {"const": VERSION}, "kind": {"const": spec.kind}}
    props.update({name: dict(ftype.schema) for name, ftype in spec.fields})
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "title": spec.cls.__name__,
            "description": (spec.cls.__doc__ or "").split("\n")[0].strip(), "type": "object",
            "properties": props, "required": list(props), "additionalProperties": False}
