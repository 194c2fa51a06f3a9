"""
MCAP files of a recording: :func:`write_mcap` stores the raw messages, :func:`read_mcap` decodes.

Writes with the ``mcap-ros2-support`` writer, each message as CDR with its receive time as the
log time and its DDS source time as the publish time, and the ROS 2 message definitions as
rosbag2 writes them.
"""

from __future__ import annotations

import importlib
import os
import sys
from pathlib import Path
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from invpend_ros.tools.harness_parts.recorder import Sample, message_types

SEP = "=" * 80
_PRIMITIVE = {"double": "float64", "float": "float32", "octet": "byte", "boolean": "bool",
              "long double": "float64"}


def _type_name(msg_type: type) -> tuple[str, str]:
    """(package, Name) of a generated ROS message class."""
    return msg_type.__module__.split(".")[0], msg_type.__name__


def _msg_class(ref: str) -> type:
    pkg, name = ref.split("/")[0], ref.split("/")[-1]
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def _field_type(t: str) -> tuple[str, str | None]:
    """Introspection type (``sequence<double, 3>``…) → (.msg type text, nested type or None)."""
    suffix = ""
    if t.startswith("sequence<"):
        inner = t[len("sequence<"):-1]
        base, _, bound = inner.partition(",")
        t, suffix = base.strip(), (f"[<={bound.strip()}]" if bound else "[]")
    elif t.endswith("]") and "[" in t:
        t, _, size = t[:-1].partition("[")
        suffix = f"[{size}]"
    if t.startswith(("string<", "wstring<")):
        base, _, bound = t[:-1].partition("<")
        return f"{base}<={bound}{suffix}", None
    if "/" in t:
        return f"{t}{suffix}", t
    return f"{_PRIMITIVE.get(t, t)}{suffix}", None


def _msg_file(pkg: str, name: str) -> str | None:
    """Text of ``<share>/<pkg>/msg/<name>.msg`` if installed (ament index, then sys.prefix)."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(get_package_share_directory(pkg))
    except (LookupError, OSError, ValueError):
        pass
    dirs.append(os.path.join(sys.prefix, "share", pkg))
    for d in dirs:
        p = Path(d, "msg", f"{name}.msg")
        if p.is_file():
            return p.read_text()
    return None


def msgdef_text(msg_type: type, use_files: bool = True) -> tuple[str, str]:
    """
    Return (schema name ``pkg/msg/Name``, concatenated ROS 2 message definition) for MCAP.

    The definitions come from the installed ``.msg`` files when found (as rosbag2 writes
    them), else are generated from the class introspection; dependencies follow, each after
    a ``====`` line and ``MSG: pkg/Name``.
    """
    pkg, name = _type_name(msg_type)
    parts: list[str] = []
    done: set[str] = set()
    todo = [(f"{pkg}/{name}", msg_type)]
    while todo:
        ref, cls = todo.pop(0)
        if ref in done:
            continue
        done.add(ref)
        lines, nested = [], []
        for field, ftype in cls.get_fields_and_field_types().items():
            text, sub = _field_type(ftype)
            lines.append(f"{text} {field}")
            if sub:
                nested.append(sub)
        p, n = ref.split("/")
        body = (_msg_file(p, n) if use_files else None) or "\n".join(lines) + "\n"
        parts.append(body if not parts else f"{SEP}\nMSG: {ref}\n{body}")
        todo.extend((s, _msg_class(s)) for s in nested if s not in done)
    return f"{pkg}/msg/{name}", "\n".join(p.rstrip("\n") for p in parts) + "\n"


def to_plain(msg: Any) -> Any:
    """
    Convert a generated ROS message to the nested dicts the mcap-ros2 encoder accepts.

    rclpy keeps ``byte`` fields as 1-byte ``bytes`` and ``byte[]`` as a list of them, which the
    encoder does not take; they become ``int`` and ``bytes``.
    """
    if not hasattr(msg, "get_fields_and_field_types"):
        return msg
    out: dict[str, Any] = {}
    for field, ftype in msg.get_fields_and_field_types().items():
        v = getattr(msg, field)
        if ftype == "octet":
            v = v[0] if isinstance(v, (bytes, bytearray)) else int(v)
        elif "octet" in ftype and not isinstance(v, (bytes, bytearray)):
            v = b"".join(bytes(b) if isinstance(b, (bytes, bytearray)) else bytes([b]) for b in v)
        elif "/" in ftype:
            v = [to_plain(m) for m in v] if isinstance(v, (list, tuple)) else to_plain(v)
        elif isinstance(v, np.ndarray):
            v = v.tolist()
        out[field] = v
    return out


def write_mcap(path: str | os.PathLike, samples: Mapping[str, Sequence[Sample]],
               topic_names: Mapping[str, str] | None = None,
               metadata: Mapping[str, str] | None = None) -> Path:
    """
    Write every sample as a CDR message (log time = receive, publish time = DDS source).

    ``topic_names`` maps the table keys to resolved names (``/ns/true_state``); by default a
    relative topic is stored as ``/<topic>``.
    """
    from mcap_ros2.writer import Writer
    path = Path(path)
    names = dict(topic_names or {})
    types = message_types()
    with path.open("wb") as f:
        writer = Writer(f)
        schemas = {}
        for key, msg_type in types.items():
            if samples.get(key):
                schema_name, text = msgdef_text(msg_type)
                schemas[key] = writer.register_msgdef(schema_name, text)
        merged = sorted(((s.recv_ns, key, s) for key in schemas for s in samples[key]),
                        key=lambda e: e[0])
        seq: dict[str, int] = {}
        for recv, key, s in merged:
            topic = names.get(key) or ("/" + key.lstrip("/"))
            seq[key] = seq.get(key, 0) + 1
            writer.write_message(topic, schemas[key], to_plain(s.msg), log_time=recv,
                                 publish_time=s.source_ns or recv, sequence=seq[key])
        if metadata:
            writer.add_metadata("invpend_ros", {k: str(v) for k, v in metadata.items()})
        writer.finish()
    return path


def read_mcap(path: str | os.PathLike) -> Iterator[tuple[str, int, int, Any]]:
    """Yield ``(topic, log_time_ns, publish_time_ns, decoded message)`` in log-time order."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    with Path(path).open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, decoded in reader.iter_decoded_messages():
            yield channel.topic, message.log_time, message.publish_time, decoded
