"""The JSON Schemas of the payloads are valid 2020-12 schemas that accept exactly what the codec does."""

from __future__ import annotations

import json
from dataclasses import fields

import jsonschema
import pytest
from payload_examples import EXAMPLES

from groundstation.protocol import all_payloads
from groundstation.protocol.payload import PayloadError, decode, encode, json_schema

VALIDATOR = jsonschema.Draft202012Validator


def test_every_kind_has_a_valid_schema_naming_every_field():
    specs = all_payloads()
    assert {type(e) for e in EXAMPLES} == {s.cls for s in specs.values()}
    for kind, spec in specs.items():
        schema = json_schema(spec.cls)
        VALIDATOR.check_schema(schema)  # against the 2020-12 metaschema
        assert schema == json_schema(kind)
        assert schema["title"] == spec.cls.__name__ and schema["additionalProperties"] is False
        assert set(schema["required"]) == {f.name for f in fields(spec.cls)} | {"v", "kind"}
    with pytest.raises(PayloadError):
        json_schema("nonsense")


def _mutations(doc: dict, example) -> list[dict]:
    first = fields(example)[0].name
    out = [dict(doc, v=2), dict(doc, kind="other"), dict(doc, surplus=1),
           {k: v for k, v in doc.items() if k != first}, dict(doc, t_s="soon"),
           dict(doc, t_s=True)]
    if "neighbours" in doc:
        out += [dict(doc, neighbours={"x": 1.5}), dict(doc, neighbours={"x": -0.1})]
    if "position_enu_m" in doc:
        out += [dict(doc, position_enu_m=[1.0, 2.0]), dict(doc, position_enu_m=[1, 2, 3, 4])]
    if "k" in doc:
        out += [dict(doc, k=1.5)]
    if "mode" in doc:
        out += [dict(doc, mode="cruise")]
    return out


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda e: type(e).KIND)
def test_schema_agrees_with_the_codec(example):
    validator = VALIDATOR(json_schema(type(example)))
    doc = json.loads(encode(example))
    validator.validate(doc)
    for bad in _mutations(doc, example):
        assert not validator.is_valid(bad), bad
        with pytest.raises(PayloadError):
            decode(type(example), json.dumps(bad).encode())


def test_integers_with_a_fraction_are_no_integers_but_whole_floats_are():
    """JSON Schema 2020-12 counts 3.0 as an integer; the codec is stricter (Python ints only),
    so a schema-valid 3.0 is still refused on decode: the schema never accepts less."""
    validator = VALIDATOR(json_schema("plan"))
    doc = json.loads(encode(EXAMPLES[-2]))
    assert not validator.is_valid(dict(doc, k=3.5))
    assert validator.is_valid(dict(doc, k=3.0))
    with pytest.raises(PayloadError, match="integer"):
        decode("plan", json.dumps(dict(doc, k=3.0)).encode())
