#!/usr/bin/env python3
"""Check a bag written by furuta-recorder with independent readers.

    validate_bag.py BAG [--expect EXPECT.json] [--allow-warnings]

BAG is a rosbag2 bag directory (metadata.yaml + one .mcap) or an .mcap file (its directory is then
read as the bag directory too when it holds a metadata.yaml). Checks:

1. mcap + mcap-ros2-support: header profile `ros2`, schemas `ros2msg`, channels `cdr` with
   `offered_qos_profiles` / `topic_type_hash`; every message decoded by the ros2 decoder factory,
   once through the indexed (seeking) reader in log-time order and once through the linear reader;
   counts equal to the summary statistics; every payload starts with the CDR header 00 01 00 00.
2. rosbags: the .mcap file alone through rosbags' MCAP storage reader, and the directory through
   AnyReader (which reads metadata.yaml); every message deserialized with a typestore registered
   from the bag's own schemas; metadata.yaml counts equal to the file's.
3. pymcap-cli doctor: no errors (and no warnings unless --allow-warnings).
4. @mcap/core (the TypeScript reader Foxglove uses, with @mcap/support's zstd/lz4 decoders, from
   npm; tests/js/read_mcap.mjs): every message read through the indexed reader, topics and times.

A split bag (--split) is checked file by file and as one directory.

With --expect, the decoded messages must equal the JSON list
    {"messages": [{"topic": ..., "log_time": ns, "publish_time": ns, "fields": {"a.b": value}}]}
in log-time order (field paths are dotted attribute paths).

Prints one line per check; exits 1 if any check failed.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import traceback
from pathlib import Path

FAILURES: list[str] = []


def check(name: str):
    """Run a check, record a failure instead of stopping at the first."""

    def wrap(fn):
        def run(*args, **kwargs):
            try:
                detail = fn(*args, **kwargs)
                print(f"PASS {name}{': ' + detail if detail else ''}")
            except Exception as exc:  # noqa: BLE001 - every failure is reported
                FAILURES.append(name)
                print(f"FAIL {name}: {exc}")
                traceback.print_exc(limit=3)

        return run

    return wrap


def resolve(bag: Path, split: bool) -> tuple[list[Path], Path | None]:
    if bag.is_dir():
        files = sorted(bag.glob("*.mcap"), key=lambda f: int(f.stem.rsplit("_", 1)[-1]))
        if not files or (len(files) != 1 and not split):
            raise SystemExit(f"{bag}: expected one .mcap file (or --split), found {[f.name for f in files]}")
        return files, bag
    return [bag], bag.parent if (bag.parent / "metadata.yaml").exists() else None


def each_file(fn):
    """Run a per-file reader over every file of a split bag and concatenate what it read."""

    def run(paths: list[Path], expect: dict | None) -> str:
        got = []
        for p in paths:
            got.extend(fn(p))
        return compare(fn.__name__, got, expect)

    run.__name__ = fn.__name__
    return run


def field(obj, path: str):
    for part in path.split("."):
        obj = getattr(obj, part)
    if hasattr(obj, "tolist"):  # rosbags gives numpy arrays for numeric sequences
        obj = obj.tolist()
    return obj


def compare(reader: str, got: list[tuple[str, int, int, object]], expect: dict | None) -> str:
    if expect is None:
        return f"{len(got)} messages"
    want = expect["messages"]
    if len(got) != len(want):
        raise AssertionError(f"{reader}: {len(got)} messages, expected {len(want)}")
    for i, ((topic, log_time, publish_time, msg), w) in enumerate(zip(got, want)):
        if topic != w["topic"] or log_time != w["log_time"]:
            raise AssertionError(
                f"{reader}: message {i} is {topic}@{log_time}, expected {w['topic']}@{w['log_time']}"
            )
        if publish_time is not None and publish_time != w["publish_time"]:
            raise AssertionError(f"{reader}: message {i} publish_time {publish_time} != {w['publish_time']}")
        for path, value in w["fields"].items():
            v = field(msg, path)
            if v != value:
                raise AssertionError(f"{reader}: message {i} ({topic}) field {path} = {v!r}, expected {value!r}")
    return f"{len(got)} messages equal to the expected values"


@check("mcap-ros2-support: indexed reader decodes every message")
@each_file
def check_mcap_indexed(mcap_path: Path) -> list:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with mcap_path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2", f"header profile {header.profile!r}"
        summary = reader.get_summary()
        assert summary is not None, "no summary section"
        assert summary.statistics is not None, "no statistics record"
        assert summary.chunk_indexes or summary.statistics.message_count == 0, "no chunk indexes"
        for s in summary.schemas.values():
            assert s.encoding == "ros2msg", f"schema {s.name} encoding {s.encoding!r}"
            assert "/msg/" in s.name, f"schema name {s.name!r} is not pkg/msg/Type"
        for c in summary.channels.values():
            assert c.message_encoding == "cdr", f"channel {c.topic} encoding {c.message_encoding!r}"
            assert "offered_qos_profiles" in c.metadata, f"channel {c.topic} lacks offered_qos_profiles"
            assert "topic_type_hash" in c.metadata, f"channel {c.topic} lacks topic_type_hash"
        got = []
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            assert message.data[:4] == b"\x00\x01\x00\x00", f"{channel.topic}: payload header {message.data[:4]!r}"
            got.append((channel.topic, message.log_time, message.publish_time, decoded))
        stats = summary.statistics
        assert len(got) == stats.message_count, f"read {len(got)}, statistics say {stats.message_count}"
        if got:
            assert stats.message_start_time == min(g[1] for g in got)
            assert stats.message_end_time == max(g[1] for g in got)
    return got


@check("mcap-ros2-support: linear (non-seeking) reader decodes every message")
@each_file
def check_mcap_linear(mcap_path: Path) -> list:
    from mcap.reader import NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory

    with mcap_path.open("rb") as f:
        reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()], validate_crcs=True)
        got = [
            (c.topic, m.log_time, m.publish_time, d) for _, c, m, d in reader.iter_decoded_messages()
        ]
    got.sort(key=lambda g: g[1])  # file order; our writer keeps log-time order per chunk
    return got


def typestore_from(connections):
    from rosbags.typesys import Stores, get_typestore, get_types_from_msg

    store = get_typestore(Stores.EMPTY)
    types = {}
    for conn in connections:
        text = conn.msgdef.data
        assert text or conn.msgcount == 0, f"{conn.topic}: no message definition in the bag"
        types.update(get_types_from_msg(text, conn.msgtype))
    store.register(types)
    return store


@check("rosbags: MCAP storage reader on the file alone")
@each_file
def check_rosbags_file(mcap_path: Path) -> list:
    from rosbags.rosbag2.storage_mcap import McapReader

    reader = McapReader(mcap_path)
    reader.open()
    try:
        store = typestore_from(reader.connections)
        got = []
        for conn, timestamp, raw in reader.messages(reader.connections):
            msg = store.deserialize_cdr(raw, conn.msgtype)
            got.append((conn.topic, timestamp, None, msg))
        for conn in reader.connections:
            qos = conn.ext.offered_qos_profiles
            assert qos, f"{conn.topic}: rosbags parsed no offered_qos_profiles"
    finally:
        reader.close()
    return got


@check("rosbags: AnyReader on the bag directory (metadata.yaml)")
def check_rosbags_dir(bag_dir: Path, expect: dict | None) -> str:
    from rosbags.highlevel import AnyReader
    from rosbags.rosbag2 import Reader

    # metadata.yaml against the file: counts, times, QoS.
    with Reader(bag_dir) as r2:
        n = sum(c.msgcount for c in r2.connections)
        assert n == r2.message_count, f"metadata.yaml topic counts sum to {n}, message_count {r2.message_count}"
        for c in r2.connections:
            assert c.ext.offered_qos_profiles, f"{c.topic}: metadata.yaml QoS did not parse"
            assert c.ext.serialization_format == "cdr"
        yaml_counts = {c.topic: c.msgcount for c in r2.connections}
        start, end = r2.start_time, r2.end_time
    with AnyReader([bag_dir]) as reader:
        store = typestore_from(reader.connections)
        got = []
        file_counts: dict[str, int] = {}
        for conn, timestamp, raw in reader.messages(connections=reader.connections):
            got.append((conn.topic, timestamp, None, store.deserialize_cdr(raw, conn.msgtype)))
            file_counts[conn.topic] = file_counts.get(conn.topic, 0) + 1
    for topic, count in yaml_counts.items():
        assert file_counts.get(topic, 0) == count, f"{topic}: metadata.yaml says {count}, file has {file_counts.get(topic, 0)}"
    if got:
        # rosbags reports end as last + 1 ns.
        assert start == min(g[1] for g in got), f"metadata.yaml start {start}"
        assert end == max(g[1] for g in got) + 1, f"metadata.yaml end {end}"
    return compare("rosbags AnyReader", got, expect)


@check("pymcap-cli doctor")
def check_doctor(paths: list[Path], allow_warnings: bool) -> str:
    return "; ".join(doctor(p, allow_warnings) for p in paths)


@check("@mcap/core (TypeScript, Foxglove's reader): indexed reader decodes every chunk and message")
def check_typescript(paths: list[Path], expect: dict | None) -> str:
    script = Path(__file__).resolve().parent.parent / "js" / "read_mcap.mjs"
    node_modules = script.parent / "node_modules" / "@mcap" / "core"
    assert node_modules.is_dir(), f"{node_modules} missing: run tests/run.sh (it installs the npm packages)"
    got = []
    for p in paths:
        out = subprocess.run(["node", str(script), str(p)], capture_output=True, text=True)
        assert out.returncode == 0, f"{p.name}: {out.stderr.strip()[-800:]}"
        for line in out.stdout.splitlines():
            rec = json.loads(line)
            got.append((rec["topic"], int(rec["log_time"]), int(rec["publish_time"]), None))
    if expect is not None:
        want = [(m["topic"], m["log_time"], m["publish_time"]) for m in expect["messages"]]
        assert [g[:3] for g in got] == want, f"{len(got)} messages read, {len(want)} expected, or a topic/time differs"
    return f"{len(got)} messages"


def doctor(mcap_path: Path, allow_warnings: bool) -> str:
    exe = shutil.which("pymcap-cli", path=str(Path(sys.executable).parent)) or shutil.which("pymcap-cli")
    assert exe, "pymcap-cli not found next to this Python nor on PATH"
    p = subprocess.run([exe, "doctor", str(mcap_path), "--format", "jsonl"], capture_output=True, text=True)
    findings = []
    for line in p.stdout.splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if rec.get("type") == "finding":
            findings.append(rec)
    errors = [f for f in findings if f["severity"] == "error"]
    warnings = [f for f in findings if f["severity"] == "warning"]
    infos = [f for f in findings if f["severity"] == "info"]
    for f in findings:
        print(f"  doctor {f['severity']}: {f['code']} at {f['offset']} ({f['record']}): {f['message']}")
    bad = errors + ([] if allow_warnings else warnings)
    if bad or (p.returncode != 0 and not (allow_warnings and not errors)):
        raise AssertionError(
            f"{len(errors)} errors, {len(warnings)} warnings (exit {p.returncode}); stderr: {p.stderr.strip()[-500:]}"
        )
    return f"{len(errors)} errors, {len(warnings)} warnings, {len(infos)} infos"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("bag", type=Path)
    ap.add_argument("--expect", type=Path)
    ap.add_argument("--allow-warnings", action="store_true")
    ap.add_argument("--split", action="store_true", help="the bag directory holds several files (bag_0, bag_1, ...)")
    args = ap.parse_args()
    paths, bag_dir = resolve(args.bag, args.split)
    expect = json.loads(args.expect.read_text()) if args.expect else None
    check_mcap_indexed(paths, expect)
    check_mcap_linear(paths, expect)
    check_rosbags_file(paths, expect)
    if bag_dir is not None:
        check_rosbags_dir(bag_dir, expect)
    else:
        print("SKIP rosbags AnyReader: no metadata.yaml next to the file")
    check_doctor(paths, args.allow_warnings)
    check_typescript(paths, expect)
    if FAILURES:
        print(f"{len(FAILURES)} check(s) failed: {', '.join(FAILURES)}")
        return 1
    print("all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
