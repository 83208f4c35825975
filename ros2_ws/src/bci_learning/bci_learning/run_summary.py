"""Read a run's MCAP back and summarise it (core: no rclpy; decodes from the schemas).

Needs only the mcap libraries, so scripts/inspect_log.py runs without a ROS environment.
"""
from dataclasses import dataclass, field
from fnmatch import fnmatchcase
import json
import math
import pathlib

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Metadata, Schema
from mcap_ros2.decoder import DecoderFactory

from .mcap_log import MAGIC, flushed_records, is_finished
PHASES = {0: "waiting", 1: "hf", 2: "rl", 3: "done"}
LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}  # diagnostic_msgs/DiagnosticStatus levels (bytes live: ord())
ROLLOUT_FIGURES = ("rollouts_lost", "rollouts_stale", "actor_restarts")  # from the PPO learner's last stats
SILENCE_S = 2.5  # nodes report each second: this much quiet is a node that died or hung
# what a summary reads; the bulk (eeg/raw, rollouts, weights, camera frames) is only counted
SUMMARY_TOPICS = ("action", "query", "feedback", "episode", "*/episode", "eval", "phase", "hf/stats", "rl/stats",
                  "arbiter/stats", "diagnostics", "*/diagnostics")


class NotMcapError(ValueError):
    pass


class BadConfigError(ValueError):
    """A run's config.yaml (or the copy in its MCAP) that is not a configuration."""


@dataclass
class Run:
    path: pathlib.Path
    topics: dict = field(default_factory=dict)    # relative topic -> [(log_time_ns, message)], the decoded ones
    types: dict = field(default_factory=dict)     # relative topic -> schema name, every topic
    counts: dict = field(default_factory=dict)    # relative topic -> messages, decoded or not
    span_ns: tuple = (0, 0)                       # log times of the first and last message of any topic
    metadata: dict = field(default_factory=dict)  # MCAP metadata records by name
    truncated: bool = False                       # no summary section: still going, or the recorder died
    damaged: list = field(default_factory=list)   # (byte offset, first and last log time ns or None, error)
                                                  # of each record left out: its bytes do not read


def mcap_path(run) -> pathlib.Path:
    path = pathlib.Path(run)
    return path / "run.mcap" if path.is_dir() else path


def load_run(run, namespace: str = "/bci", topics=None, convert=None) -> Run:
    """The messages of a run folder or .mcap file, by topic, in log-time order.

    `topics`: glob patterns of the relative topics to decode (None: all). The others are
    only counted, so a summary of an hour of 64-channel EEG never turns its samples into
    Python floats (32 bytes each). `convert`: {relative topic: function}, applied to each
    decoded message of that topic as it is read, so that only what it returns is held (an
    EEG chunk's samples as a float32 array, 4 bytes each). The records are read in file
    order, up to where the file ends: a log whose recorder was killed has no summary, and is
    marked truncated. A record whose bytes are damaged is left out and listed in `damaged`.
    """
    path = mcap_path(run)
    with open(path, "rb") as f:
        if f.read(len(MAGIC)) != MAGIC:
            raise NotMcapError(f"{path} is not an MCAP file (it does not start with the MCAP magic bytes)")
        out = Run(path, truncated=not is_finished(path))
        factory, channels, first, last = DecoderFactory(), {}, None, None
        for schema, channel, message in _file_messages(f, out.metadata, out.damaged, not out.truncated):
            if channel.id not in channels:  # its relative name, and its decoder if it is read
                name = channel.topic[len(namespace) + 1:] if channel.topic.startswith(namespace + "/") else channel.topic
                wanted = topics is None or any(fnmatchcase(name, pattern) for pattern in topics)
                decode = factory.decoder_for(channel.message_encoding, schema) if wanted else None
                if decode and convert and name in convert:
                    decode = _then(decode, convert[name])
                channels[channel.id] = name, decode
                out.types[name] = schema.name
            name, decode = channels[channel.id]
            out.counts[name] = out.counts.get(name, 0) + 1
            first = message.log_time if first is None else min(first, message.log_time)
            last = message.log_time if last is None else max(last, message.log_time)
            if decode:
                out.topics.setdefault(name, []).append((message.log_time, decode(message.data)))
        out.span_ns = (first, last) if first is not None else (0, 0)
    for messages in out.topics.values():
        messages.sort(key=lambda m: m[0])  # chunks are written in log-time order, so this is near free
    return out


def _then(decode, convert):
    return lambda data: convert(decode(data))


def _file_messages(f, metadata: dict, damaged: list, finished: bool):
    """(schema, channel, message) of an MCAP in file order, until the file ends; its metadata
    records go into `metadata`, its damaged records into `damaged`. A finished log's channels
    come from its summary first, in case the chunk that defined one is the damaged one; in a
    killed log, the messages of such a channel are counted as lost."""
    schemas, channels, footer_due, orphans = {}, {}, finished, 0
    if finished:
        try:
            f.seek(0)
            summary = make_reader(f).get_summary()
        except Exception:  # a damaged summary: the data section defines every channel too
            summary = None
        if summary is not None:
            schemas, channels = dict(summary.schemas), dict(summary.channels)
    for record in flushed_records(f, damaged):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Metadata):
            metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Message) and record.channel_id in channels:
            channel = channels[record.channel_id]
            yield schemas[channel.schema_id], channel, record
        elif isinstance(record, Message):
            orphans += 1
        elif isinstance(record, Footer):
            footer_due = False
    if orphans:
        damaged.append((None, None, None, f"{orphans} messages left out: the record that defined their topic "
                                          "does not read"))
    if footer_due:
        damaged.append((None, None, None, "the log's end does not read: a record's length is damaged, the "
                                          "records after it are lost"))


def read_topics(run, namespace: str = "/bci", topics=None, convert=None) -> dict:
    """{relative topic: [(log_time_ns, message), ...]} for the run's topics that match `topics`
    (glob patterns; None: all), each message through `convert` where it names the topic."""
    return load_run(run, namespace, topics, convert).topics


def last_message(run, topic: str, namespace: str = "/bci"):
    """The last message of a relative topic (None where it has none): by a finished log's index,
    so an hour of EEG chunks is not decoded to find the last one; by reading a torn log whole."""
    path = mcap_path(run)
    if not is_finished(path):
        return next(reversed(read_topics(path, namespace, [topic]).get(topic, [(0, None)])))[1]
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for *_, message in reader.iter_decoded_messages(topics=[f"{namespace}/{topic}"], reverse=True):
            return message
    return None


def run_config(run: Run) -> dict:
    """The configuration the run was launched with (from its MCAP, else its config.yaml)."""
    text = run.metadata.get("bci_run", {}).get("config_yaml")
    return parse_config(text, f"{run.path}'s config") if text else saved_config(run.path.parent)


def saved_config(run_dir) -> dict:
    """The config.yaml launch.py writes into a run directory ({} where there is none)."""
    path = pathlib.Path(run_dir, "config.yaml")
    return parse_config(path.read_text(), str(path)) if path.is_file() else {}


def parse_config(text: str, where: str) -> dict:
    """A run's configuration from its YAML; BadConfigError naming `where` for a file edited or cut short."""
    try:
        config = yaml.safe_load(text) or {}
    except yaml.YAMLError as err:
        raise BadConfigError(f"{where} is not readable YAML ({' '.join(str(err).split())})") from None
    if not isinstance(config, dict):
        raise BadConfigError(f"{where} is not a run's configuration (a YAML mapping), but a {type(config).__name__}")
    return config


def _feedback(config: dict) -> str | None:
    """Who gave the labels, as the launcher was told: the oracle at its accuracy, or whose EEG."""
    run = config.get("run")
    if not run:
        return None
    if not run.get("hf_phase", True):
        return "none (no HF phase)"
    if run["feedback"] == "oracle":
        return f"oracle, C = {config['oracle']['accuracy']:g}"
    return f"{run['feedback']}, {run['subject']}"  # eeg or calibration: the subject, file:... or lsl:...


def _named(stats) -> dict:
    """A LearnerStats message's extra figures by name."""
    return dict(zip(stats.names, stats.values))


def _rollout_figures(stats) -> dict:
    """How the rollouts fared on their way (lost, stale, from restarted actors): a distributed run's health."""
    named = _named(stats)
    return {k: int(named[k]) for k in ROLLOUT_FIGURES if k in named}


def _f32(value: float) -> float:
    """A float32 message field as the decimal it stands for: 0.85, not the 0.8500000238418579
    that widening it to a Python float shows."""
    return float(str(np.float32(value)))


def _label_accuracy(stats) -> float:
    """The labels' accuracy an hf/stats message reports; NaN in a log from before the field."""
    return _f32(getattr(stats, "label_accuracy", math.nan))


def _counters(run: Run) -> dict:
    """The last rejection counters each node published, and when it last reported."""
    out = {}
    for topic in sorted(t for t in run.topics if t == "diagnostics" or t.endswith("/diagnostics")):
        prefix = topic[:-len("diagnostics")]  # "actor_0/" for an RL actor's nodes
        for t, msg in run.topics[topic]:
            for status in msg.status:
                out[prefix + status.name.split("/")[-1]] = {"last_report_ns": t,
                                                            **{kv.key: int(kv.value) for kv in status.values}}
    return out


def _statuses(run: Run, t0: int) -> list:
    """Each change of status of the nodes that were ever other than OK (the EEG decoder waiting
    for its stream, an electrode off), in time order."""
    changes, last = [], {}
    for topic in (t for t in run.topics if t == "diagnostics" or t.endswith("/diagnostics")):
        prefix = topic[:-len("diagnostics")]
        for t, msg in run.topics[topic]:
            for status in msg.status:
                node, now = prefix + status.name.split("/")[-1], (int(status.level), status.message)
                if last.get(node) != now:
                    last[node] = now
                    changes.append({"t_s": (t - t0) / 1e9, "node": node, "level": LEVELS.get(now[0], str(now[0])),
                                    "message": now[1]})
    troubled = {c["node"] for c in changes if c["level"] != "OK"}
    return sorted((c for c in changes if c["node"] in troubled), key=lambda c: c["t_s"])


def _silent(counters: dict) -> list:
    """Nodes that stopped reporting SILENCE_S before the others did: died or hung. Measured
    against the last report of any node but the recorder, which records the others' shutdown."""
    ends = [c["last_report_ns"] for name, c in counters.items() if name != "recorder"]
    end = max(ends, default=0)
    return sorted(name for name, c in counters.items() if (end - c["last_report_ns"]) / 1e9 > SILENCE_S)


def summarize(run, namespace: str = "/bci") -> dict:
    run = run if isinstance(run, Run) else load_run(run, namespace, SUMMARY_TOPICS)
    topics = run.topics
    t0, t1 = run.span_ns
    duration = (t1 - t0) / 1e9
    episodes = [m for _, m in topics.get("episode", [])]
    feedback = [m for _, m in topics.get("feedback", [])]
    actions = [m for _, m in topics.get("action", [])]
    labelled = [f for f in feedback if f.label >= 0]
    evals = [(t, m) for t, m in topics.get("eval", [])]
    hf_stats = [m for _, m in topics.get("hf/stats", [])]
    arbiter = _named(topics["arbiter/stats"][-1][1]) if topics.get("arbiter/stats") else {}
    rl_stats = [m for _, m in topics.get("rl/stats", [])]
    rl_episodes = [m for name, msgs in topics.items() if name.endswith("/episode") for _, m in msgs]
    last = episodes[-10:]
    config = run_config(run)
    counters = _counters(run)
    return {
        "mcap": str(run.path),
        "truncated": run.truncated,
        "damaged": [{"offset": offset, "from_s": None if a is None else (a - t0) / 1e9,
                     "to_s": None if b is None else (b - t0) / 1e9, "error": error}
                    for offset, a, b, error in run.damaged],
        "task": config.get("sim", {}).get("task"),
        "feedback": _feedback(config),
        "seed": config.get("sim", {}).get("seed"),
        "messages": sum(run.counts.values()),
        "duration_s": duration,
        "steps": len(actions),
        "queries": len(topics.get("query", [])),
        # asked only because the episode had been in the state (None: a log from before the count)
        "revisit_queries": int(arbiter["revisit_queries"]) if "revisit_queries" in arbiter else None,
        "labels": len(labelled),
        "label_budget": config.get("hf_learner", {}).get("label_budget"),
        "labels_good": sum(f.label == 1 for f in labelled),
        "timeouts": sum(f.label < 0 for f in feedback),
        "queries_per_step": len(topics.get("query", [])) / len(actions) if actions else math.nan,
        # to the microsecond: six float32 paces of 0.3 s add up to 1.8000000715255737
        "human_time_s": round(sum(a.pace_s for a in actions if a.queried), 6),
        "episodes": len(episodes),
        "goals": sum(e.outcome == 1 for e in episodes),
        "collisions": sum(e.outcome == 2 for e in episodes),
        "episode_timeouts": sum(e.outcome == 3 for e in episodes),
        "mean_spl": sum(_f32(e.spl) for e in episodes) / len(episodes) if episodes else math.nan,
        "mean_spl_last_10": sum(_f32(e.spl) for e in last) / len(last) if last else math.nan,
        "hf_spl": next((_f32(m.spl) for _, m in reversed(evals) if m.policy_id == "hf"), math.nan),
        "rl_spl": next((_f32(m.spl) for _, m in reversed(evals) if m.policy_id == "rl"), math.nan),
        "rl_steps": rl_stats[-1].steps if rl_stats else 0,
        "rl_updates": rl_stats[-1].version if rl_stats else 0,
        "rl_rollouts": _rollout_figures(rl_stats[-1]) if rl_stats else {},
        "rl_episodes": len(rl_episodes),
        "rl_goals": {p: sum(e.outcome == 1 for e in rl_episodes if e.policy_id == p) for p in ("hf", "rl")},
        "purified_size": hf_stats[-1].purified_size if hf_stats else 0,
        "purified_accuracy": _f32(hf_stats[-1].purified_accuracy) if hf_stats else math.nan,
        "label_accuracy": _label_accuracy(hf_stats[-1]) if hf_stats else math.nan,
        "phases": [{"t_s": (t - t0) / 1e9, "phase": PHASES.get(m.phase, str(m.phase)), "reason": m.reason}
                   for t, m in topics.get("phase", [])],
        "curves": {
            "spl": [{"policy": m.policy_id, "labels": m.labels, "steps": m.steps, "spl": _f32(m.spl),
                     "success_rate": _f32(m.success_rate)} for _, m in evals],
            "purified": [{"labels": s.labels, "size": s.purified_size, "accuracy": _f32(s.purified_accuracy)}
                         for s in hf_stats],
            "label_accuracy": [{"labels": s.labels, "accuracy": _label_accuracy(s)} for s in hf_stats],
        },
        "statuses": _statuses(run, t0),
        "counters": {node: {k: v for k, v in c.items() if k != "last_report_ns" and v}
                     for node, c in counters.items()},
        "silent_nodes": _silent(counters),
        "topics": {k: {"type": run.types[k], "count": n, "rate_hz": n / duration if duration else 0.0}
                   for k, n in sorted(run.counts.items())},
    }


# -- the summary as text ----------------------------------------------------------------------
# The summary's figures by the part of the run they describe: "episodes" and "goals" are the
# HF phase's (the graph's own sim); the RL phase's episodes come from the actors' sims.
GROUPS = {
    "run": ("task", "feedback", "seed", "duration_s", "messages"),
    "HF phase": ("steps", "queries", "revisit_queries", "labels", "label_budget", "timeouts", "queries_per_step",
                 "human_time_s", "episodes", "goals", "collisions", "mean_spl", "hf_spl", "label_accuracy",
                 "purified_size", "purified_accuracy"),
    "RL phase": ("rl_steps", "rl_updates", "rl_episodes", "rl_goals", "rl_spl", "rl_rollouts"),
}
SCALARS = tuple(k for keys in GROUPS.values() for k in keys)


def fmt(v) -> str:
    if isinstance(v, float):
        return "-" if v != v else f"{v:.3f}"
    return "-" if v is None else str(v)


TRUNCATED = "   (TRUNCATED: the run is still going, or its recorder did not finish; read what is there)"


def _damage(d: dict) -> str:
    if d["offset"] is None:
        return d["error"]
    logged = "" if d["from_s"] is None else f" (the messages logged {d['from_s']:.2f}-{d['to_s']:.2f} s)"
    return f"the record at byte {d['offset']:,} does not read, left out{logged}: {d['error']}"


def report(s: dict, topics: bool = True) -> str:
    """The summary as a table (inspect_log.py's); topics=False leaves out each topic's count and
    rate, as the launcher does at the end of a run."""
    lines = [f"run: {s['mcap']}" + (TRUNCATED if s["truncated"] else "")]
    lines += [f"  DAMAGED: {_damage(d)}" for d in s["damaged"]]
    for group, keys in GROUPS.items():
        lines += [f"{group}:"] if group != "run" else []  # the run's figures go under its path
        lines += [f"  {k:<18} {fmt(s[k])}" for k in keys]
    lines.append("phases:")
    lines += [f"  {p['t_s']:8.2f} s  {p['phase']:<8} {p['reason']}" for p in s["phases"]] or ["  -"]
    if topics:
        lines.append("topics:")
        width = max((len(t) for t in s["topics"]), default=5)
        twidth = max((len(v["type"]) for v in s["topics"].values()), default=5)
        lines += [f"  {t:<{width}}  {v['type']:<{twidth}} {v['count']:>7}  {v['rate_hz']:8.1f} Hz"
                  for t, v in s["topics"].items()]
    lines.append("status changes of the nodes that were not always OK:")
    lines += [f"  {c['t_s']:8.2f} s  {c['node']}  {c['level']}: {c['message']}" for c in s["statuses"]] or ["  none"]
    lines.append("node counters (rejected input and other events; zeros left out):")
    lines += [f"  {node}: {c}" for node, c in s["counters"].items() if c] or ["  none"]
    if s["silent_nodes"]:
        lines.append("nodes that stopped reporting before the others did (died or hung): "
                     + ", ".join(s["silent_nodes"]))
    return "\n".join(lines)


def to_json(value, **kwargs) -> str:
    """Standard JSON for a summary: a figure that does not exist (NaN, as the mean SPL of a
    run without episodes) is null, which every JSON reader parses; `NaN` is Python's own."""
    def finite(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, dict):
            return {k: finite(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [finite(x) for x in v]
        return v
    return json.dumps(finite(value), allow_nan=False, **kwargs)
