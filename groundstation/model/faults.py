"""What attacks do to the network, as one value: robots that cannot move, links cut, robots gone."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass


def _pair(link: Iterable[int]) -> tuple[int, int]:
    i, j = (int(v) for v in link)
    return (i, j) if i < j else (j, i)


@dataclass(frozen=True)
class Faults:
    """The network's damage under the attacks in force (vehicle indices of a spec).

    ``frozen`` robots cannot move (GPS spoofing: the victim's controller believes it
    arrived); ``cut_links`` are forced to weight 0 (jamming, or links nobody hears);
    ``removed`` robots are off the network with all their links (DoS, or lost): lambda_2 is
    that of the robots that remain. A removed robot is neither frozen nor linked, so its
    links are not listed as cut. Each field is sorted and duplicate-free, a link as ``(i, j)``
    with ``i < j``, so equal damage compares (and hashes) equal.
    """

    frozen: tuple[int, ...] = ()
    cut_links: tuple[tuple[int, int], ...] = ()
    removed: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        gone = {int(i) for i in self.removed}
        object.__setattr__(self, "removed", tuple(sorted(gone)))
        object.__setattr__(self, "frozen", tuple(sorted({int(i) for i in self.frozen} - gone)))
        object.__setattr__(self, "cut_links", tuple(sorted(
            {q for q in map(_pair, self.cut_links) if not gone & set(q)})))

    def __or__(self, other: Faults) -> Faults:
        """Both damages at once."""
        return Faults(self.frozen + other.frozen, self.cut_links + other.cut_links,
                      self.removed + other.removed)

    def __bool__(self) -> bool:
        return bool(self.frozen or self.cut_links or self.removed)

    def still(self) -> set[int]:
        """Robots that do not move: the frozen and the removed."""
        return set(self.frozen) | set(self.removed)


#: No damage.
NO_FAULTS = Faults()


def union(parts: Iterable[Faults]) -> Faults:
    """All ``parts`` at once (no damage for none)."""
    out = NO_FAULTS
    for f in parts:
        out = out | f
    return out
