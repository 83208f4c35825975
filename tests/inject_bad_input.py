"""Publish one malformed message of each kind into a running graph (used by test_graph)."""
import math
import sys
import time

import rclpy
from bci_msgs.msg import Action, Feedback, Query, State, Weights
from bci_sim.node_utils import STREAM_QOS
from sensor_msgs.msg import JointState


def main() -> int:
    rclpy.init()
    node = rclpy.create_node("injector", namespace="/bci")
    # subscribers to wait for: the nodes plus the recorder
    readers = {"state": 3, "action": 2, "feedback_raw": 2, "query": 2, "feedback": 2, "hf/weights": 3, "joint_states": 2}
    bad = [
        ("state", State(episode=0, step=1, observation=[math.nan] * 9)),          # NaN in a state
        ("state", State(episode=0, step=1, observation=[0.0] * 4)),               # wrong length
        ("action", Action(episode=0, step=0, action=9)),                          # action out of range
        ("feedback_raw", Feedback(query_id=999999, label=1, probability=0.7)),    # unknown query
        ("query", Query(query_id=999998, state_id=10**7, action=1)),             # state outside the grid
        ("feedback", Feedback(query_id=999997, label=5, observation=[0.0] * 9)),  # label not 0/1
        ("hf/weights", Weights(policy_id="hf", version=10**6, names=["w"], ndims=[1], shapes=[3],
                               data=[0.0] * 3)),                                   # wrong layout
        ("joint_states", JointState(name=["elbow"], position=[math.nan])),        # another robot's joints, NaN
    ]
    pubs = {topic: node.create_publisher(type(msg), topic, STREAM_QOS) for topic, msg in bad}
    deadline = time.time() + 20
    while any(p.get_subscription_count() < readers[t] for t, p in pubs.items()) and time.time() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    for topic, msg in bad:
        pubs[topic].publish(msg)
    end = time.time() + 1.0  # let reliable delivery finish before the node goes away
    while time.time() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
