"""eeg_source: streams EEG on `eeg/raw` in real time, in chunks stamped with the time of their
first sample. mode "simulated": a simulated subject (simulated_eeg) who sees every queried
action and produces an ErrP when the ground truth says it was bad; mode "replay": a
recorded BDF/EDF/FIF file, at `speed` times real time, its annotations on `eeg/markers`."""
import numpy as np
from bci_msgs.msg import EegChunk, EegMarker, Query
from bci_sim.node_utils import SENSOR_QOS, STREAM_QOS, BciNode, run
from bci_sim.tasks import make_env
from rclpy.time import Time

from .recordings import read_recording
from .simulated_eeg import SUBJECTS, SimulatedAmplifier


class RecordingStream:
    """A recording read chunk by chunk, in volts (the same read() as SimulatedAmplifier), with
    its annotations as (sample, description, duration) in time order."""

    def __init__(self, path):
        raw = read_recording(path)
        self.data, self.sfreq, self.ch_names = raw.get_data(picks="eeg"), raw.info["sfreq"], raw.ch_names
        self.markers = sorted((int(round(a["onset"] * self.sfreq)), a["description"], float(a["duration"]))
                              for a in raw.annotations)
        self.sample = 0

    def read(self, n: int) -> np.ndarray:
        out = self.data[:, self.sample:self.sample + n]
        self.sample += out.shape[1]
        return out


class EegSourceNode(BciNode):
    def __init__(self):
        super().__init__("eeg_source", ["bad_query"])
        for name, default in (("mode", "simulated"), ("subject", "S2"), ("file", ""), ("chunk", 32), ("speed", 1.0),
                              ("task", "reaching"), ("session", 1000)):
            self.declare_parameter(name, default)
        p = {n: self.get_parameter(n).value for n in ("mode", "subject", "file", "chunk", "speed", "task", "session")}
        if p["mode"] == "simulated":
            if p["subject"] not in SUBJECTS:
                raise ValueError(f"subject {p['subject']!r}: known simulated subjects are {', '.join(sorted(SUBJECTS))}")
            self.stream = SimulatedAmplifier(SUBJECTS[p["subject"]], p["session"])  # online: not a calibration session
            self.good = make_env(p["task"]).table.optimal
            self.create_subscription(Query, "query", self.on_query, STREAM_QOS)
        elif p["mode"] == "replay":
            self.stream = RecordingStream(p["file"])
        else:
            raise ValueError(f"mode {p['mode']!r}: 'simulated' or 'replay'")
        self.chunk, self.speed = int(p["chunk"]), float(p["speed"])
        self.replay = p["mode"] == "replay"
        self.sfreq, self.ch_names = self.stream.sfreq, list(self.stream.ch_names)
        self.pub = self.create_publisher(EegChunk, "eeg/raw", SENSOR_QOS)
        self.marker_pub = self.create_publisher(EegMarker, "eeg/markers", STREAM_QOS)
        self.markers = list(getattr(self.stream, "markers", []))  # replay: published as their samples go out
        self.t0 = self.get_clock().now()
        self.sent = 0  # samples published
        self.create_timer(self.chunk / self.sfreq / self.speed / 2, self.tick)

    def sample_time(self, sample: int) -> Time:
        return self.t0 + rclpy_duration(sample / self.sfreq / self.speed)

    def on_query(self, q: Query) -> None:
        if not 0 <= q.state_id < len(self.good) or not 0 <= q.action < self.good.shape[1]:
            self.counters.reject("bad_query", f"query {q.query_id}: state {q.state_id} / action {q.action}")
            return
        onset = Time.from_msg(q.onset)
        sample = int(round((onset - self.t0).nanoseconds * 1e-9 * self.sfreq * self.speed))
        self.stream.mark(sample, not self.good[q.state_id, q.action])

    def tick(self) -> None:
        if self.replay and not self.sent and not self.pub.get_subscription_count():
            self.t0 = self.get_clock().now()  # a replay starts when someone listens; a live amplifier does not wait
            return
        due = int((self.get_clock().now() - self.t0).nanoseconds * 1e-9 * self.sfreq * self.speed)
        while due - self.sent >= self.chunk:
            data = self.stream.read(self.chunk)
            if data.shape[1] == 0:
                return  # the recording ended
            msg = EegChunk(first_sample=self.sent, sfreq=float(self.sfreq), ch_names=self.ch_names,
                           n_samples=data.shape[1], data=data.astype(np.float32).ravel().tolist())
            msg.header.stamp = self.sample_time(self.sent).to_msg()
            msg.header.frame_id = "biosemi64"
            self.pub.publish(msg)
            self.sent += data.shape[1]
            while self.markers and self.markers[0][0] < self.sent:
                sample, description, duration = self.markers.pop(0)
                marker = EegMarker(sample=sample, description=description, duration_s=duration)
                marker.header.stamp = self.sample_time(sample).to_msg()
                self.marker_pub.publish(marker)


def rclpy_duration(seconds: float):
    from rclpy.duration import Duration
    return Duration(nanoseconds=int(round(seconds * 1e9)))


def main(args=None):
    run(EegSourceNode, args)
