"""Read a run's MCAP back and summarise it (core: no rclpy; decodes from the schemas)."""
import math
import pathlib
import struct

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory


def mcap_path(run) -> pathlib.Path:
    path = pathlib.Path(run)
    return path / "run.mcap" if path.is_dir() else path


def read_messages(run, topics=None):
    """Yield (topic, log_time_ns, message) from a run folder or .mcap file, in log-time order.

    A log whose recorder was killed has no summary; then the chunks it flushed are read
    in file order, up to where the file ends.
    """
    with open(mcap_path(run), "rb") as f:
        try:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            records = list(reader.iter_decoded_messages(topics=topics, log_time_order=True))
        except McapError:
            f.seek(0)
            records = _read_unfinished(f, topics)
    for _, channel, message, decoded in records:
        yield channel.topic, message.log_time, decoded


def _read_unfinished(f, topics) -> list:
    """Records of an MCAP without a summary, read one by one until the file ends."""
    factory, schemas, channels, decoders, records = DecoderFactory(), {}, {}, {}, []
    try:
        for record in StreamReader(f, skip_magic=False).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message) and record.channel_id in channels:
                channel = channels[record.channel_id]
                if topics is not None and channel.topic not in topics:
                    continue
                schema = schemas[channel.schema_id]
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                records.append((schema, channel, record, decoders[channel.id](record.data)))
    except (McapError, struct.error):
        pass  # the file ends inside a record: keep everything before it
    return records


def read_topics(run, namespace: str = "/bci") -> dict:
    """{relative topic: [(log_time_ns, message), ...]} for every topic of the run."""
    out = {}
    for topic, t, msg in read_messages(run):
        name = topic[len(namespace) + 1:] if topic.startswith(namespace + "/") else topic
        out.setdefault(name, []).append((t, msg))
    return out


def summarize(run, namespace: str = "/bci") -> dict:
    topics = read_topics(run, namespace)
    episodes = [m for _, m in topics.get("episode", [])]
    feedback = [m for _, m in topics.get("feedback", [])]
    actions = [m for _, m in topics.get("action", [])]
    labelled = [f for f in feedback if f.label >= 0]
    evals = [m for _, m in topics.get("eval", [])]
    hf_stats = [m for _, m in topics.get("hf/stats", [])]
    last = episodes[-10:]
    times = [t for msgs in topics.values() for t, _ in msgs]
    return {
        "mcap": str(mcap_path(run)),
        "messages": sum(len(v) for v in topics.values()),
        "duration_s": (max(times) - min(times)) * 1e-9 if times else 0.0,
        "steps": len(actions),
        "queries": len(topics.get("query", [])),
        "labels": len(labelled),
        "labels_good": sum(f.label == 1 for f in labelled),
        "timeouts": sum(f.label < 0 for f in feedback),
        "episodes": len(episodes),
        "goals": sum(e.outcome == 1 for e in episodes),
        "collisions": sum(e.outcome == 2 for e in episodes),
        "episode_timeouts": sum(e.outcome == 3 for e in episodes),
        "mean_spl": sum(e.spl for e in episodes) / len(episodes) if episodes else math.nan,
        "mean_spl_last_10": sum(e.spl for e in last) / len(last) if last else math.nan,
        "hf_spl": evals[-1].spl if evals else math.nan,
        "hf_spl_labels": evals[-1].labels if evals else 0,
        "purified_size": hf_stats[-1].purified_size if hf_stats else 0,
        "purified_accuracy": hf_stats[-1].purified_accuracy if hf_stats else math.nan,
        "topics": {k: len(v) for k, v in sorted(topics.items())},
    }
