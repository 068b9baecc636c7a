"""The DDS tests' own harness: a node spun in a thread keeps its callbacks while the test's
thread destroys entities beside it."""

import sys

import rosutil
from std_msgs.msg import Float64

#: Subscriptions made and destroyed while the executor spins. Spun by ``executor.spin`` alone
#: (before rosutil._spin_past_destroyed), the executor's thread died in 8 of 10 runs of this test.
CYCLES = 2000


def test_a_spinning_node_still_takes_messages_after_the_test_destroyed_subscriptions():
    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # the threads take turns often, so the race's window is met
    try:
        destroy_while_spinning()
    finally:
        sys.setswitchinterval(interval)


def destroy_while_spinning():
    with rosutil.spinning_node("harness_probe") as node:
        publisher = node.create_publisher(Float64, "harness_topic", 10)
        for _ in range(CYCLES):
            node.destroy_subscription(
                node.create_subscription(Float64, "harness_topic", lambda _: None, 10)
            )
        received = []
        node.create_subscription(Float64, "harness_topic", received.append, 10)
        rosutil.wait_for(lambda: publisher.get_subscription_count() == 1, 10.0, what="the match")
        rosutil.wait_for(
            lambda: received or publisher.publish(Float64(data=1.0)),
            10.0,
            what="a message after the destroys, which a dead executor thread never delivers",
        )
