"""Jamming and flooding verdicts from the radios' tables: links both ends stop hearing, and
robots silent both ways. Truth is written out in detection_truth.py (the link law
by hand, noise-free tables at the law's weights)."""

import numpy as np
import pytest
from detection_truth import LINKS, TEAMS, field, true_weights

from groundstation.model.silence_detection import detect_flooding, detect_jamming, expected_links

#   0 ---1.5 m--- 1          same team: w(1.5) = 0.29 (clearly up)
#   |                        0-2 same team at 2.9 m: w = 0.0087 (an edge link)
#   2 (2.9 m from 0)         3 a UGV 1.2 m under 1: w = 1
LINE = np.array([[0.0, 0.0, 3.0], [1.5, 0.0, 3.0], [0.0, 2.9, 3.0], [1.5, 0.0, 1.8]])
LINE_TEAMS = np.array([0, 0, 0, 1])


def line_tables():
    w = true_weights(LINE, LINE_TEAMS)
    return w.copy()  # noise-free tables: every in-range link heard at its weight


def test_a_clearly_up_link_that_neither_end_hears_is_jammed():
    q = line_tables()
    q[0, 1] = q[1, 0] = 0.0
    assert detect_jamming(LINE, q, LINE_TEAMS, LINKS) == [(0, 1)]


def test_a_weak_edge_link_unheard_or_a_link_heard_one_way_is_not_jammed():
    q = line_tables()
    q[0, 2] = q[2, 0] = 0.0  # w = 0.009 < 0.1: fading, not jamming
    q[1, 3] = 0.0  # 1 no longer hears 3, but 3 still hears 1
    assert detect_jamming(LINE, q, LINE_TEAMS, LINKS) == []


def test_links_of_an_ignored_robot_or_of_one_going_quiet_are_not_judged():
    q = line_tables()
    q[1, :] = q[:, 1] = 0.0  # robot 1 flooded: its links to 0 and 3 are silent
    assert detect_jamming(LINE, q, LINE_TEAMS, LINKS, ignore=[1]) == []
    assert detect_jamming(LINE, q, LINE_TEAMS, LINKS) == []  # both its predicted links: quiet


@pytest.mark.parametrize("seed", range(5))
def test_a_robot_losing_most_of_its_links_is_going_quiet_one_lost_link_is_jammed(seed):
    """While a flood's tables fade, a robot has lost most of its links but still hears one:
    not a jammed link (a jammer silences one link, both ends hear their others)."""
    x, w, _ = field(seed)
    up = expected_links(x, TEAMS, LINKS)
    i = int(np.argmax(up.sum(axis=1)))
    nb = np.flatnonzero(up[i])
    assert len(nb) >= 4, nb  # the best-linked robot of the field
    q = w.copy()
    for j in nb[:-1]:  # all but one of its predicted links silent, both ways
        q[i, j] = q[j, i] = 0.0
    assert not [p for p in detect_jamming(x, q, TEAMS, LINKS) if i in p]
    q = w.copy()
    j = int(nb[0])
    q[i, j] = q[j, i] = 0.0  # one link cut
    assert (min(i, j), max(i, j)) in detect_jamming(x, q, TEAMS, LINKS)


def test_a_live_robot_silent_both_ways_with_predicted_links_is_flooded():
    q = line_tables()
    q[1, :] = q[:, 1] = 0.0
    up = expected_links(LINE, LINE_TEAMS, LINKS)
    assert up[0, 1] and up[1, 3] and not up[0, 2]
    assert detect_flooding(q, np.ones(4, bool), up) == [1]
    assert detect_flooding(q, np.array([True, False, True, True]), up) == []  # C2 gone: lost


def test_silence_one_way_or_without_predicted_links_is_not_flooding():
    q = line_tables()
    q[1, :] = 0.0  # 1 hears no one, but 0 and 3 still hear it
    up = expected_links(LINE, LINE_TEAMS, LINKS)
    assert detect_flooding(q, np.ones(4, bool), up) == []
    far = np.vstack([LINE, [[30.0, 0.0, 3.0]]])  # robot 4 out of everyone's range
    q5 = np.zeros((5, 5))
    q5[:4, :4] = line_tables()
    up5 = expected_links(far, np.append(LINE_TEAMS, 0), LINKS)
    assert detect_flooding(q5, np.ones(5, bool), up5) == []
