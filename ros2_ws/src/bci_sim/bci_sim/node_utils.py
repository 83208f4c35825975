"""Shared shell pieces of every node: QoS profiles, rejection counters, spinning.

Only node modules import this (it imports rclpy); the cores never do.
"""
import math
import os
import signal
import sys
import threading
import time

import rclpy
from bci_msgs.msg import Phase
from rclpy.signals import SignalHandlerOptions
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .tasks import make_env

# Step traffic: reliable, and kept for late joiners so that no first message is lost
# to discovery timing (a reader that matches late still gets it).
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Latest-value topics (weights, phase): a late joiner gets the newest one at once.
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# ... and a reader of them that wants the newest only (the writer sends its whole history)
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
SENSOR_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def phase_after_hf(rl_steps: int) -> int:
    """The phase that follows the HF phase, whichever node ends it: RL, or the end of a run without RL steps."""
    return Phase.PHASE_RL if rl_steps > 0 else Phase.PHASE_DONE


class Counters:
    """Named counters of a node (rejected input, ...), published as diagnostics."""

    def __init__(self, node, names):
        self.node = node
        self.values = {name: 0 for name in names}
        self.level, self.message = DiagnosticStatus.OK, "running"
        self.publisher = node.create_publisher(DiagnosticArray, "diagnostics", LATCHED_QOS)
        node.create_timer(1.0, self.publish)

    def set_status(self, level: bytes, message: str) -> None:
        """The node's state as its diagnostics say it (OK, or WARN while it cannot yet do its
        work: the launcher starts a run once every node says OK); a change goes out at once."""
        if (level, message) != (self.level, self.message):
            self.level, self.message = level, message
            self.publish()

    def reject(self, counter: str, why: str) -> None:
        """Input refused: counted and logged as fault() does."""
        self.fault(counter, why, "rejected")

    def fault(self, counter: str, why: str, what: str = "") -> None:
        """Count it; log the first 10 of each kind, then every 100th (a flood would bury the log)."""
        n = self.values[counter] = self.values.get(counter, 0) + 1
        if n <= 10 or n % 100 == 0:
            more = " (from here on every 100th is logged, all are counted)" if n == 10 else ""
            label = f"{what} ({counter} #{n})" if what else f"{counter} #{n}"
            self.node.get_logger().error(f"{label}: {why}{more}")

    def add(self, counter: str, n: int = 1) -> None:
        self.values[counter] = self.values.get(counter, 0) + n

    def publish(self) -> None:
        status = DiagnosticStatus(level=self.level, name=self.node.get_fully_qualified_name(), message=self.message)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in self.values.items()]
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.publisher.publish(msg)


class BciNode(Node):
    """A node with rejection counters and a hook that runs before it is destroyed."""

    # rclpy's EventsExecutor (experimental in Jazzy) runs callbacks off middleware events instead
    # of rebuilding a wait set for every spin: a graph step (sim -> actor -> arbiter -> sim) takes
    # about half the time (README, "Measured figures"). BCI_EXECUTOR=single in the environment goes back
    # to the SingleThreadedExecutor.
    events_executor = True

    def __init__(self, name: str, counters=()):
        super().__init__(name)
        self.counters = Counters(self, counters)
        self.exit_code = None  # set by fail(): run() then stops the node as on a signal

    def declare_parameter(self, name, value=None, *args, at_least=None, above=None, at_most=None, one_of=None,
                          **kwargs):
        """rclpy's, refusing a NaN or an infinity (.nan, .inf in a params file: either passes
        every range check, as nan <= 0 is False, and a run given one stalls), a number outside
        the bounds given and a name not one_of those given: a node started by hand, without the
        launcher's checks, says which in a line rather than dividing by a zero rate, waiting
        forever or ending in a KeyError."""
        parameter = super().declare_parameter(name, value, *args, **kwargs)
        v = parameter.value
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"{name} {v}: must be finite")
        if one_of is not None and v not in one_of:
            raise ValueError(f"{name} {v!r}: one of {', '.join(map(repr, one_of))}")
        for bound, outside, says in ((at_least, lambda b: v < b, ">="), (above, lambda b: v <= b, ">"),
                                     (at_most, lambda b: v > b, "<=")):
            if bound is not None and outside(bound):
                raise ValueError(f"{name} {v}: must be {says} {bound}")
        return parameter

    def fail(self, why: str, exit_code: int = 1) -> None:
        """Stop: this node cannot do its work (the recorder's disk is full). It shuts down as on a
        signal and exits with exit_code, so that the launcher names it, with `why` last in its log."""
        self.get_logger().error(why)
        self.exit_code = exit_code

    def declare_config(self, config_class):
        """Every field of a core's config dataclass as a ROS parameter (its default as the
        default) -> the config built from the parameters' values."""
        defaults = config_class()
        for name in defaults.__dataclass_fields__:
            self.declare_parameter(name, getattr(defaults, name))
        return config_class(**{n: self.get_parameter(n).value for n in defaults.__dataclass_fields__})

    def subscribe_phase(self, callback) -> None:
        """callback(msg) for each phase the run moves on to (HF -> RL -> DONE). A node that joins late
        gets the latched phases of several publishers (the launcher's HF, the hf_learner's RL) in
        no set order, and an earlier one after a later one is old news, not a step back: taken as
        one, it stopped an RL actor's sim that had just started, and the restarted actors with it."""
        self.run_phase = Phase.PHASE_WAITING

        def on_phase(msg: Phase) -> None:
            if msg.phase > self.run_phase:
                self.run_phase = msg.phase
                callback(msg)
        self.create_subscription(Phase, "phase", on_phase, LATCHED_QOS)

    def declare_task(self, **params):
        """The parameters `task` and `urdf` (empty: the task's own robot) -> the task's env, with
        `params` (seed, reward). Every node that judges states by the task's table (the oracle's
        truth, the evaluator's SPL, the learners' input scaling) builds the sim's: a run with
        another robot has other reachable cells and shortest paths."""
        task = self.declare_parameter("task", "reaching").value
        return make_env(task, urdf=self.declare_parameter("urdf", "").value, **params)

    def declare_seed(self) -> int:
        """The run's seed; ROS refuses a negative one at start-up (numpy's generators take none)."""
        at_least_0 = IntegerRange(from_value=0, to_value=2 ** 63 - 1, step=1)
        return self.declare_parameter("seed", 0, ParameterDescriptor(description="the run's seed",
                                                                     integer_range=[at_least_0])).value

    def on_shutdown(self) -> None:
        self.counters.publish()
        self.wait_for_readers()

    def wait_for_readers(self, timeout_s: float = 3.0) -> None:
        """Before the node goes, its reliable publishers' last messages reach their readers (the
        launcher stops the recorder last): a writer that goes first takes what was not yet
        acknowledged with it, such as a learner's final stats, and an acknowledgement can take a
        second or two (tests/test_recorder.py). A reader that died never answers: at most
        timeout_s in all."""
        deadline = time.monotonic() + timeout_s
        unacked = [p.topic_name for p in self.publishers
                   if not p.wait_for_all_acked(Duration(nanoseconds=max(0, int((deadline - time.monotonic()) * 1e9))))]
        if unacked:
            self.get_logger().warning(f"stopping with messages not every reader acknowledged in {timeout_s:g} s "
                                      f"on {', '.join(unacked)}")


def seconds(t) -> float:
    """A builtin_interfaces/Time, live or read back from a log, in seconds."""
    return t.sec + t.nanosec * 1e-9


def finite(values) -> bool:
    return all(math.isfinite(float(v)) for v in values)


def run(node_class, args=None) -> None:
    """Spin a node until SIGINT/SIGTERM or its fail(), then let it flush (context and executor
    still valid) and exit 0, or with fail()'s code. The signal only sets a flag: raised inside the
    executor's wait, an exception would leave its wait set holding the node's subscriptions, and
    the recorder could then not take what its readers hold."""
    rclpy.init(args=args if args is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        node = node_class()
    except (ValueError, ParameterException) as err:  # a parameter the core refuses: one line, not a traceback
        print(f"[{sys.argv[0].rsplit('/', 1)[-1]}] refused its parameters: {err}", file=sys.stderr)
        rclpy.shutdown()
        sys.exit(2)
    node.counters.publish()  # its first status at once, not a second on: the launcher waits for it
    if node.events_executor and os.environ.get("BCI_EXECUTOR", "events") == "events":
        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set() and rclpy.ok() and node.exit_code is None:
            executor.spin_once(timeout_sec=0.1)  # a signal is seen within 0.1 s
    except ExternalShutdownException:
        pass
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        node.on_shutdown()
        executor.remove_node(node)
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    if node.exit_code is not None:
        sys.exit(node.exit_code)
