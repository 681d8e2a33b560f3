"""The model's vocabulary: the status of an update, as a string enum (attack kinds: model/attacks.py)."""

from __future__ import annotations

from enum import StrEnum


class UpdateStatus(StrEnum):
    """What one update slot did (results.json ``updates[].status``)."""

    MOVED = "moved"              # first solve accepted
    SHRUNK = "shrunk"            # accepted after halving the step bound
    CONNECTING = "connecting"    # disconnected network: the robots closed gaps
    KEPT = "kept"                # no acceptable step: positions unchanged (see reason)
    FROZEN = "frozen"            # nobody of the playing team may move
    IDLE = "idle"                # no team plays this slot
    NO_PLAN = "no plan received"  # drill: the playing team's plan record never arrived
