"""Lockstep bookkeeping without ROS: answers, the recorder window, held sections."""

from photonic_chip_node.lockstep import Lockstep


def test_the_next_sample_waits_for_every_expected_answer():
    book = Lockstep(1000.0, ('a', 'b'))
    book.published(0)
    assert not book.complete() and book.missing() == ('a', 'b')
    assert book.command('a', book.sample) is False
    assert book.missing() == ('b',) and not book.complete()
    book.command('b', book.sample)
    assert book.complete()


def test_a_gone_section_is_held_and_waited_for_again_after_its_next_answer():
    book = Lockstep(1000.0, ('a', 'b', 'c'))
    book.published(0)
    book.command('a', book.sample)
    assert book.hold(['b', 'x']) == ('b',)   # 'x' is not expected
    assert book.hold(['b']) == ()            # held once
    assert book.missing() == ('c',)
    book.command('c', book.sample)
    assert book.complete()
    book.published(1)
    assert book.missing() == ('a', 'c') and book.holding == {'b'}
    book.command('a', book.sample)
    book.command('c', book.sample)
    assert book.complete()                    # without b
    assert book.command('b', 0) is False      # an answer from before it was held
    assert book.command('b', 1) is True       # back, late or not: waited for from sample 2
    book.published(2)
    assert book.missing() == ('a', 'b', 'c') and not book.holding


class FakeClock:
    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def test_with_every_section_held_the_chip_waits_out_the_timeout():
    book = Lockstep(1000.0, ('a', 'b'), hold_after_silence_s=3.0, clock=FakeClock())
    book.published(0)
    book.hold(['a'])
    assert not book.complete()
    book.command('b', 0)
    assert book.complete()                    # b answers: no waiting for a
    book.published(1)
    book.hold(['b'])                          # now nobody answers
    assert not book.waiting and not book.complete()
    assert book.command('a', 1)               # a is back: waited for from sample 2
    book.published(2)
    assert not book.complete()
    book.command('a', 2)
    assert book.complete()
    assert Lockstep(1000.0, ()).complete()   # a chip without sections runs free


def test_a_section_is_held_once_silent_for_hold_after_silence_s():
    clock = FakeClock()
    book = Lockstep(1000.0, ('a', 'b'), hold_after_silence_s=3.0, clock=clock)
    for sample in range(3):
        book.published(sample)
        book.command('a', book.sample)
        clock.now += 1.0
        assert book.timed_out() == ()        # b silent for 1 s, 2 s, then 1 s again:
        if sample == 1:
            book.command('b', sample - 1)    # a late answer ends the silence too
    assert book.holding == set()
    book.published(3)
    book.command('a', book.sample)
    clock.now += 1.9
    assert book.timed_out() == ()              # 2.9 s since sample 2 went out
    clock.now += 0.1
    assert book.timed_out() == ('b',)
    assert book.complete() and book.holding == {'b'}


def test_a_lossy_section_that_misses_many_timeouts_in_a_row_is_not_held():
    """A live section over a lossy link: 20 ms timeouts missed in a row, answers between."""
    clock = FakeClock()
    book = Lockstep(1000.0, ('a',), hold_after_silence_s=3.0, clock=clock)
    for sample in range(1000):
        book.published(sample)
        clock.now += 0.02
        if sample % 10 == 9:
            book.command('a', sample)
        else:
            assert book.timed_out() == ()
    assert not book.holding


def test_silence_counts_only_while_the_chip_waits():
    """A pause between samples (max_samples, a slow recorder) is not silence."""
    clock = FakeClock()
    book = Lockstep(1000.0, ('a',), hold_after_silence_s=3.0, clock=clock)
    book.published(0)
    book.command('a', 0)
    clock.now += 100.0
    book.published(1)
    clock.now += 1.0
    assert book.timed_out() == ()


def test_held_sections_no_longer_expected_are_dropped():
    book = Lockstep(1000.0, ('a', 'b'))
    book.published(0)
    book.hold(['b'])
    book.expect(['a'])
    assert not book.holding and book.missing() == ('a',)
    book.expect(['a', 'b'])
    assert book.missing() == ('a', 'b')


def test_the_recorder_window_holds_the_next_sample_until_the_recorder_caught_up():
    book = Lockstep(1000.0, (), recorder_window=2)
    for sample in range(2):
        book.published(sample)
        assert book.complete()
    book.published(2)
    assert not book.complete()                # sample 3 needs the recorder to hold sample 0
    book.recorded(book.sample_time_ns(0))
    assert book.complete() and book.recorded_sample() == 0
