import io
import pathlib
import re
import shutil

import pytest
import yaml
from bci_learning.mcap_log import (MAGIC, SEPARATOR, RunLog, field_types, flushed_records, is_finished,
                                   message_definition, recover, type_hash)
from bci_learning.run_summary import SUMMARY_TOPICS, load_run, read_topics, summarize, to_json
from bci_msgs.msg import EegChunk, Feedback, Query, State
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from mcap.reader import make_reader
from mcap.records import Message
from rclpy.serialization import serialize_message

FOREVER = {"sec": 2147483647, "nsec": 4294967295}
QOS = [{"history": "keep_last", "depth": 1000, "reliability": "reliable", "durability": "transient_local",
        "deadline": FOREVER, "lifespan": FOREVER, "liveliness": "automatic",
        "liveliness_lease_duration": FOREVER, "avoid_ros_namespace_conventions": False}]


def test_schema_text_has_every_dependency_once_depth_first():
    text = message_definition("bci_msgs/msg/Query")
    sections = text.split(SEPARATOR + "\n")
    assert "uint64 query_id" in sections[0]
    assert [s.splitlines()[0] for s in sections[1:]] == [
        "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]  # Header's Time, then onset's: once


def test_field_types_skip_primitives_and_constants():
    assert field_types("int8 LABEL_GOOD = 1\nfloat32[] x\nHeader header\nFoo[3] foos # c\n", "pkg") == [
        "std_msgs/Header", "pkg/Foo"]


def test_type_hash_is_rihs01():
    assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", type_hash("bci_msgs/msg/State"))


def write_log(path, n, close=True):
    log = RunLog(path)
    log.add_topic("/bci/state", "bci_msgs/msg/State", QOS)
    log.add_topic("/bci/query", "bci_msgs/msg/Query", QOS)
    for i in range(n):
        log.write("/bci/state", serialize_message(State(step=i, observation=[0.5] * 9)), 1_000 + i)
    log.write("/bci/query", serialize_message(Query(query_id=7)), 2_000)
    if close:
        log.close()
    return log


def test_log_is_a_rosbag2_bag(tmp_path):
    from rosbags.rosbag2 import Reader
    write_log(tmp_path, 5)
    info = yaml.safe_load((tmp_path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap" and info["message_count"] == 6
    with open(tmp_path / "run.mcap", "rb") as f:
        reader = make_reader(f)
        header, summary = reader.get_header(), reader.get_summary()
        assert header.profile == "ros2"
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
        assert [m.name for m in reader.iter_metadata()] == ["rosbag2"]  # rosbag2's own record, last
    with Reader(tmp_path) as bag:
        assert bag.message_count == 6
        assert {c.msgtype for c in bag.connections} == {"bci_msgs/msg/State", "bci_msgs/msg/Query"}
    assert [m.step for _, m in read_topics(tmp_path)["state"]] == list(range(5))
    assert not load_run(tmp_path).truncated


def test_killed_recorder_leaves_a_readable_log(tmp_path):
    log = write_log(tmp_path / "live", 4, close=False)
    log.flush()
    log.write("/bci/state", serialize_message(State(step=99)), 3_000)  # still in memory when killed
    shutil.copy(tmp_path / "live" / "run.mcap", tmp_path / "killed.mcap")
    run = load_run(tmp_path / "killed.mcap")
    assert run.truncated
    assert [m.step for _, m in run.topics["state"]] == list(range(4))  # step 99 was never flushed
    assert [m.query_id for _, m in run.topics["query"]] == [7]


def test_a_killed_recorders_log_is_recovered_as_a_bag_up_to_its_last_flush(tmp_path):
    from rosbags.rosbag2 import Reader
    log = write_log(tmp_path / "live", 4, close=False)
    log.add_metadata("bci_run", {"config_yaml": "run: {}"})
    log.flush()
    flushed = (tmp_path / "live" / "run.mcap").stat().st_size
    log.write("/bci/state", serialize_message(State(step=99)), 3_000)
    log.flush()
    for cut in (flushed, (flushed + (tmp_path / "live" / "run.mcap").stat().st_size) // 2):  # torn inside a chunk
        run = tmp_path / f"cut{cut}"
        run.mkdir()
        (run / "run.mcap").write_bytes((tmp_path / "live" / "run.mcap").read_bytes()[:cut])
        assert not is_finished(run / "run.mcap")
        assert recover(run) == 5
        assert is_finished(run / "run.mcap") and (run / "run.mcap.killed").stat().st_size == cut
        with Reader(run) as bag:
            assert bag.message_count == 5 and {c.msgtype for c in bag.connections} == {
                "bci_msgs/msg/State", "bci_msgs/msg/Query"}
            assert all(c.ext.offered_qos_profiles for c in bag.connections)
        recovered = load_run(run)
        assert not recovered.truncated and recovered.metadata["bci_run"] == {"config_yaml": "run: {}"}
        assert [m.step for _, m in recovered.topics["state"]] == list(range(4))


def test_a_log_cut_at_any_byte_reads_and_recovers_as_the_messages_before_the_cut(tmp_path):
    """The last bytes of a cut log can look like any record (a footer, a Schema with a name that
    is not UTF-8, a chunk of the wrong length): none of them may stop the reader."""
    log = write_log(tmp_path / "live", 6, close=False)
    log.flush()  # two chunks, so that some cuts fall between them
    log.write("/bci/state", serialize_message(State(step=6)), 3_000)
    log.close()
    data = (tmp_path / "live" / "run.mcap").read_bytes()
    whole = [m.log_time for m in flushed_records(io.BytesIO(data)) if isinstance(m, Message)]
    assert len(whole) == 8
    for cut in range(len(MAGIC), len(data) - len(MAGIC)):
        times = [m.log_time for m in flushed_records(io.BytesIO(data[:cut])) if isinstance(m, Message)]
        assert times == whole[:len(times)], cut
        if cut % 97 and len(MAGIC) * 8 < cut < len(data) - 512:
            continue  # decoding is slow: every cut in the header and in the summary, where the footer is sought
        run_dir = tmp_path / f"cut{cut}"
        run_dir.mkdir()
        (run_dir / "run.mcap").write_bytes(data[:cut])
        run = load_run(run_dir)
        steps = [m.step for _, m in run.topics.get("state", [])]
        assert run.truncated and len(steps) + len(run.topics.get("query", [])) == len(times), cut
        if cut % 97 == 0 or cut == len(data) - len(MAGIC) - 1:  # the last: the whole summary repeats the channels
            assert recover(run_dir) == len(times)
            assert [m.step for _, m in load_run(run_dir).topics.get("state", [])] == steps == list(range(len(steps)))


def test_a_summary_decodes_only_what_it_reports_and_counts_the_eeg(tmp_path):
    """An hour of 64-channel EEG is 470 million samples: as Python floats, 15 GB. The summary
    reads the small topics and counts the bulk, and says the same as from every message."""
    log = RunLog(tmp_path / "live")
    for topic, type_name in (("/bci/eeg/raw", "bci_msgs/msg/EegChunk"), ("/bci/query", "bci_msgs/msg/Query"),
                             ("/bci/feedback", "bci_msgs/msg/Feedback"), ("/bci/state", "bci_msgs/msg/State")):
        log.add_topic(topic, type_name, QOS)
    for i in range(40):
        chunk = EegChunk(first_sample=32 * i, sfreq=2048.0, ch_names=[f"E{c}" for c in range(64)], n_samples=32,
                         data=[1e-6] * 64 * 32)
        log.write("/bci/eeg/raw", serialize_message(chunk), 10_000 + i)
        if i % 10 == 0:
            log.write("/bci/state", serialize_message(State(step=i)), 10_000 + i)
            log.write("/bci/query", serialize_message(Query(query_id=i)), 10_000 + i)
            log.write("/bci/feedback", serialize_message(Feedback(query_id=i, label=int(i % 20 == 0))), 10_001 + i)
    log.flush()
    shutil.copy(tmp_path / "live" / "run.mcap", tmp_path / "cut.mcap")  # as if the recorder were killed here
    log.close()
    for path in (tmp_path / "live", tmp_path / "cut.mcap"):
        run = load_run(path, topics=SUMMARY_TOPICS)
        assert set(run.topics) == {"query", "feedback"}  # state is not in a summary either
        assert run.counts == {"eeg/raw": 40, "query": 4, "feedback": 4, "state": 4}
        assert run.span_ns == (10_000, 10_039) and run.types["eeg/raw"] == "bci_msgs/msg/EegChunk"
        s = summarize(path)
        assert to_json(s) == to_json(summarize(load_run(path)))  # every message decoded
        assert s["messages"] == 52 and s["topics"]["eeg/raw"]["count"] == 40 and s["labels"] == 4
        assert s["labels_good"] == 2
    assert [c.first_sample for _, c in read_topics(tmp_path / "live", topics=("eeg/*",))["eeg/raw"]] == list(
        range(0, 1280, 32))
    held = load_run(tmp_path / "cut.mcap", topics=("eeg/raw", "query"), convert={"eeg/raw": lambda c: c.n_samples})
    assert held.topics["eeg/raw"] == [(10_000 + i, 32) for i in range(40)]  # only what convert returned
    assert [q.query_id for _, q in held.topics["query"]] == [0, 10, 20, 30]  # the others as they were


def test_a_damaged_chunk_is_left_out_and_named_and_every_other_record_reads(tmp_path):
    """Bytes gone bad on a disk or in a copy: the chunk they hit is left out, named by its byte
    offset and the log times it held, and the rest of the log reads, finished or cut short.
    A damaged record length loses what follows it, and says so."""
    import subprocess
    import sys
    write_log(tmp_path / "good", 9000)
    data = (tmp_path / "good" / "run.mcap").read_bytes()
    with open(tmp_path / "good" / "run.mcap", "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert len(chunks) >= 4
    hit, last = chunks[1], chunks[-1]
    bad = bytearray(data)
    middle = hit.chunk_start_offset + hit.chunk_length // 2
    bad[middle:middle + 16] = bytes(16)  # zeros, as a block the disk never wrote reads

    def held(chunk):
        return range(chunk.message_start_time - 1000, chunk.message_end_time - 1000 + 1)
    for name, body, lost in (("finished", bad, held(hit)),
                             ("cut", bad[:last.chunk_start_offset + 100],  # torn in the last chunk: it is lost too
                              [*held(hit), *range(chunks[-2].message_end_time - 1000 + 1, 9000)])):
        (tmp_path / name).mkdir()
        (tmp_path / name / "run.mcap").write_bytes(body)
        run = load_run(tmp_path / name)
        assert [d[:3] for d in run.damaged] == [(hit.chunk_start_offset, hit.message_start_time,
                                                 hit.message_end_time)], run.damaged
        assert [m.step for _, m in run.topics["state"]] == [i for i in range(9000) if i not in lost]
    shutil.copytree(tmp_path / "cut", tmp_path / "recovered")
    inspect = [sys.executable, str(pathlib.Path(__file__).parent.parent / "scripts" / "inspect_log.py")]
    done = subprocess.run([*inspect, "recover", str(tmp_path / "recovered")], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and f"left out 1 record(s) whose bytes do not read, at byte {hit.chunk_start_offset:,}" \
        in done.stdout, done.stdout + done.stderr
    recovered, cut = load_run(tmp_path / "recovered"), load_run(tmp_path / "cut")
    assert not recovered.truncated and recovered.counts == cut.counts and not recovered.damaged  # a finished bag
    assert [m.step for _, m in recovered.topics["state"]] == [m.step for _, m in cut.topics["state"]]
    first = bytearray(data)  # the chunk that defines the state topic: the summary defines it again
    first[chunks[0].chunk_start_offset + 100:chunks[0].chunk_start_offset + 116] = bytes(16)
    (tmp_path / "first").mkdir()
    (tmp_path / "first" / "run.mcap").write_bytes(first)
    assert [m.step for _, m in load_run(tmp_path / "first").topics["state"]] == [
        i for i in range(9000) if i not in held(chunks[0])]
    (tmp_path / "first_cut").mkdir()  # no summary to define it again: the topic's other messages are counted lost
    (tmp_path / "first_cut" / "run.mcap").write_bytes(first[:last.chunk_start_offset + 100])
    run = load_run(tmp_path / "first_cut")
    assert "state" not in run.counts and [d[3] for d in run.damaged][1:] == [
        f"{chunks[-2].message_end_time - chunks[1].message_start_time + 1} messages left out: the record that "
        "defined their topic does not read"]
    s = summarize(tmp_path / "finished")
    assert [d["offset"] for d in s["damaged"]] == [hit.chunk_start_offset] and s["messages"] == 9001 - len(held(hit))
    done = subprocess.run([*inspect, str(tmp_path / "finished")], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert f"DAMAGED: the record at byte {hit.chunk_start_offset:,} does not read, left out" in done.stdout
    cut_length = bytearray(data)
    cut_length[chunks[2].chunk_start_offset + 1:chunks[2].chunk_start_offset + 9] = (2 ** 60).to_bytes(8, "little")
    (tmp_path / "length").mkdir()
    (tmp_path / "length" / "run.mcap").write_bytes(cut_length)
    run = load_run(tmp_path / "length")
    assert [m.step for _, m in run.topics["state"]] == list(range(chunks[2].message_start_time - 1000))
    assert [d[3] for d in run.damaged] == [
        "the log's end does not read: a record's length is damaged, the records after it are lost"]


def test_a_node_is_silent_when_it_stops_reporting_before_the_others_not_before_the_recorder(tmp_path):
    """A clean stop: every node stops reporting together and the recorder logs on for seconds
    while they shut down. A hung node went quiet long before the others."""
    log = RunLog(tmp_path)
    log.add_topic("/bci/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", QOS)
    last_report_s = {"recorder": 10, "sim": 6, "arbiter": 6, "oracle": 3}  # the oracle hung at 3 s
    for second in range(11):
        names = [n for n, last in last_report_s.items() if second <= last]
        array = DiagnosticArray(status=[DiagnosticStatus(name=f"/bci/{n}") for n in names])
        log.write("/bci/diagnostics", serialize_message(array), second * 10 ** 9)
    log.close()
    assert summarize(tmp_path)["silent_nodes"] == ["oracle"]


def test_a_torn_log_with_no_room_to_rewrite_it_stays_as_it_was_until_there_is(tmp_path):
    import subprocess
    import sys
    from small_disk import small_disk
    with small_disk(tmp_path / "disk", 4 * 2 ** 20) as disk:
        log = write_log(disk.path, 3000, close=False)
        log.flush()
        log.abandon()  # as the recorder leaves it when a write fails
        torn = (disk.path / "run.mcap").read_bytes()
        disk.leave(len(torn) // 4)
        with pytest.raises(OSError, match="No space left on device"):
            recover(disk.path)
        assert (disk.path / "run.mcap").read_bytes() == torn
        assert sorted(p.name for p in disk.path.iterdir()) == ["filler", "run.mcap"]
        assert len(load_run(disk.path).topics["state"]) == 3000  # read as it is
        disk.make_room()
        inspect = [sys.executable, str(pathlib.Path(__file__).parent.parent / "scripts" / "inspect_log.py"), "recover"]
        done = subprocess.run([*inspect, str(disk.path)], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0 and "rewrote the 3001 messages" in done.stdout, done.stdout + done.stderr
        assert is_finished(disk.path / "run.mcap") and (disk.path / "run.mcap.killed").read_bytes() == torn
        assert [m.step for _, m in read_topics(disk.path)["state"]] == list(range(3000))
        again = subprocess.run([*inspect, str(disk.path)], capture_output=True, text=True, timeout=60)
        assert again.returncode == 0 and "is a finished log: nothing to do" in again.stdout
        by_log = subprocess.run([*inspect, str(disk.path / "run.mcap")], capture_output=True, text=True, timeout=60)
        assert by_log.returncode == 0 and "is a finished log: nothing to do" in by_log.stdout, by_log.stderr
        other = subprocess.run([*inspect, str(disk.path / "run.mcap.killed")], capture_output=True, text=True,
                               timeout=60)
        assert other.returncode == 2 and "killed is not a run's log (run.mcap): give its run directory" in other.stderr
