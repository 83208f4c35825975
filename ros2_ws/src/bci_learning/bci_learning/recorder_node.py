"""recorder: writes every topic of the run's namespace into runs/<id>/run.mcap.

Topics are discovered as publishers appear and subscribed with the QoS they offer, in
raw mode: the recorder stores the CDR bytes as they came and never deserialises them.
With `foxglove_port` set it also serves the same bytes live to the Foxglove app over the
Foxglove WebSocket protocol (foxglove-sdk), with the same ros2msg schemas as the log.
"""
import importlib
import time

from bci_sim.node_utils import BciNode, run
from bci_sim.reaching import ReachingConfig
from bci_sim.scene import package_asset
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .mcap_log import RunLog

INFINITE_SEC, INFINITE_NSEC = 2147483647, 4294967295


def message_class(type_name: str):
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def duration_dict(d) -> dict:
    ns = d.nanoseconds
    if ns <= 0 or ns >= INFINITE_SEC * 10**9:
        return {"sec": INFINITE_SEC, "nsec": INFINITE_NSEC} if ns else {"sec": 0, "nsec": 0}
    return {"sec": ns // 10**9, "nsec": ns % 10**9}


def qos_dict(q) -> dict:
    return {"history": q.history.name.lower(), "depth": q.depth, "reliability": q.reliability.name.lower(),
            "durability": q.durability.name.lower(), "deadline": duration_dict(q.deadline),
            "lifespan": duration_dict(q.lifespan), "liveliness": q.liveliness.name.lower(),
            "liveliness_lease_duration": duration_dict(q.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": q.avoid_ros_namespace_conventions}


class RecorderNode(BciNode):
    events_executor = False  # drain() spins run()'s executor from on_shutdown: the EventsExecutor fails there

    def __init__(self):
        super().__init__("recorder", ["bad_topic"])
        self.declare_parameter("run_dir", "runs/latest")
        self.declare_parameter("flush_period_s", 0.5, above=0.0)  # what a killed recorder can lose
        self.declare_parameter("foxglove_port", 0, at_least=0, at_most=65535)  # 0: no live view
        self.declare_parameter("foxglove_host", "127.0.0.1")
        self.declare_parameter("urdf", ReachingConfig.urdf)  # the run's robot: the live view serves its meshes
        run_dir = self.get_parameter("run_dir").value
        try:
            self.log = RunLog(run_dir)
        except FileExistsError:  # a recorder started by hand on a run's params: that run's log stays
            raise ValueError(f"run_dir {run_dir} already holds a run.mcap, which a recorder never writes over; "
                             f"give it a new run_dir") from None
        config = self.log.dir / "config.yaml"  # written by the launcher: the log carries its own config
        if config.exists():
            self.log.add_metadata("bci_run", {"config_yaml": config.read_text()})
        self.prefix = self.get_namespace().rstrip("/") + "/"
        self.live, self.live_channels = None, {}
        port = self.get_parameter("foxglove_port").value
        if port:
            import foxglove
            self.foxglove = foxglove
            urdf = self.get_parameter("urdf").value
            self.live = foxglove.start_server(name="bci", host=self.get_parameter("foxglove_host").value, port=port,
                                              asset_handler=lambda uri: package_asset(uri, urdf))
            self.get_logger().info(f"Foxglove live view on ws://{self.get_parameter('foxglove_host').value}:{port}")
        self.subscriptions_by_topic, self.refused = {}, set()
        self.create_timer(0.1, self.discover)
        self.create_timer(self.get_parameter("flush_period_s").value, self.flush)
        self.get_logger().info(f"recording {self.prefix}* into {self.log.path}")

    def discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if not topic.startswith(self.prefix) or topic in self.subscriptions_by_topic or topic in self.refused:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            try:
                if len(types) != 1:
                    raise ValueError(f"{len(types)} types on one topic: {types}")
                msg_class = message_class(types[0])
                self.log.add_topic(topic, types[0], [qos_dict(p.qos_profile) for p in publishers])
            except (ImportError, AttributeError, ValueError, FileNotFoundError, KeyError) as err:
                self.refused.add(topic)
                self.counters.reject("bad_topic", f"not recording {topic}: {err}")
                continue
            except OSError as err:
                self.cannot_write(err)
                return
            if self.live is not None:
                full = self.log.topics[topic]["type"]
                schema = self.foxglove.Schema(name=full, encoding="ros2msg", data=self.log.definitions[full].encode())
                self.live_channels[topic] = self.foxglove.Channel(topic, schema=schema, message_encoding="cdr")
            self.subscriptions_by_topic[topic] = self.create_subscription(
                msg_class, topic, self.writer_for(topic), self.subscriber_qos(publishers), raw=True)

    @staticmethod
    def subscriber_qos(publishers) -> QoSProfile:
        """The strongest QoS every publisher offers (a stronger request would not match)."""
        reliable = all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers)
        latched = all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers)
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                          reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def writer_for(self, topic: str):
        def write(data: bytes, info) -> None:
            if self.log.closed:  # it could not write: nothing goes in after a record that may be torn
                return
            now = self.get_clock().now().nanoseconds
            try:
                self.log.write(topic, data, now, info["source_timestamp"])
            except OSError as err:
                self.cannot_write(err)
                return
            if topic in self.live_channels:
                self.live_channels[topic].log(bytes(data), log_time=now)
        return write

    def flush(self) -> None:
        if not self.log.closed:
            try:
                self.log.flush()
            except OSError as err:
                self.cannot_write(err)

    def cannot_write(self, err: OSError) -> None:
        """A full disk: stop recording, keep what was flushed, and stop the run (the launcher
        names this node) rather than go on with nothing to show for it."""
        self.log.abandon()
        self.fail(f"cannot write {self.log.path}: {err}. Stopped recording: the log holds what was flushed "
                  f"before, which scripts/inspect_log.py reads as it is; the launcher rewrites it as a "
                  f"finished bag if there is room (else: scripts/inspect_log.py recover RUN_DIR, once there is)")

    def written(self) -> int:
        return sum(t["count"] for t in self.log.topics.values())

    def drain(self, quiet_s: float = 0.2, limit_s: float = 3.0) -> None:
        """Write what the readers already hold before the log closes: on a loaded machine a run's
        last messages (the learner's final stats, the DONE phase) can still be queued when the
        launcher stops the recorder. Until nothing new came for quiet_s, at most limit_s."""
        start = last = time.monotonic()
        count = self.written()
        while time.monotonic() - last < quiet_s and time.monotonic() - start < limit_s:
            self.executor.spin_once(timeout_sec=0.02)  # run()'s executor, still valid
            now_count = self.written()
            if now_count != count:
                count, last = now_count, time.monotonic()

    def on_shutdown(self) -> None:
        super().on_shutdown()
        if not self.log.closed:  # else cannot_write() has said what there is
            self.drain()
            try:
                self.log.close()
                self.get_logger().info(f"wrote {self.written()} messages on {len(self.log.topics)} topics "
                                       f"to {self.log.path}")
            except OSError as err:
                self.cannot_write(err)
        if self.live is not None:
            self.live.stop()


def main(args=None):
    run(RecorderNode, args)
