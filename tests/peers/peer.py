#!/usr/bin/env python3
"""Real-peer side of tests/transport.rs and tests/node.rs: PyPI eclipse-zenoh,
cyclonedds, rclpy.

Every subcommand prints one JSON object per line on stdout ("events") and
exits 0 when it saw everything it was told to expect, 1 on time-out:

  {"event": "sent", "type": "ConverterMeasurement", "value": {...}}
  {"event": "received", "type": "StabilityMargin", "key": "...", "value": {...}}
  {"event": "query", "selector": "...", "values": [{...}, ...]}
  {"event": "late", "type": "TlroaBoundary", "value": {...}}   (DDS transient local)
  {"event": "graph", "nodes": [...], "topics": {...}}
  {"event": "done", "ok": true}

zenoh-stream / dds-stream / rclpy-stream (tests/node.rs) publish a given
JSONL file of measurements to the real monitor node and print everything it
published back as "received" events once the stream is done; rclpy-stream
with the message classes colcon generated from msgs/.

Values are the decoded messages as JSON (NaN -> null, as serde_json writes
it), so the Rust test compares them field by field with what it sent.
Types come from msgs/msg/*.msg via tlroa_idl; nothing is written twice.

Traffic: Zenoh only to the given tcp/127.0.0.1 endpoint with scouting off;
DDS only inside the private network namespace the test runs in.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import struct
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))


_emit_lock = threading.Lock()


def emit(**event) -> None:
    """One JSON line; callbacks run on the middleware's threads, hence the lock."""
    line = json.dumps(event, allow_nan=False) + "\n"
    with _emit_lock:
        sys.stdout.write(line)
        sys.stdout.flush()


def measurement(idl, converter: str, k: int):
    Time = idl.TYPES["ConverterMeasurement"].__annotations__["stamp"]
    return idl.TYPES["ConverterMeasurement"](
        stamp=Time(sec=1000 + k, nanosec=1000 * k + 7),
        converter_id=converter,
        v_d=563.4 + k,
        v_q=-1.5 * k,
        i_d=100.0 + 0.5 * k,
        i_q=-20.25,
        pll_angle=0.1 * k,
        pll_frequency=2.0 * math.pi * 50.0 + 0.01 * k,
    )


# Payloads that must come out as Inbound::Undecodable, not as a panic.
GARBAGE = [
    b"",
    b"\x00\x01\x00",
    b"not cdr at all, not even the header",
    b"\x00\x01\x00\x00\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff\xff",
]


class Expect:
    """Counts what arrived per type against what is expected."""

    def __init__(self, wanted: dict[str, int]):
        self.wanted = {k: v for k, v in wanted.items() if v > 0}
        self.got = {k: 0 for k in self.wanted}

    def add(self, name: str) -> None:
        self.got[name] = self.got.get(name, 0) + 1

    def satisfied(self) -> bool:
        return all(self.got.get(k, 0) >= v for k, v in self.wanted.items())


def open_zenoh(endpoint: str):
    """A peer session that talks only to the node's loopback endpoint."""
    import zenoh

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    return zenoh.open(conf)


def zenoh_peer(args) -> int:
    import zenoh

    import tlroa_idl as idl

    session = open_zenoh(args.endpoint)

    expect = Expect(
        {"StabilityMargin": args.margins, "ClearingWindows": args.windows, "TlroaBoundary": args.boundaries, "FarmSummary": args.summaries}
    )
    keys = {
        "StabilityMargin": "tlroa/*/stability_margin",
        "ClearingWindows": "tlroa/*/clearing_windows",
        "TlroaBoundary": "tlroa/*/boundary",
        "FarmSummary": "tlroa/farm_summary",
    }
    subs = []
    for name, key in keys.items():

        def on_sample(sample, name=name):
            value = idl.TYPES[name].deserialize(bytes(sample.payload.to_bytes()))
            emit(event="received", type=name, key=str(sample.key_expr), value=idl.to_jsonable(value))
            expect.add(name)

        subs.append(session.declare_subscriber(key, on_sample))

    deadline = time.monotonic() + args.timeout
    k = 0
    while (not expect.satisfied() or k < len(GARBAGE)) and time.monotonic() < deadline:
        m = measurement(idl, args.converter, k)
        session.put(f"tlroa/{args.converter}/measurement", m.serialize(), encoding=zenoh.Encoding.APPLICATION_CDR)
        emit(event="sent", type="ConverterMeasurement", value=idl.to_jsonable(m))
        if k < len(GARBAGE):
            session.put(f"tlroa/{args.converter}/measurement", GARBAGE[k])
            emit(event="sent_garbage", hex=GARBAGE[k].hex())
        k += 1
        time.sleep(0.05)

    ok = expect.satisfied()
    for selector in (f"tlroa/{args.converter}/boundary", f"tlroa/{args.converter}/boundary?ramp_rate={args.query_ramp}"):
        values = []
        for reply in session.get(selector, consolidation=zenoh.ConsolidationMode.NONE, timeout=5.0):
            if reply.ok is not None:
                v = idl.TYPES["TlroaBoundary"].deserialize(bytes(reply.ok.payload.to_bytes()))
                values.append(idl.to_jsonable(v))
            else:
                values.append({"error": str(reply.err.payload.to_string())})
        emit(event="query", selector=selector, values=values)
    for s in subs:
        s.undeclare()
    session.close()
    emit(event="done", ok=ok, got=expect.got)
    return 0 if ok else 1


CYCLONE_LO = (
    '<CycloneDDS><Domain Id="any"><General><Interfaces>'
    '<NetworkInterface name="lo" multicast="true"/>'
    "</Interfaces></General></Domain></CycloneDDS>"
)


def require_netns() -> None:
    if os.environ.get("TLROA_NETNS") != "1":
        sys.exit("DDS peers run only inside launch-scripts/netns-run.sh (private network namespace)")


def dds_peer(args) -> int:
    require_netns()
    os.environ.setdefault("CYCLONEDDS_URI", CYCLONE_LO)
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    import tlroa_idl as idl

    dp = DomainParticipant(args.domain)
    ns = args.namespace.rstrip("/")
    reliable = [Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(256)]
    latched = reliable + [Policy.Durability.TransientLocal]
    topic = {
        name: Topic(dp, f"rt{ns}/tlroa/{base}", idl.TYPES[name])
        for name, base in [
            ("ConverterMeasurement", "measurement"),
            ("StabilityMargin", "stability_margin"),
            ("ClearingWindows", "clearing_windows"),
            ("TlroaBoundary", "boundary"),
            ("FarmSummary", "farm_summary"),
        ]
    }
    writer = DataWriter(dp, topic["ConverterMeasurement"], qos=Qos(*reliable))
    readers = {
        "StabilityMargin": DataReader(dp, topic["StabilityMargin"], qos=Qos(*reliable)),
        "ClearingWindows": DataReader(dp, topic["ClearingWindows"], qos=Qos(*reliable)),
        "TlroaBoundary": DataReader(dp, topic["TlroaBoundary"], qos=Qos(*latched)),
        "FarmSummary": DataReader(dp, topic["FarmSummary"], qos=Qos(*reliable)),
    }
    expect = Expect(
        {"StabilityMargin": args.margins, "ClearingWindows": args.windows, "TlroaBoundary": args.boundaries, "FarmSummary": args.summaries}
    )
    deadline = time.monotonic() + args.timeout
    k = 0
    while not expect.satisfied() and time.monotonic() < deadline:
        m = measurement(idl, args.converter, k)
        writer.write(m)
        emit(event="sent", type="ConverterMeasurement", value=idl.to_jsonable(m))
        k += 1
        time.sleep(0.05)
        for name, reader in readers.items():
            for sample in reader.take(N=64):
                if isinstance(sample, idl.TYPES[name]):
                    emit(event="received", type=name, key=f"rt{ns}/tlroa", value=idl.to_jsonable(sample))
                    expect.add(name)
    ok = expect.satisfied()

    # A late joiner gets the boundaries from the writer's history
    # (reliable + transient local).
    late_wanted = args.boundaries if ok else 0
    late = DataReader(dp, topic["TlroaBoundary"], qos=Qos(*latched))
    late_got = 0
    late_deadline = time.monotonic() + 10.0
    while late_got < late_wanted and time.monotonic() < late_deadline:
        for sample in late.take(N=64):
            if isinstance(sample, idl.TYPES["TlroaBoundary"]):
                emit(event="late", type="TlroaBoundary", value=idl.to_jsonable(sample))
                late_got += 1
        time.sleep(0.05)
    ok = ok and late_got >= late_wanted
    emit(event="done", ok=ok, got=expect.got, late=late_got)
    return 0 if ok else 1


def dds_garbage(args) -> int:
    """Writes a *different* struct under the ConverterMeasurement type name, so
    the Rust reader gets bytes that end too early: must be Undecodable."""
    require_netns()
    os.environ.setdefault("CYCLONEDDS_URI", CYCLONE_LO)
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.idl import make_idl_struct
    from cyclonedds.idl import types as t
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    Short = make_idl_struct(
        "ConverterMeasurement_", "tlroa_msgs::msg::dds_::ConverterMeasurement_", {"v_d": t.float64}
    )
    dp = DomainParticipant(args.domain)
    ns = args.namespace.rstrip("/")
    tp = Topic(dp, f"rt{ns}/tlroa/measurement", Short)
    w = DataWriter(dp, tp, qos=Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(16)))
    deadline = time.monotonic() + args.timeout
    n = 0
    while time.monotonic() < deadline:
        w.write(Short(v_d=1.0 + n))
        emit(event="sent_garbage", n=n)
        n += 1
        time.sleep(0.1)
    emit(event="done", ok=True)
    return 0


def rclpy_graph(args) -> int:
    """Waits until real rclpy (Fast DDS) sees the node and the topic types."""
    require_netns()
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy

    rclpy.init(domain_id=args.domain)
    node = rclpy.create_node("tlroa_graph_probe")
    want_topics = dict(t.split("=", 1) for t in args.expect_topic)
    deadline = time.monotonic() + args.timeout
    ok = False
    nodes, topics = [], {}
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.2)
        nodes = [f"{ns.rstrip('/')}/{n}" for n, ns in node.get_node_names_and_namespaces()]
        topics = {name: types for name, types in node.get_topic_names_and_types()}
        if args.expect_node in nodes and all(
            ty in topics.get(name, []) for name, ty in want_topics.items()
        ):
            ok = True
            break
    emit(event="graph", nodes=sorted(nodes), topics=topics)
    node.destroy_node()
    rclpy.shutdown()
    emit(event="done", ok=ok)
    return 0 if ok else 1


def cdr_stamp(data: bytes) -> float:
    """The leading builtin_interfaces/Time of a CDR payload [s], without a full
    decode (cheap enough for a middleware callback)."""
    order = "<" if data[1:2] == b"\x01" else ">"
    sec, nanosec = struct.unpack_from(order + "iI", data, 4)
    return sec + nanosec * 1e-9


class Stream:
    """Publishes a measurement sequence (JSON lines, as serde_json writes
    ConverterMeasurement) to the real monitor node and collects what it
    publishes back.

    Paced twice: at most `rate` measurements per second, and never more than
    `window_s` of stream time ahead of the newest StabilityMargin received
    (the node publishes one at least every 1/normal_margin_rate_hz of stream
    time), so a busy machine slows the stream down instead of overflowing a
    queue somewhere. Done when a margin stamped at or after `until_stamp`
    has arrived, then lingers briefly for what is still on its way."""

    def __init__(self, idl, args):
        self.idl = idl
        self.args = args
        with open(args.file) as f:
            self.measurements = [
                idl.from_jsonable("ConverterMeasurement", json.loads(line)) for line in f if line.strip()
            ]
        if not self.measurements:
            sys.exit(f"{args.file}: no measurement")
        self.lock = threading.Lock()
        self.received = []  # (type, key, value or CDR bytes)
        self.latest_margin = self.stamp(0) - 1e-9

    def stamp(self, k: int) -> float:
        t = self.measurements[k].stamp
        return t.sec + t.nanosec * 1e-9

    def add(self, name: str, key: str, value, stamp=None) -> None:
        with self.lock:
            self.received.append((name, key, value))
            if name == "StabilityMargin" and stamp is not None:
                self.latest_margin = max(self.latest_margin, stamp)

    def run(self, publish, poll) -> bool:
        """publish(k) sends measurement k; poll() fetches what arrived (for
        middlewares without callbacks). False on time-out."""
        a = self.args
        deadline = time.monotonic() + a.timeout
        period = 1.0 / a.rate
        start = time.monotonic()
        due = start
        waited = 0.0
        for k in range(len(self.measurements)):
            t = self.stamp(k)
            while True:
                if k % 16 == 0:
                    poll()
                now = time.monotonic()
                if now > deadline:
                    emit(event="timeout", sent=k, latest_margin=self.latest_margin)
                    return False
                ahead = t - self.latest_margin > a.window_s
                if not ahead and now >= due:
                    break
                if ahead:
                    poll()
                    waited += 0.0005
                time.sleep(0.0005)
            publish(k)
            # Never catch up after a stall: a burst would overflow a shallow
            # best-effort reader (the node's DDS history) behind a stalled task.
            due = max(due + period, time.monotonic())
        emit(event="sent_all", count=len(self.measurements), seconds=time.monotonic() - start, waited_s=waited)
        while self.latest_margin < a.until_stamp:
            poll()
            if time.monotonic() > deadline:
                emit(event="timeout", sent=len(self.measurements), latest_margin=self.latest_margin)
                return False
            time.sleep(0.005)
        end = time.monotonic() + a.linger
        while time.monotonic() < end:
            poll()
            time.sleep(0.01)
        return True

    def report(self, ok: bool) -> int:
        got = {}
        with self.lock:
            received = list(self.received)
        for name, key, value in received:
            if isinstance(value, (bytes, bytearray)):
                value = self.idl.TYPES[name].deserialize(bytes(value))
            emit(event="received", type=name, key=key, value=self.idl.to_jsonable(value))
            got[name] = got.get(name, 0) + 1
        emit(event="done", ok=ok, got=got)
        return 0 if ok else 1


def zenoh_stream(args) -> int:
    import zenoh

    import tlroa_idl as idl

    stream = Stream(idl, args)
    session = open_zenoh(args.endpoint)
    subs = []
    for name, base in [
        ("StabilityMargin", "stability_margin"),
        ("ClearingWindows", "clearing_windows"),
        ("TlroaBoundary", "boundary"),
    ]:

        def on_sample(sample, name=name):
            data = bytes(sample.payload.to_bytes())
            stamp = cdr_stamp(data) if name == "StabilityMargin" else None
            stream.add(name, str(sample.key_expr), data, stamp)

        subs.append(session.declare_subscriber(f"tlroa/{args.converter}/{base}", on_sample))
    # Blocking congestion control: a full link waits instead of dropping.
    pub = session.declare_publisher(
        f"tlroa/{args.converter}/measurement",
        encoding=zenoh.Encoding.APPLICATION_CDR,
        congestion_control=zenoh.CongestionControl.BLOCK,
    )
    match_deadline = time.monotonic() + 20.0
    while not pub.matching_status.matching and time.monotonic() < match_deadline:
        time.sleep(0.02)
    matched = pub.matching_status.matching
    emit(event="matched", ok=matched)
    time.sleep(0.3)  # let our subscriptions reach the node as well
    payloads = [m.serialize() for m in stream.measurements]
    ok = matched and stream.run(lambda k: pub.put(payloads[k]), lambda: None)
    pub.undeclare()
    for s in subs:
        s.undeclare()
    session.close()
    return stream.report(ok)


def dds_stream(args) -> int:
    require_netns()
    os.environ.setdefault("CYCLONEDDS_URI", CYCLONE_LO)
    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    import tlroa_idl as idl

    stream = Stream(idl, args)
    dp = DomainParticipant(args.domain)
    ns = args.namespace.rstrip("/")
    reliable = Policy.Reliability.Reliable(duration(seconds=1))
    # Keep everything that arrives: the test checks every margin.
    keep_all = [reliable, Policy.History.KeepAll]
    topic = {
        name: Topic(dp, f"rt{ns}/tlroa/{base}", idl.TYPES[name])
        for name, base in [
            ("ConverterMeasurement", "measurement"),
            ("StabilityMargin", "stability_margin"),
            ("ClearingWindows", "clearing_windows"),
            ("TlroaBoundary", "boundary"),
        ]
    }
    writer = DataWriter(dp, topic["ConverterMeasurement"], qos=Qos(reliable, Policy.History.KeepLast(256)))
    readers = {
        "StabilityMargin": DataReader(dp, topic["StabilityMargin"], qos=Qos(*keep_all)),
        "ClearingWindows": DataReader(dp, topic["ClearingWindows"], qos=Qos(*keep_all)),
        "TlroaBoundary": DataReader(
            dp, topic["TlroaBoundary"], qos=Qos(*keep_all, Policy.Durability.TransientLocal)
        ),
    }

    def poll() -> None:
        for name, reader in readers.items():
            for sample in reader.take(N=512):
                if isinstance(sample, idl.TYPES[name]):
                    stamp = sample.stamp.sec + sample.stamp.nanosec * 1e-9 if name == "StabilityMargin" else None
                    stream.add(name, f"rt{ns}/tlroa", sample, stamp)

    match_deadline = time.monotonic() + 20.0

    def matched() -> bool:
        return bool(writer.get_matched_subscriptions()) and all(
            reader.get_matched_publications() for reader in readers.values()
        )

    while not matched() and time.monotonic() < match_deadline:
        time.sleep(0.05)
    ok = matched()
    emit(event="matched", ok=ok)
    time.sleep(0.5)  # the node's writers discover our readers on their own schedule
    ok = ok and stream.run(lambda k: writer.write(stream.measurements[k]), poll)
    return stream.report(ok)


class RclpyTypes:
    """The `idl` interface of `Stream`, on the Python classes colcon generated
    from msgs/ (`tlroa_msgs.msg`): what a ROS 2 user's code works with."""

    def __init__(self):
        import tlroa_msgs.msg as msg

        self.TYPES = {n: getattr(msg, n) for n in ("ConverterMeasurement", "StabilityMargin", "ClearingWindows", "TlroaBoundary")}

    def from_jsonable(self, name: str, obj: dict):
        def fill(m, obj):
            for field in m.get_fields_and_field_types():
                v, current = obj[field], getattr(m, field)
                if hasattr(current, "get_fields_and_field_types"):
                    fill(current, v)
                else:
                    setattr(m, field, math.nan if v is None else v)
            return m

        return fill(self.TYPES[name](), obj)

    def to_jsonable(self, value):
        if hasattr(value, "get_fields_and_field_types"):
            return {f: self.to_jsonable(getattr(value, f)) for f in value.get_fields_and_field_types()}
        if isinstance(value, (str, bytes)):
            return value
        if hasattr(value, "__iter__"):  # list, array.array, numpy array
            return [self.to_jsonable(v) for v in value]
        if isinstance(value, float) and math.isnan(value):
            return None
        return value


def with_overlay(prefix: str) -> None:
    """Re-executes this process with the colcon overlay at `prefix` in its
    environment, as `. install/local_setup.sh` would set it: the loader reads
    LD_LIBRARY_PATH only at start-up."""
    pkg = os.path.join(prefix, "tlroa_msgs")
    lib = os.path.join(pkg, "lib")
    if lib in os.environ.get("LD_LIBRARY_PATH", "").split(":"):
        return
    env = dict(os.environ)
    site = os.path.join(lib, f"python{sys.version_info.major}.{sys.version_info.minor}", "site-packages")
    for var, value in [("LD_LIBRARY_PATH", lib), ("PYTHONPATH", site), ("AMENT_PREFIX_PATH", pkg)]:
        env[var] = value + (":" + env[var] if env.get(var) else "")
    os.execve(sys.executable, [sys.executable] + sys.argv, env)


def rclpy_stream(args) -> int:
    """dds-stream's job done by rclpy (Fast DDS) with the message classes
    colcon generated from msgs/: typed publish and subscribe, no hand IDL."""
    with_overlay(args.overlay)
    require_netns()
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    types = RclpyTypes()
    stream = Stream(types, args)
    rclpy.init(domain_id=args.domain)
    node = rclpy.create_node("tlroa_rclpy_peer")
    ns = args.namespace.rstrip("/")
    keep_all = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
    late = QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )
    subs = []
    for name, base, qos in [
        ("StabilityMargin", "stability_margin", keep_all),
        ("ClearingWindows", "clearing_windows", keep_all),
        ("TlroaBoundary", "boundary", late),
    ]:

        def on_msg(m, name=name):
            stamp = m.stamp.sec + m.stamp.nanosec * 1e-9 if name == "StabilityMargin" else None
            stream.add(name, f"{ns}/tlroa/{base}", m, stamp)

        subs.append(node.create_subscription(types.TYPES[name], f"{ns}/tlroa/{base}", on_msg, qos))
    pub = node.create_publisher(
        types.TYPES["ConverterMeasurement"],
        f"{ns}/tlroa/measurement",
        QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=256, reliability=ReliabilityPolicy.RELIABLE),
    )

    def poll() -> None:
        rclpy.spin_once(node, timeout_sec=0)

    def matched() -> bool:
        return pub.get_subscription_count() > 0 and all(s.get_publisher_count() > 0 for s in subs)

    match_deadline = time.monotonic() + 20.0
    while not matched() and time.monotonic() < match_deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    ok = matched()
    emit(event="matched", ok=ok)
    end = time.monotonic() + 0.5  # the node's writers discover our readers on their own schedule
    while time.monotonic() < end:
        poll()
    # spin_once takes one callback per call: drain what is ready.
    def drain() -> None:
        for _ in range(64):
            poll()

    ok = ok and stream.run(lambda k: pub.publish(stream.measurements[k]), drain)
    code = stream.report(ok)
    node.destroy_node()
    rclpy.shutdown()
    return code


def png_colors(args) -> int:
    """Size of a PNG and how many of its pixels are near each given colour
    (the viewer screenshot test)."""
    from PIL import Image

    img = Image.open(args.file).convert("RGB")
    want = [tuple(int(c) for c in spec.split(",")) for spec in args.color]
    counts = [0] * len(want)
    data = img.tobytes()
    for i in range(0, len(data), 3):
        r, g, b = data[i], data[i + 1], data[i + 2]
        for k, (wr, wg, wb) in enumerate(want):
            if abs(r - wr) + abs(g - wg) + abs(b - wb) <= args.tolerance:
                counts[k] += 1
    emit(event="png", width=img.width, height=img.height, colors=[list(c) for c in want], counts=counts)
    emit(event="done", ok=True)
    return 0


def msg_spec(args) -> int:
    """The .msg files as ROS 2's own parser (rosidl_adapter) reads them."""
    from rosidl_adapter.parser import parse_message_file

    import tlroa_idl as idl

    specs = {}
    for path in sorted(idl.MSG_DIR.glob("*.msg")):
        spec = parse_message_file(idl.PACKAGE, str(path))
        own = f"{idl.PACKAGE}/"
        specs[path.stem] = {
            "fields": [[f.name, str(f.type).removeprefix(own)] for f in spec.fields],
            "constants": [[c.name, str(c.type), c.value] for c in spec.constants],
        }
    emit(event="msg_spec", specs=specs)
    emit(event="done", ok=True)
    return 0


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)

    def common(sp, timeout=20.0):
        sp.add_argument("--converter", default="wt1")
        sp.add_argument("--timeout", type=float, default=timeout)
        sp.add_argument("--margins", type=int, default=1)
        sp.add_argument("--windows", type=int, default=1)
        sp.add_argument("--boundaries", type=int, default=1)
        sp.add_argument("--summaries", type=int, default=1)

    z = sub.add_parser("zenoh")
    z.add_argument("--endpoint", required=True, help="tcp/127.0.0.1:PORT of the Rust side")
    z.add_argument("--query-ramp", type=float, default=20.0)
    common(z)
    for name in ("dds", "dds-garbage", "rclpy-graph"):
        d = sub.add_parser(name)
        d.add_argument("--domain", type=int, default=0)
        d.add_argument("--namespace", default="/")
        if name == "rclpy-graph":
            d.add_argument("--timeout", type=float, default=30.0)
            d.add_argument("--expect-node", required=True)
            d.add_argument("--expect-topic", action="append", default=[], help="NAME=TYPE")
        else:
            common(d)
    for name in ("zenoh-stream", "dds-stream", "rclpy-stream"):
        st = sub.add_parser(name, help="publish a JSONL measurement file to the real node, collect its output")
        st.add_argument("--file", required=True, help="ConverterMeasurement per line, as serde_json writes it")
        st.add_argument("--converter", default="wt1")
        st.add_argument("--rate", type=float, default=2000.0, help="measurements per wall-clock second at most")
        st.add_argument("--window-s", type=float, default=0.15, help="stream time ahead of the newest margin at most")
        st.add_argument("--until-stamp", type=float, required=True, help="done once a margin this late arrived [s]")
        st.add_argument("--linger", type=float, default=0.5)
        st.add_argument("--timeout", type=float, default=60.0)
        if name == "zenoh-stream":
            st.add_argument("--endpoint", required=True, help="tcp/127.0.0.1:PORT of the node")
        else:
            st.add_argument("--domain", type=int, default=0)
            st.add_argument("--namespace", default="/")
        if name == "rclpy-stream":
            st.add_argument("--overlay", required=True, help="install/ of the colcon build of msgs/ (launch-scripts/build-msgs.sh)")
    sub.add_parser("msg-spec")
    pc = sub.add_parser("png-colors")
    pc.add_argument("--file", required=True)
    pc.add_argument("--color", action="append", default=[], help="R,G,B")
    pc.add_argument("--tolerance", type=int, default=30, help="L1 distance in RGB")
    args = p.parse_args()
    return {
        "msg-spec": msg_spec,
        "png-colors": png_colors,
        "zenoh": zenoh_peer,
        "dds": dds_peer,
        "dds-garbage": dds_garbage,
        "rclpy-graph": rclpy_graph,
        "zenoh-stream": zenoh_stream,
        "dds-stream": dds_stream,
        "rclpy-stream": rclpy_stream,
    }[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
