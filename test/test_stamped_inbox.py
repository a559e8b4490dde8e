"""ros/stamps.StampedInbox: a sample gets the input of its own stamp, also when the
input of the next sample is in already (the reference published a period ahead)."""

from builtin_interfaces.msg import Time
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import Header

from airbrake_ros.ros.stamps import MAX_LEAD_NS, StampedInbox, to_time_msg

PERIOD_NS = 10_000_000


def _msg(t_ns: int, value: float) -> FluidPressure:
    return FluidPressure(header=Header(stamp=to_time_msg(t_ns)), fluid_pressure=value)


def test_a_sample_gets_its_own_stamp_not_the_next_one_published_ahead():
    inbox = StampedInbox()
    inbox.add(_msg(0, 1.0))
    inbox.add(_msg(PERIOD_NS, 2.0))
    assert inbox.for_sample(0).fluid_pressure == 1.0
    assert inbox.for_sample(PERIOD_NS).fluid_pressure == 2.0
    assert inbox.newest.fluid_pressure == 2.0


def test_a_lost_input_is_waited_for_even_when_the_next_one_is_in():
    inbox = StampedInbox()
    inbox.add(_msg(2 * PERIOD_NS, 3.0))      # the one of PERIOD_NS was lost
    assert inbox.for_sample(PERIOD_NS) is None
    inbox.add(_msg(PERIOD_NS, 2.0))          # re-published after the stall
    assert inbox.for_sample(PERIOD_NS).fluid_pressure == 2.0


def test_off_grid_stamps_give_the_first_at_or_after_once_the_publisher_is_far_past():
    inbox = StampedInbox()
    inbox.add(_msg(5_000_000, 1.0))
    assert inbox.for_sample(4_000_000) is None           # may still come
    inbox.add(_msg(4_000_000 + MAX_LEAD_NS + 1, 9.0))
    assert inbox.for_sample(4_000_000).fluid_pressure == 1.0


def test_it_keeps_a_bounded_number_of_the_newest():
    inbox = StampedInbox(keep=4)
    for k in range(10):
        inbox.add(_msg(k * PERIOD_NS, float(k)))
    assert inbox.for_sample(9 * PERIOD_NS).fluid_pressure == 9.0
    assert inbox.for_sample(6 * PERIOD_NS).fluid_pressure == 6.0
    assert inbox.for_sample(5 * PERIOD_NS) is None        # dropped: only 4 kept
    assert isinstance(inbox.newest.header.stamp, Time)
