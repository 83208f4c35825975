"""Writes XDF files the way LabRecorder does, for the tests: the chunk layout of the XDF
specification (github.com/sccn/xdf/wiki/Specifications), each stream's header being its LSL
stream info as XML (pylsl's as_xml), samples with their timestamps, clock offsets, footers."""
import struct

import numpy as np


def _varlen(n: int) -> bytes:
    if n < 256:
        return b"\x01" + struct.pack("<B", n)
    return b"\x04" + struct.pack("<I", n) if n < 2 ** 32 else b"\x08" + struct.pack("<Q", n)


def _chunk(tag: int, content: bytes, stream_id: int = None) -> bytes:
    body = struct.pack("<H", tag) + (b"" if stream_id is None else struct.pack("<I", stream_id)) + content
    return _varlen(len(body)) + body


def _samples(stamps, values, strings: bool) -> bytes:
    out = [_varlen(len(stamps))]
    for t, v in zip(stamps, values):
        out.append(b"\x08" + struct.pack("<d", t))
        out += [_varlen(len(text.encode())) + text.encode() for text in v] if strings else [v.tobytes()]
    return b"".join(out)


def write_xdf(path, streams, chunk: int = 512):
    """streams: (info_xml, stamps, values): values float32 samples x channels, or for a string
    stream a list of one-string samples."""
    out = [b"XDF:", _chunk(1, b'<?xml version="1.0"?><info><version>1.0</version></info>')]
    for sid, (xml, _, _) in enumerate(streams, 1):
        out.append(_chunk(2, xml.encode(), sid))
    for sid, (_, stamps, values) in enumerate(streams, 1):
        strings = not isinstance(values, np.ndarray)
        values = values if strings else np.ascontiguousarray(values, "<f4")
        for a in range(0, len(stamps), chunk):
            out.append(_chunk(3, _samples(stamps[a:a + chunk], values[a:a + chunk], strings), sid))
        for t in np.linspace(stamps[0], stamps[-1], 3) if len(stamps) else []:
            out.append(_chunk(4, struct.pack("<dd", t, 0.0), sid))  # the recorder's clock is the stream's
        footer = (f'<?xml version="1.0"?><info><first_timestamp>{stamps[0] if len(stamps) else 0}</first_timestamp>'
                  f'<last_timestamp>{stamps[-1] if len(stamps) else 0}</last_timestamp>'
                  f'<sample_count>{len(stamps)}</sample_count></info>')
        out.append(_chunk(6, footer.encode(), sid))
    path.write_bytes(b"".join(out))
    return path
