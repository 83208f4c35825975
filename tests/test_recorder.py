"""Stopping a run loses none of its last messages, over real DDS: a node that stops first waits
until its readers have what it published (a writer that goes takes unacknowledged data with
it), and the recorder, stopped last, writes what its readers hold before it closes the log."""
import pathlib
import signal
import subprocess
import time

import rclpy
from ament_index_python.packages import get_package_prefix
from bci_learning.run_summary import read_topics
from bci_sim.node_utils import STREAM_QOS, BciNode
from graph_run import own_domain
from std_msgs.msg import UInt32

BURST = 200


def test_a_burst_published_just_before_the_stop_is_all_in_the_log(tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", own_domain())
    exe = pathlib.Path(get_package_prefix("bci_learning"), "lib", "bci_learning", "recorder")
    recorder = subprocess.Popen([str(exe), "--ros-args", "-r", "__ns:=/bci", "-p", f"run_dir:={tmp_path}"],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rclpy.init(args=["--ros-args", "-r", "__ns:=/bci"])
    try:
        node = BciNode("burst")
        pub = node.create_publisher(UInt32, "burst", STREAM_QOS)
        deadline = time.time() + 30
        while pub.get_subscription_count() == 0:  # the recorder found the topic and subscribed
            assert time.time() < deadline and recorder.poll() is None, "the recorder never subscribed"
            rclpy.spin_once(node, timeout_sec=0.05)
        for i in range(BURST):
            pub.publish(UInt32(data=i))
        node.on_shutdown()  # what every node does when the launcher stops it, the recorder last
        node.destroy_node()
        recorder.send_signal(signal.SIGINT)
        out = recorder.communicate(timeout=30)[0]
    finally:
        rclpy.shutdown()
    assert recorder.returncode == 0, out
    assert [m.data for _, m in read_topics(tmp_path)["burst"]] == list(range(BURST)), out
    assert read_topics(tmp_path)["diagnostics"], out  # the burst node's last counters too
