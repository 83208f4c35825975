"""eeg_decoder: decodes the ErrP of every queried action from `eeg/raw` and answers on
`feedback_raw` where the oracle would (label, probability that the action was good,
latency). All decoding is online.OnlineDecoder; this node converts."""
import numpy as np
import torch
from bci_msgs.msg import EegChunk, Feedback, Query
from diagnostic_msgs.msg import DiagnosticStatus
from bci_sim.node_utils import SENSOR_QOS, STREAM_QOS, BciNode, run, seconds
from rclpy.time import Time

from .decoder import DecoderMismatch, ErrPDecoder
from .electrodes import INTERPOLATE_BADS
from .online import Decoded, OnlineDecoder
from .sample_clock import SampleClock


MAX_AHEAD_S, MAX_AGE_S = 1.0, 30.0  # a chunk's stamp vs its arrival: more is a clock or a message gone wrong
BAD_CHANNEL_EPOCHS = 3  # epochs in a row with flat or saturated channels: an electrode, not a blink


class EegDecoderNode(BciNode):
    def __init__(self):
        super().__init__("eeg_decoder", ["bad_chunk", "bad_stamp", "gap", "reordered", "rejected_epoch",
                                         "missed_epoch", "bad_query", "interpolated_epochs"])
        self.declare_parameter("model", "")
        # P(error) at or above which the action is labelled bad
        self.declare_parameter("threshold", 0.5, at_least=0.0, at_most=1.0)
        # at most this fraction of the channels
        self.declare_parameter("interpolate_bads", INTERPOLATE_BADS, at_least=0.0, at_most=1.0)
        path = self.get_parameter("model").value
        if not path:
            raise ValueError("parameter 'model' is empty: train one with scripts/train_eeg.py")
        self.decoder = ErrPDecoder.load(path)
        self.threshold = self.get_parameter("threshold").value
        self.online = OnlineDecoder(self.decoder, interpolate_bads=self.get_parameter("interpolate_bads").value)
        self.picks, self.stream_channels = None, 0  # the stream's rows that hold the model's channels,
        # and how many it has: from its first chunk
        self.bad_channels, self.bad_in_a_row, self.bad_refused = (), 0, False  # of the last epochs with
        # flat or saturated channels, and whether the last of them was refused (else interpolated)
        self.clock = SampleClock(self.decoder.sfreq, keep_s=self.online.size / self.decoder.sfreq)
        self.queries = {}        # query id -> Query, until answered
        self.pub = self.create_publisher(Feedback, "feedback_raw", STREAM_QOS)
        self.create_subscription(EegChunk, "eeg/raw", self.on_chunk, SENSOR_QOS)
        self.create_subscription(Query, "query", self.on_query, STREAM_QOS)
        self.get_logger().info(f"decoder {path}: {len(self.decoder.ch_names)} channels at {self.decoder.sfreq:g} Hz")
        self.report_stream()

    def report_stream(self) -> None:
        """WARN until the stream has settled (and again for a while after a gap): a query then
        would find no epoch to decode, so the launcher starts the run only once it is OK. WARN
        too while channels are flat or saturated epoch after epoch (an electrode off), saying
        whether they are interpolated or too many, so that each query times out."""
        if not self.online.settled:
            self.counters.set_status(DiagnosticStatus.WARN, "waiting for a settled EEG stream on eeg/raw")
        elif self.bad_in_a_row >= BAD_CHANNEL_EPOCHS and self.bad_refused:
            self.counters.set_status(DiagnosticStatus.WARN, f"channels {list(self.bad_channels[:8])} flat or "
                                     f"saturated in {BAD_CHANNEL_EPOCHS} epochs or more in a row: their queries "
                                     f"time out (check the electrodes, or train a model without them: "
                                     f"train_eeg.py --channels)")
        elif self.bad_in_a_row >= BAD_CHANNEL_EPOCHS:
            self.counters.set_status(DiagnosticStatus.WARN, f"channels {list(self.bad_channels[:8])} flat or "
                                     f"saturated in {BAD_CHANNEL_EPOCHS} epochs or more in a row: interpolated "
                                     f"from their neighbours (check the electrodes)")
        else:
            self.counters.set_status(DiagnosticStatus.OK, "decoding")

    def on_chunk(self, msg: EegChunk) -> None:
        if self.picks is None:
            try:
                self.picks = self.decoder.stream_picks(msg.ch_names, msg.sfreq)
            except DecoderMismatch as err:
                self.get_logger().fatal(f"the EEG stream does not fit the model: {err}")
                raise SystemExit(3)
            self.stream_channels = len(msg.ch_names)
            if self.stream_channels > len(self.picks):
                self.get_logger().info(f"decoding the model's {len(self.picks)} of the stream's "
                                       f"{self.stream_channels} channels")
        data = np.asarray(msg.data, np.float32)
        if data.size != self.stream_channels * msg.n_samples:
            self.counters.reject("bad_chunk", f"{data.size} values for {msg.n_samples} samples of "
                                              f"{self.stream_channels} channels")
            return
        self.take_stamp(msg)
        rows = data.reshape(self.stream_channels, msg.n_samples)[self.picks]
        self.apply(self.online.on_chunk(msg.first_sample, rows))
        self.report_stream()

    def take_stamp(self, msg: EegChunk) -> None:
        """The chunk's stamp into the sample clock, unless no amplifier could have stamped it so:
        its samples are still decoded, but one wild stamp must not move every onset after it."""
        stamp = seconds(msg.header.stamp)
        age = self.get_clock().now().nanoseconds * 1e-9 - stamp
        if not -MAX_AHEAD_S <= age <= MAX_AGE_S:
            self.counters.reject("bad_stamp", f"chunk at sample {msg.first_sample} stamped {age:+.1f} s before "
                                              f"its arrival; its samples are kept, its time is not")
            return
        first_chunk = not self.clock.stamps
        self.clock.add(msg.first_sample, stamp)
        if first_chunk:  # queries that came before the stream are placed now
            for q in self.queries.values():
                self.place(q)

    def place(self, q: Query) -> None:
        """The query's epoch, at the sample shown at its onset, to the online decoder."""
        self.apply(self.online.on_query(q.query_id, self.clock.sample_at(seconds(q.onset))))

    def on_query(self, q: Query) -> None:
        if q.query_id in self.queries:
            self.counters.reject("bad_query", f"query {q.query_id} twice")
            return
        self.queries[q.query_id] = q
        if self.clock.stamps:
            self.place(q)

    def apply(self, results) -> None:
        for r in results:
            if not isinstance(r, Decoded):
                if r.channels:
                    self.bad_channels, self.bad_in_a_row, self.bad_refused = r.channels, self.bad_in_a_row + 1, True
                self.counters.reject(r.counter, r.why)
                self.queries.pop(r.query_id, None)
                continue
            if r.interpolated:
                if not self.bad_in_a_row or r.interpolated != self.bad_channels or self.bad_refused:
                    self.get_logger().warning(f"query {r.query_id}: channels {list(r.interpolated[:8])} flat or "
                                           f"saturated, interpolated from their neighbours")
                self.bad_channels, self.bad_in_a_row, self.bad_refused = r.interpolated, self.bad_in_a_row + 1, False
                self.counters.add("interpolated_epochs")
            else:
                self.bad_in_a_row = 0
            q = self.queries.pop(r.query_id)
            bad = r.p_error >= self.threshold
            msg = Feedback(query_id=q.query_id, label=Feedback.LABEL_BAD if bad else Feedback.LABEL_GOOD,
                           probability=1.0 - r.p_error, source="eeg", episode=q.episode, step=q.step,
                           state_id=q.state_id, observation=q.observation, action=q.action)
            now = self.get_clock().now()
            msg.header.stamp = now.to_msg()
            msg.latency_s = (now - Time.from_msg(q.onset)).nanoseconds * 1e-9
            self.pub.publish(msg)


def main(args=None):
    torch.set_num_threads(1)
    run(EegDecoderNode, args)
