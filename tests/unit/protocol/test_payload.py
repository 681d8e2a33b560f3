"""The payload engine over every registered kind: round trips, every malformed case, fuzzed decode."""

import json

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from payload_examples import EXAMPLES, PLAN, SPOOF, STATE, TRACK

from groundstation.protocol import all_payloads
from groundstation.protocol.payload import PayloadError, decode, encode
from groundstation.protocol.picture import decode_picture
from groundstation.protocol.sim import Jam
from groundstation.protocol.swarm import Command, Setpoint

KINDS = sorted(all_payloads())


@pytest.mark.parametrize("obj", EXAMPLES, ids=lambda o: type(o).__name__)
def test_round_trip(obj):
    data = encode(obj)
    assert isinstance(data, bytes)
    assert decode(obj.KIND, data) == obj
    assert decode(type(obj), data) == obj
    assert json.loads(data)["v"] == 1


def test_every_kind_has_an_example():
    assert {type(o) for o in EXAMPLES} == {s.cls for s in all_payloads().values()}
    assert KINDS == ["adversary", "alert", "beacon", "clock", "cmd", "estimator", "gnss", "jam",
                     "plan", "setpoint", "state", "track", "truth"]


def doc_of(obj):
    return json.loads(encode(obj))


def raw(doc):
    return json.dumps(doc).encode()


def mutated(obj, **changes):
    d = doc_of(obj)
    for k, v in changes.items():
        if v is KeyError:
            del d[k]
        else:
            d[k] = v
    return raw(d)


MALFORMED = [
    ("state", b"", "malformed JSON"),
    ("state", b"\xff\xfe", "UTF-8"),
    ("state", b"[1, 2]", "JSON object"),
    ("state", b'{"v": 1, "kind": "state", "t_s": NaN}', "non-finite"),
    ("state", b'{"v": 1, "kind": "state", "t_s": Infinity}', "non-finite"),
    ("state", mutated(STATE, v=2), "version"),
    ("state", mutated(STATE, v=True), "version"),
    ("state", mutated(STATE, v=KeyError), "version"),
    ("state", mutated(STATE, kind="truth"), "kind"),
    ("state", mutated(STATE, vehicle_id=KeyError), "missing field 'vehicle_id'"),
    ("state", mutated(STATE, extra=1), "unknown field"),
    ("state", mutated(STATE, vehicle_id=7), "string"),
    ("state", mutated(STATE, vehicle_id=""), "string"),
    ("state", mutated(STATE, t_s="1.0"), "number"),
    ("state", mutated(STATE, t_s=True), "number"),
    ("state", mutated(STATE, t_s=10**400), "range"),
    ("state", mutated(STATE, position_enu_m=[1.0, 2.0]), "[x, y, z]"),
    ("state", mutated(STATE, position_enu_m=[1.0, 2.0, 3.0, 4.0]), "[x, y, z]"),
    ("state", mutated(STATE, position_enu_m=[1.0, None, 3.0]), "number"),
    ("state", mutated(STATE, position_enu_m="abc"), "[x, y, z]"),
    ("state", mutated(STATE, fix_type=3.0), "integer"),
    ("state", mutated(STATE, armed=1), "true or false"),
    ("state", mutated(STATE, neighbours=[["ugv2", 0.4]]), "object"),
    ("state", mutated(STATE, neighbours={"ugv2": 1.5}), "outside"),
    ("state", mutated(STATE, neighbours={"ugv2": "x"}), "number"),
    ("state", mutated(STATE, neighbours={"": 0.2}), "string"),
    ("cmd", mutated(Command("arm", 0.0), command="fly"), "expected one of"),
    ("jam", mutated(Jam(), links=[["a"]]), "[id, id]"),
    ("jam", mutated(Jam(), links=[["a", "a"]]), "two different"),
    ("jam", mutated(Jam(), links="ab"), "expected a list"),
    ("jam", mutated(Jam(), nodes=[1]), "string"),
    ("jam", mutated(Jam(), until_t_s="soon"), "number"),
    ("gnss", mutated(SPOOF, power_dbm=None), "number"),
    ("state", mutated(STATE, mode="cruise"), "expected one of"),
    ("track", mutated(TRACK, healthy="yes"), "true or false"),
    ("track", mutated(TRACK, mode="fly"), "expected one of"),
    ("plan", mutated(PLAN, k=1.5), "integer"),
    ("plan", mutated(PLAN, status=""), "string"),
    ("plan", mutated(PLAN, setpoints={"ugv1": [0, 0]}), "[x, y, z]"),
    ("plan", mutated(PLAN, lost="ugv2"), "list"),
    ("setpoint", b"{" * 30000, "malformed JSON"),
    ("setpoint", b"[" * 30000 + b"]" * 30000, "malformed JSON"),
    ("setpoint", b" " * 70000, "too large"),
    ("setpoint", b'{"v": 1, "kind": "setpoint", "t_s": 1e999, "position_enu_m": [0,0,0]}',
     "finite"),
    ("setpoint", b"1" * 5000, "malformed JSON"),
]


@pytest.mark.parametrize(("kind", "data", "reason"), MALFORMED)
def test_malformed_raises_payload_error_with_reason(kind, data, reason):
    with pytest.raises(PayloadError, match=None) as info:
        decode(kind, data)
    assert reason in str(info.value)
    assert isinstance(info.value, ValueError)


def test_truncated_payloads_all_rejected():
    for obj in EXAMPLES:
        data = encode(obj)
        for n in range(len(data)):
            with pytest.raises(PayloadError):
                decode(obj.KIND, data[:n])


def test_unknown_kind_and_unencodable():
    with pytest.raises(PayloadError, match="unknown payload kind"):
        decode("nope", b"{}")
    with pytest.raises(PayloadError):
        encode(Setpoint((float("nan"), 0.0, 0.0), 0.0))
    with pytest.raises(PayloadError):
        encode(Command("launch", 0.0))
    with pytest.raises(PayloadError, match="unknown payload kind"):
        encode(object())


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=12), inner,
                                                                max_size=6),
    max_leaves=20,
)


@settings(max_examples=300, deadline=None)
@given(kind=st.sampled_from(KINDS), data=st.binary(max_size=200))
def test_fuzz_bytes_never_raise_anything_else(kind, data):
    try:
        decode(kind, data)
    except PayloadError:
        pass


@settings(max_examples=300, deadline=None)
@given(obj=st.sampled_from(EXAMPLES), key=st.sampled_from(
    ["v", "kind", "vehicle_id", "t_s", "position_enu_m", "neighbours", "links", "nodes",
     "until_t_s", "command", "armed", "power_dbm", "setpoints", "status", "k", "healthy"]),
       value=json_values)
def test_fuzz_field_values_never_raise_anything_else(obj, key, value):
    d = doc_of(obj)
    d[key] = value
    try:
        data = json.dumps(d).encode()
    except ValueError:
        return
    try:
        back = decode(obj.KIND, data)
    except PayloadError:
        return
    assert type(back) is type(obj)
    assert decode(obj.KIND, encode(back)) == back  # whatever is accepted re-encodes


def test_picture_decodes_either_kind_and_refuses_the_others():
    assert decode_picture(encode(TRACK)) == TRACK
    assert decode_picture(encode(PLAN)) == PLAN
    with pytest.raises(PayloadError, match="unknown payload kind"):
        decode_picture(encode(STATE))
    with pytest.raises(PayloadError):
        decode_picture(b"\x00")
