"""The JSON Schemas of the Zenoh payloads accept what the codec encodes and refuse what it refuses."""

from __future__ import annotations

import json
from dataclasses import fields

import pytest

from groundstation.transport.zenoh_codec import (
    PAYLOADS,
    Beacon,
    Command,
    GnssSpoof,
    Jam,
    PayloadError,
    Setpoint,
    Truth,
    VehicleState,
    decode,
    encode,
    json_schema,
)

EXAMPLES = [
    VehicleState("ugv1", "ugv", 1.5, (1.0, 2.0, 0.0), 47.0, 8.0, 488.0, (0.1, 0.0, 0.0), 6, 18,
                 0.7, {"ugv2": 0.8}, "offboard", True, 2),
    Setpoint((1.0, 2.0, 3.0), 4.0),
    Command("arm", 0.5),
    Truth("uav1", "uav", 2.0, (0.0, 1.0, 3.0), (0.0, 0.0, 0.0)),
    Beacon("uav1", "uav", 2.0, (0.0, 1.0, 3.0)),
    Jam((("uav1", "ugv2"),), ("ugv3",), None, 1.0),
    GnssSpoof("ugv2", "spoofer", -80.0, (3.0, 3.0, 0.0), 12.0, 2.0),
]
TYPES = {"string": str, "number": (int, float), "integer": int, "boolean": bool,
         "array": list, "object": dict, "null": type(None)}


def valid(schema: dict, doc) -> bool:
    """A validator of the JSON Schema subset the codec's schemas use."""
    if "const" in schema and doc != schema["const"]:
        return False
    if "enum" in schema and doc not in schema["enum"]:
        return False
    if "type" in schema:
        kinds = schema["type"] if isinstance(schema["type"], list) else [schema["type"]]
        if not any(isinstance(doc, TYPES[k]) and not (k != "boolean" and isinstance(doc, bool))
                   for k in kinds):
            return False
    if isinstance(doc, list):
        if not schema.get("minItems", 0) <= len(doc) <= schema.get("maxItems", 1 << 30):
            return False
        return all(valid(schema.get("items", {}), x) for x in doc)
    if isinstance(doc, dict):
        if any(k not in doc for k in schema.get("required", [])):
            return False
        props, extra = schema.get("properties", {}), schema.get("additionalProperties", True)
        for k, v in doc.items():
            sub = props.get(k, extra)
            if sub is False or (isinstance(sub, dict) and not valid(sub, v)):
                return False
    return True


def test_every_kind_has_a_schema_naming_every_field():
    assert {type(e) for e in EXAMPLES} == set(PAYLOADS.values())
    for cls in PAYLOADS.values():
        schema = json_schema(cls)
        assert schema == json_schema(cls.KIND)
        assert schema["title"] == cls.__name__ and schema["additionalProperties"] is False
        assert set(schema["required"]) == {f.name for f in fields(cls)} | {"v", "kind"}
        json.dumps(schema)  # serialisable
    with pytest.raises(PayloadError):
        json_schema("nonsense")


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda e: type(e).KIND)
def test_schema_agrees_with_the_codec(example):
    schema = json_schema(type(example))
    doc = json.loads(encode(example))
    assert valid(schema, doc)
    first = next(iter(f.name for f in fields(example)))
    mutations = [dict(doc, v=2), dict(doc, kind="other"), dict(doc, surplus=1),
                 {k: v for k, v in doc.items() if k != first}, dict(doc, t_s="soon"),
                 dict(doc, t_s=True)]
    for bad in mutations:
        assert not valid(schema, bad), bad
        with pytest.raises(PayloadError):
            decode(type(example), json.dumps(bad).encode())
