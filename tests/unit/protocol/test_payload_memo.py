"""Decoding is a pure function of the bytes, so a process decodes each sample once however
many of its readers receive it: the same bytes give the very same (frozen) object, and a
refusal is raised again, with the same reason, every time."""

from __future__ import annotations

import pytest

from groundstation.protocol.payload import PayloadError, decode, decode_any, encode
from groundstation.protocol.picture import Alert, PictureTrack, PlanRecord, decode_picture
from groundstation.protocol.sim import Truth


def truth(x: float) -> bytes:
    return encode(Truth(vehicle_id="uav1", team="uav", t_s=1.0, position_enu_m=(x, 0.0, 2.0),
                        velocity_enu_m_s=(0.0, 0.0, 0.0)))


def test_the_same_bytes_decode_to_the_same_object_and_other_bytes_to_their_own():
    a, b = decode(Truth, truth(1.0)), decode(Truth, bytearray(truth(1.0)))
    assert a is b and a.position_enu_m == (1.0, 0.0, 2.0)
    assert decode(Truth, truth(2.0)).position_enu_m == (2.0, 0.0, 2.0)


def test_a_refusal_is_raised_each_time_with_its_reason():
    bad = truth(1.0).replace(b'"uav1"', b'7')
    reasons = []
    for _ in range(3):
        with pytest.raises(PayloadError) as err:
            decode(Truth, bad)
        reasons.append(str(err.value))
    assert len(set(reasons)) == 1 and "vehicle_id" in reasons[0]


def test_a_payload_read_as_another_kind_is_refused_though_it_decoded_as_its_own():
    data = truth(3.0)
    assert decode(Truth, data).position_enu_m[0] == 3.0
    with pytest.raises(PayloadError):
        decode_picture(data)
    with pytest.raises(PayloadError):
        decode_any(data, (PictureTrack, PlanRecord, Alert))
