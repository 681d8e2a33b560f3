"""Faults: one value for what attacks do to the network, equal when the damage is equal."""

import networkx as nx
import numpy as np
import pytest

from groundstation.model.attacks import ATTACKS, AttackKind, TargetShape, attack_model
from groundstation.model.faults import NO_FAULTS, Faults, union
from groundstation.model.graph import lambda2


def test_the_same_damage_in_any_order_is_one_value():
    a = Faults(frozen=[3, 1, 3], cut_links=[(4, 2), (2, 4), (0, 5)], removed=[6])
    b = Faults(frozen=(1, 3), cut_links=((0, 5), (2, 4)), removed=(6,))
    assert a == b and hash(a) == hash(b)
    assert a.frozen == (1, 3) and a.cut_links == ((0, 5), (2, 4)) and a.removed == (6,)


def test_a_removed_robot_is_neither_frozen_nor_linked():
    f = Faults(frozen=[1, 2], cut_links=[(1, 2), (2, 3)], removed=[2])
    assert f == Faults(frozen=[1], cut_links=[], removed=[2])
    assert f.still() == {1, 2}


def test_union_is_both_damages_and_none_is_no_damage():
    assert union([]) == NO_FAULTS and not NO_FAULTS
    both = union([Faults(frozen=[0]), Faults(cut_links=[(1, 2)]), Faults(removed=[3])])
    assert both == Faults([0], [(1, 2)], [3]) and both
    assert Faults(frozen=[0]) | Faults(removed=[0]) == Faults(removed=[0])


def _ring(n: int) -> np.ndarray:
    a = np.zeros((n, n))
    for i in range(n):
        a[i, (i + 1) % n] = a[(i + 1) % n, i] = 1.0
    return a


@pytest.mark.parametrize("kind", list(AttackKind))
def test_each_kind_s_effect_is_what_the_paper_says_it_does(kind):
    """On the cycle C_6, checked with networkx (independent of the model's lambda_2): a
    spoofed robot stays in the network, a jammed link leaves the path P_6, a flooded robot
    leaves the path P_5."""
    a = _ring(6)
    model = attack_model(kind)
    target = (2, 3) if model.target is TargetShape.LINK else 2
    f = model.effect(target)
    g = nx.from_numpy_array(a)
    if f.cut_links:
        g.remove_edges_from(f.cut_links)
    g.remove_nodes_from(f.removed)
    want = nx.algebraic_connectivity(g, method="tracemin_lu", tol=1e-12)
    assert lambda2(a, f.cut_links, f.removed) == pytest.approx(want, abs=1e-9)
    expected = {AttackKind.GPS: 2 - 2 * np.cos(2 * np.pi / 6),  # the whole cycle
                AttackKind.JAM: 2 - 2 * np.cos(np.pi / 6),      # P_6
                AttackKind.DOS: 2 - 2 * np.cos(np.pi / 5)}      # P_5
    assert want == pytest.approx(expected[kind], abs=1e-9)
    assert (f.frozen == (2,)) == (kind is AttackKind.GPS)


def test_every_kind_has_a_row_and_an_unknown_kind_names_the_known_ones():
    assert set(ATTACKS) == set(AttackKind)
    with pytest.raises(ValueError, match="unknown attack kind 'emp'; expected gps, jam, dos"):
        attack_model("emp")
