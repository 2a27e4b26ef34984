"""CommandCheck without ROS: future, stale and out-of-range commands are refused and counted."""

import math

from photonic_chip_node.commands import CommandCheck


def test_commands_are_applied_in_sample_order_within_the_drivers_range():
    check = CommandCheck(v_max=10.0)
    assert check.check('a', 5, 3.0, published=5) == (None, True)
    assert check.check('a', 5, 3.5, published=5) == (None, True)      # a resend
    assert check.check('a', 6, 10.0, published=7) == (None, True)     # late, not stale
    why, answers = check.check('a', 0, 3.0, published=7)              # a replayed one
    assert 'command for sample 0 after one for sample 6' in why and not answers
    why, answers = check.check('a', 9, 3.0, published=7)
    assert 'only published up to sample 7' in why and not answers
    for bad in (math.nan, -0.1, 10.5):
        why, answers = check.check('b', 7, bad, published=7)
        assert 'allowed: 0 to heater_v_max = 10 V' in why and answers   # the heater holds
    assert (check.future, check.stale, check.rejected) == (1, 1, 3)


def test_an_unreadable_command_is_counted_as_rejected():
    check = CommandCheck(v_max=10.0)
    assert 'no plain CDR' in check.unreadable()
    assert (check.rejected, check.stale, check.future) == (1, 0, 0)
