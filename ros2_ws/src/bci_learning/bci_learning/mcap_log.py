"""Run logs in MCAP exactly as rosbag2 writes them (core: no rclpy).

Profile "ros2"; one schema per type named pkg/msg/Type with encoding ros2msg whose data
is the .msg text followed by every dependency's text (depth first, each after a line of
80 '=' and 'MSG: pkg/Type'); channels in cdr with `offered_qos_profiles` and
`topic_type_hash` metadata; a final "rosbag2" metadata record; and a metadata.yaml
beside it so that rosbag2-compatible readers open the run folder as a bag.
A log whose recorder was killed lacks its summary; `recover` rewrites what it flushed.
"""
import contextlib
import io
import json
import os
import pathlib
import re
import struct

import yaml
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

PRIMITIVES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16", "int32",
              "uint32", "int64", "uint64", "string", "wstring"}
SEPARATOR = "=" * 80
MAGIC = b"\x89MCAP0\r\n"


def share_dirs() -> list:
    return [pathlib.Path(p, "share") for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def _find(pkg: str, name: str, suffix: str) -> pathlib.Path:
    for share in share_dirs():
        path = share / pkg / "msg" / f"{name}{suffix}"
        if path.exists():
            return path
    raise FileNotFoundError(f"{pkg}/msg/{name}{suffix} not found under AMENT_PREFIX_PATH")


def split_type(type_name: str) -> tuple:
    """'pkg/msg/Type' or 'pkg/Type' -> ('pkg', 'Type')."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f"not a message type name: {type_name!r}")


def field_types(msg_text: str, pkg: str) -> list:
    """Non-primitive field types of a .msg text, as 'pkg/Type', in order of appearance
    (constants are always primitive, so they drop out with the primitives)."""
    found = []
    for line in msg_text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        base = re.sub(r"\[.*\]$", "", line.split()[0])
        base = re.sub(r"<=\d+$", "", base)
        if base in PRIMITIVES:
            continue
        if base == "Header":
            base = "std_msgs/Header"
        found.append(base if "/" in base else f"{pkg}/{base}")
    return found


def message_definition(type_name: str) -> str:
    """The ros2msg schema text of a type, with its dependencies depth first."""
    pkg, name = split_type(type_name)
    root = _find(pkg, name, ".msg").read_text()
    parts, seen = [root], set()

    def visit(text: str, owner: str) -> None:
        for dep in field_types(text, owner):
            if dep in seen:
                continue
            seen.add(dep)
            dep_pkg, dep_name = split_type(dep)
            dep_text = _find(dep_pkg, dep_name, ".msg").read_text()
            parts.append(f"{SEPARATOR}\nMSG: {dep}\n{dep_text}")
            visit(dep_text, dep_pkg)

    visit(root, pkg)
    return "\n".join(p.rstrip("\n") for p in parts) + "\n"


def type_hash(type_name: str) -> str:
    pkg, name = split_type(type_name)
    data = json.loads(_find(pkg, name, ".json").read_text())
    full = f"{pkg}/msg/{name}"
    for entry in data["type_hashes"]:
        if entry["type_name"] == full:
            return entry["hash_string"]
    raise KeyError(f"no type hash for {full}")


class RunLog:
    """Writes run.mcap (and, on close, metadata.yaml) into a run directory. It never writes
    over a log: a run directory that holds one raises FileExistsError."""

    def __init__(self, run_dir, name: str = "run.mcap"):
        self.dir = pathlib.Path(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.path = self.dir / name
        self._file = open(self.path, "xb")
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="bci_learning recorder")
        self._schemas, self._channels, self.topics, self.definitions = {}, {}, {}, {}
        self.first_ns, self.last_ns = None, None
        self.closed = False

    def add_topic(self, topic: str, type_name: str, qos_profiles: list) -> None:
        if topic in self._channels:
            return
        pkg, name = split_type(type_name)
        full = f"{pkg}/msg/{name}"
        definition = self.definitions.get(full) or message_definition(full)
        self.add_channel(topic, full, definition, yaml.safe_dump(qos_profiles, default_flow_style=False).strip(),
                         type_hash(full))

    def add_channel(self, topic: str, full_type: str, definition: str, qos_text: str, digest: str) -> None:
        """A topic whose schema text, QoS YAML and type hash are already known."""
        if full_type not in self._schemas:
            self.definitions[full_type] = definition
            self._schemas[full_type] = self._writer.register_schema(full_type, "ros2msg", definition.encode())
        self._channels[topic] = self._writer.register_channel(
            topic, "cdr", self._schemas[full_type],
            metadata={"offered_qos_profiles": qos_text, "topic_type_hash": digest})
        self.topics[topic] = {"type": full_type, "qos": qos_text, "hash": digest, "count": 0}

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        meta = self.topics[topic]
        self._writer.add_message(self._channels[topic], log_time=log_time_ns, data=bytes(data),
                                 publish_time=publish_time_ns if publish_time_ns is not None else log_time_ns,
                                 sequence=meta["count"])
        meta["count"] += 1
        self.first_ns = log_time_ns if self.first_ns is None else min(self.first_ns, log_time_ns)
        self.last_ns = log_time_ns if self.last_ns is None else max(self.last_ns, log_time_ns)

    def add_metadata(self, name: str, values: dict) -> None:
        self._writer.add_metadata(name, values)

    def flush(self) -> None:
        """Close the open chunk and push it to disk, so a killed recorder loses at most this."""
        self._writer.flush()

    def bag_info(self) -> dict:
        start = self.first_ns or 0
        duration = (self.last_ns or 0) - start
        count = sum(t["count"] for t in self.topics.values())
        return {
            "version": 9,
            "storage_identifier": "mcap",
            "relative_file_paths": [self.path.name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": count,
            "topics_with_message_count": [
                {"topic_metadata": {"name": topic, "type": t["type"], "serialization_format": "cdr",
                                    "offered_qos_profiles": t["qos"], "type_description_hash": t["hash"]},
                 "message_count": t["count"]}
                for topic, t in self.topics.items()],
            "compression_format": "",
            "compression_mode": "",
            "files": [{"path": self.path.name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": count}],
            "custom_data": None,
            "ros_distro": "jazzy",
        }

    def abandon(self) -> None:
        """Close the file as it is, after a write failed (a full disk): what was flushed before
        stays readable, and nothing more is written after a record that may be torn."""
        self.closed = True
        with contextlib.suppress(OSError):  # flushing what is buffered may fail the same way: the fd closes
            self._file.close()

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        info = self.bag_info()
        self._writer.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False)})
        self._writer.finish()
        self._file.close()
        tmp = self.dir / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
        os.replace(tmp, self.dir / "metadata.yaml")


RECORD_PREFIX = struct.Struct("<BQ")  # every MCAP record starts with its opcode and its length
KNOWN_OPCODES = frozenset(int(op) for op in Opcode)


def flushed_records(f, damaged: list | None = None):
    """The records of an MCAP file in file order, chunks broken up, up to the end of its last
    whole record: all of a finished log, what a killed writer had flushed of another. The
    torn record after it is never parsed, since its bytes can read as any record (a cut log
    once read as a Schema whose name was not UTF-8). Reads a record at a time: an hour of
    64-channel EEG is gigabytes. A record whose bytes are damaged (a chunk that fails its
    CRC, a field that does not parse) raises; or, given `damaged`, is left out, and its
    (byte offset, first and last log time or None, error) appended: each record's length is
    in its prefix, so the records after it still read."""
    size = f.seek(0, os.SEEK_END)
    f.seek(0)
    if f.read(len(MAGIC)) != MAGIC:
        return
    at = len(MAGIC)
    while at + RECORD_PREFIX.size <= size:
        f.seek(at)
        prefix = f.read(RECORD_PREFIX.size)
        opcode, length = RECORD_PREFIX.unpack(prefix)
        if at + RECORD_PREFIX.size + length > size:
            break
        offset, at, chunk = at, at + RECORD_PREFIX.size + length, None
        if opcode not in KNOWN_OPCODES:  # a record type this reader does not know: skipped, as the MCAP spec says
            continue
        try:
            record = next(StreamReader(io.BytesIO(prefix + f.read(length)), skip_magic=True, emit_chunks=True).records)
            chunk = record if isinstance(record, Chunk) else None
            records = breakup_chunk(chunk, validate_crc=True) if chunk else [record]
        except Exception as err:  # damaged bytes can fail anywhere in the parser
            if damaged is None:
                raise
            damaged.append((offset, chunk and chunk.message_start_time, chunk and chunk.message_end_time,
                            f"{type(err).__name__}: {err}"))
            continue
        yield from records


def is_finished(path) -> bool:
    """An MCAP whose writer finished ends with the magic bytes (after its summary and footer)."""
    with open(path, "rb") as f:
        f.seek(0, os.SEEK_END)
        if f.tell() < 2 * len(MAGIC):
            return False
        f.seek(-len(MAGIC), os.SEEK_END)
        return f.read() == MAGIC


def recover(run_dir, name: str = "run.mcap", damaged: list | None = None) -> int:
    """Rewrite the log of a killed recorder (no summary, maybe a torn last record) as a
    finished bag: every record it flushed, a summary and metadata.yaml. The original is kept
    beside it as `run.mcap.killed`. Returns the number of messages recovered. Where the copy
    cannot be written (a full disk) it raises OSError and leaves the log as it found it.
    Records whose bytes are damaged are left out and listed in `damaged`, or raise without it."""
    path = pathlib.Path(run_dir, name)
    killed = path.with_name(path.name + ".killed")
    os.replace(path, killed)
    log = None
    try:
        log = RunLog(run_dir, name)
        _copy_records(killed, log, damaged)
        log.close()
    except OSError:
        if log is not None:
            log.abandon()
        path.unlink(missing_ok=True)
        pathlib.Path(run_dir, "metadata.yaml.tmp").unlink(missing_ok=True)
        os.replace(killed, path)
        raise
    return sum(t["count"] for t in log.topics.values())


def left_out(damaged: list) -> str:
    """What recover() left out, for its caller's message ("" when nothing)."""
    if not damaged:
        return ""
    return (f"; left out {len(damaged)} record(s) whose bytes do not read, at byte "
            f"{', '.join(f'{offset:,}' for offset, *_ in damaged)} ({damaged[0][3]})")


def _copy_records(killed: pathlib.Path, log: RunLog, damaged: list | None) -> None:
    schemas, topics = {}, {}
    with open(killed, "rb") as f:
        for record in flushed_records(f, damaged):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel) and record.schema_id in schemas and record.id not in topics:
                schema = schemas[record.schema_id]
                log.add_channel(record.topic, schema.name, schema.data.decode(),
                                record.metadata.get("offered_qos_profiles", ""),
                                record.metadata.get("topic_type_hash", ""))
                topics[record.id] = record.topic
            elif isinstance(record, Message) and record.channel_id in topics:
                log.write(topics[record.channel_id], record.data, record.log_time, record.publish_time)
            elif isinstance(record, Metadata) and record.name != "rosbag2":
                log.add_metadata(record.name, dict(record.metadata))
