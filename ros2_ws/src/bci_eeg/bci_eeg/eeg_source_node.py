"""eeg_source: streams EEG on `eeg/raw` in real time, in chunks stamped with the time of their
first sample. mode "simulated": a simulated subject (simulated_eeg) who sees every queried
action and produces an ErrP when the ground truth says it was bad; mode "replay": a
recorded BDF/EDF/FIF file, at `speed` times real time, its annotations on `eeg/markers`
(where it ends in the HF phase, so does the phase: no query after it could be answered);
mode "lsl": a live amplifier's Lab Streaming Layer stream (bci_eeg.lsl), as it comes, with
every query's onset sent back to LSL as a marker stream "<stream>-markers" for LabRecorder."""
import bisect
import pathlib

import numpy as np
from bci_msgs.msg import EegChunk, EegMarker, LearnerStats, Phase, Query
from bci_sim.node_utils import LATCHED_QOS, LATEST_QOS, SENSOR_QOS, STREAM_QOS, BciNode, phase_after_hf, run
from rclpy.exceptions import ParameterUninitializedException
from rclpy.parameter import Parameter
from rclpy.time import Time

from .events import parse_events
from .lsl import TIMEOUT_S, LslAmplifier, MarkerOutlet, connect
from .recordings import annotation_samples, joins, part_end, read_recording
from .simulated_eeg import SimulatedAmplifier
from .subjects import SUBJECTS


STALL_S = 2.0  # an LSL stream silent this long is reported
# A backlog (since the stream opened, or after a stall) goes out a few chunks a tick: 85 at once,
# at the start of an LSL run, once left 3 of them out of the recorder's log (the cause in DDS not found).
BURST_CHUNKS = 8


class RecordingStream:
    """A recording read chunk by chunk, in volts (the same read() as SimulatedAmplifier), with
    its annotations as (stream sample, description, duration) in time order.

    Where the recording joins two parts (MNE's "EDGE boundary": files concatenated, or a logged
    session whose EEG stopped for a while), its stream skips JOIN_GAP samples, as a live stream
    skips the samples that never came: the decoder restarts its filter there, as MNE's does
    offline, and refuses the epochs that touch it."""

    JOIN_GAP = 1  # any gap restarts the decoder's filter; one sample keeps the replay's timing

    def __init__(self, path, events: dict | None = None):
        raw = read_recording(path, events=events)
        self.data, self.sfreq, self.ch_names = raw.get_data(), raw.info["sfreq"], raw.ch_names
        self.joins = joins(raw)
        self.markers = sorted((self.index(int(a)), d, float(dur)) for a, d, dur in
                              zip(annotation_samples(raw), raw.annotations.description, raw.annotations.duration))
        self.sample = 0  # the next sample of the recording to read

    def seek(self, index: int) -> None:
        """Go on from the stream's sample `index` (a resumed run's replay goes on where the first
        run's stopped): the next read starts there, and the markers before it are dropped."""
        self.sample = max(0, index - self.JOIN_GAP * len(self.joins))
        while self.sample < self.data.shape[1] and self.next_index < index:
            self.sample += 1
        self.markers = [m for m in self.markers if m[0] >= index]

    def index(self, sample: int) -> int:
        """The stream's sample index of the recording's sample."""
        return sample + self.JOIN_GAP * bisect.bisect_right(self.joins, sample)

    @property
    def next_index(self) -> int:
        return self.index(self.sample)

    def read(self, n: int) -> np.ndarray:
        """Up to n samples, never across a join."""
        stop = min(self.sample + n, part_end(self.joins, self.sample, self.data.shape[1]))
        out = self.data[:, self.sample:stop]
        self.sample = stop
        return out


class EegSourceNode(BciNode):
    def __init__(self):
        super().__init__("eeg_source", ["bad_query"])
        defaults = (("mode", "simulated"), ("subject", "S2"), ("file", ""), ("chunk", 32), ("speed", 1.0),
                    ("session", 1000),
                    ("lsl_name", ""), ("lsl_type", "EEG"), ("lsl_unit", ""), ("lsl_timeout", TIMEOUT_S))
        bounds = {"chunk": {"at_least": 1}, "speed": {"above": 0.0}, "session": {"at_least": 0},
                  "lsl_timeout": {"above": 0.0}}
        for name, default in defaults:
            self.declare_parameter(name, default, **bounds.get(name, {}))
        p = {name: self.get_parameter(name).value for name, _ in defaults}
        if p["mode"] == "simulated":
            if p["subject"] not in SUBJECTS:
                raise ValueError(f"subject {p['subject']!r}: known simulated subjects are {', '.join(sorted(SUBJECTS))}")
            self.stream = SimulatedAmplifier(SUBJECTS[p["subject"]], p["session"])  # online: not a calibration session
        elif p["mode"] == "replay":
            # the recording's own onset codes (--eeg-event); unset: its "correct" / "error" annotations
            self.declare_parameter("events", Parameter.Type.STRING_ARRAY)
            try:
                events = parse_events(self.get_parameter("events").value)
            except ParameterUninitializedException:
                events = None
            self.stream = RecordingStream(p["file"], events)
            # a resumed run's replay: the stream's sample the first run's log ends at (launch.py --resume)
            self.stream.seek(self.declare_parameter("first_sample", 0, at_least=0).value)
            self.declare_parameter("rl_steps", 0)  # what follows the HF phase where the recording ends it
            self.subscribe_phase(lambda msg: None)  # run_phase: is the HF phase on when the recording ends?
            self.labels, self.ended = 0, False
            self.create_subscription(LearnerStats, "hf/stats", lambda s: setattr(self, "labels", s.labels), LATEST_QOS)
            self.phase_pub = self.create_publisher(Phase, "phase", LATCHED_QOS)
        elif p["mode"] == "lsl":
            self.stream = connect(p["lsl_name"], p["lsl_type"], p["lsl_timeout"], p["lsl_unit"])
            # LSL's clock is this machine's monotonic clock; ROS stamps are wall time
            self.lsl_to_ros_s = self.get_clock().now().nanoseconds * 1e-9 - LslAmplifier.clock()
            self.stalled = False
            self.lsl_markers = MarkerOutlet(f"{self.stream.name}-markers")
            self.get_logger().info(f"LSL stream {self.stream.name!r}: {len(self.stream.ch_names)} EEG channels at "
                                   f"{self.stream.sfreq:g} Hz; query onsets on {self.stream.name}-markers")
        else:
            raise ValueError(f"mode {p['mode']!r}: 'simulated', 'replay' or 'lsl'")
        if p["mode"] in ("simulated", "lsl"):  # a subject watches the queried actions
            self.good = self.declare_task().table.optimal
            self.create_subscription(Query, "query", self.on_query, STREAM_QOS)
        self.chunk, self.mode = int(p["chunk"]), p["mode"]
        self.sfreq, self.ch_names = self.stream.sfreq, list(self.stream.ch_names)
        self.pub = self.create_publisher(EegChunk, "eeg/raw", SENSOR_QOS)
        self.marker_pub = self.create_publisher(EegMarker, "eeg/markers", STREAM_QOS)
        if self.mode == "lsl":  # the amplifier's clock paces the samples
            self.create_timer(self.chunk / self.sfreq / 2, self.tick_lsl)
        else:  # this node's clock paces them, `speed` times real time
            self.speed = float(p["speed"])
            self.markers = list(getattr(self.stream, "markers", []))  # replay: published as their samples go out
            self.t0 = self.get_clock().now()  # when the stream's sample `start` goes out
            self.start = self.sent = self.stream.next_index  # the stream's next sample to publish
            self.create_timer(self.chunk / self.sfreq / self.speed / 2, self.tick_paced)

    def sample_time(self, sample: int) -> Time:
        return self.t0 + rclpy_duration((sample - self.start) / self.sfreq / self.speed)

    def on_query(self, q: Query) -> None:
        if not 0 <= q.state_id < len(self.good) or not 0 <= q.action < self.good.shape[1]:
            self.counters.reject("bad_query", f"query {q.query_id}: state {q.state_id} / action {q.action}")
            return
        onset = Time.from_msg(q.onset)
        good = bool(self.good[q.state_id, q.action])
        if self.mode == "lsl":
            self.lsl_markers.push(good, q.query_id, q.state_id, q.action,
                                  onset.nanoseconds * 1e-9 - self.lsl_to_ros_s)
            return
        sample = self.start + int(round((onset - self.t0).nanoseconds * 1e-9 * self.sfreq * self.speed))
        self.stream.mark(sample, not good)

    def tick_paced(self) -> None:
        if self.mode == "replay" and self.sent == self.start and not self.pub.get_subscription_count():
            self.t0 = self.get_clock().now()  # a replay starts when someone listens; a live amplifier does not wait
            return
        due = self.start + int((self.get_clock().now() - self.t0).nanoseconds * 1e-9 * self.sfreq * self.speed)
        for _ in range(BURST_CHUNKS):
            if due - self.sent < self.chunk:
                return
            first = self.stream.next_index  # a replay skips an index at each join
            data = self.stream.read(self.chunk)
            if data.shape[1] == 0:
                self.end_of_recording()
                return
            self.publish(first, data, self.sample_time(first))
            self.sent = first + data.shape[1]
            while self.markers and self.markers[0][0] < self.sent:
                sample, description, duration = self.markers.pop(0)
                marker = EegMarker(sample=sample, description=description, duration_s=duration)
                marker.header.stamp = self.sample_time(sample).to_msg()
                self.marker_pub.publish(marker)

    def end_of_recording(self) -> None:
        if self.ended:
            return
        self.ended = True
        name, length_s = pathlib.Path(self.get_parameter("file").value).name, self.stream.data.shape[1] / self.sfreq
        reason = f"the replayed recording {name} ended after {length_s:.1f} s"
        self.get_logger().warning(reason)
        if self.run_phase <= Phase.PHASE_HF:
            msg = Phase(phase=phase_after_hf(self.get_parameter("rl_steps").value), labels=self.labels, reason=reason)
            msg.header.stamp = self.get_clock().now().to_msg()
            self.phase_pub.publish(msg)

    def tick_lsl(self) -> None:
        silent_s = self.stream.silence_s()
        blocks = self.stream.pull(max_samples=BURST_CHUNKS * self.chunk)
        if not blocks and silent_s > STALL_S and not self.stalled:
            self.stalled = True
            self.get_logger().warning(f"LSL stream {self.stream.name!r}: no samples for {STALL_S:g} s (amplifier "
                                      "off or unplugged?); queries time out until it comes back")
        elif blocks and self.stalled:
            self.stalled = False
            self.get_logger().warning(f"LSL stream {self.stream.name!r} back after {silent_s:.1f} s")
        for first, data, lsl_time in blocks:
            for a in range(0, data.shape[1], self.chunk):  # the amplifier's blocks, in messages of `chunk`
                stamp = Time(nanoseconds=int(round((lsl_time + self.lsl_to_ros_s + a / self.sfreq) * 1e9)))
                self.publish(first + a, data[:, a:a + self.chunk], stamp)

    def publish(self, first_sample: int, data: np.ndarray, stamp: Time) -> None:
        msg = EegChunk(first_sample=first_sample, sfreq=float(self.sfreq), ch_names=self.ch_names,
                       n_samples=data.shape[1], data=data.astype(np.float32).ravel().tolist())
        msg.header.stamp = stamp.to_msg()
        msg.header.frame_id = self.stream.name if self.mode == "lsl" else "biosemi64"
        self.pub.publish(msg)


def rclpy_duration(seconds: float):
    from rclpy.duration import Duration
    return Duration(nanoseconds=int(round(seconds * 1e9)))


def main(args=None):
    run(EegSourceNode, args)
