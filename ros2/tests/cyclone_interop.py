"""Interop check from an independent DDS implementation (Eclipse Cyclone DDS, Python binding).

Run by ros2/tests/cyclone_interop.rs against roep's ROS 2 nodes on loopback. Speaks ROS 2 over
plain DDS: `rt/` topic names, `pkg::msg::dds_::Type_` type names, XCDR1 (classic CDR) payloads.

Checks, each printed as a JSON line; the exit status is 0 only if all pass:
  scan_exact    a LaserScan with known field values published by Rust arrives unchanged
  scan_sim      the simulator's /scan arrives, shaped like its LiDAR (541 beams, 270 degrees)
  twist_echo    a Twist published here comes back unchanged through a Rust echo node
  answer        a question published here is answered on the answer topic, correctly
"""

import argparse
import json
import math
import os
import sys
import time
from dataclasses import dataclass


def cyclone_config(domain: int) -> str:
    # Loopback only, unicast discovery (Linux `lo` has no multicast): peers on 127.0.0.1.
    return (
        f'<CycloneDDS><Domain id="{domain}"><General><Interfaces>'
        '<NetworkInterface address="127.0.0.1"/></Interfaces>'
        "<AllowMulticast>false</AllowMulticast></General>"
        "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
        "<MaxAutoParticipantIndex>20</MaxAutoParticipantIndex>"
        '<Peers><Peer address="127.0.0.1"/></Peers></Discovery></Domain></CycloneDDS>'
    )


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--domain", type=int, required=True)
    ap.add_argument("--question", required=True)
    ap.add_argument("--expect-answer", required=True, choices=["yes", "no"])
    ap.add_argument("--timeout", type=float, default=40.0)
    args = ap.parse_args()

    from cyclonedds.core import Policy, Qos
    from cyclonedds.domain import Domain, DomainParticipant
    from cyclonedds.idl import IdlStruct
    import cyclonedds.idl.types as t
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    @dataclass
    class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
        sec: t.int32
        nanosec: t.uint32

    @dataclass
    class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
        stamp: Time
        frame_id: str

    @dataclass
    class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
        data: str

    @dataclass
    class Vector3(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
        x: t.float64
        y: t.float64
        z: t.float64

    @dataclass
    class Twist(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
        linear: Vector3
        angular: Vector3

    @dataclass
    class LaserScan(IdlStruct, typename="sensor_msgs::msg::dds_::LaserScan_"):
        header: Header
        angle_min: t.float32
        angle_max: t.float32
        angle_increment: t.float32
        time_increment: t.float32
        scan_time: t.float32
        range_min: t.float32
        range_max: t.float32
        ranges: t.sequence[t.float32]
        intensities: t.sequence[t.float32]

    domain = Domain(args.domain, cyclone_config(args.domain))
    dp = DomainParticipant(args.domain)
    xcdr1 = Policy.DataRepresentation(use_cdrv0_representation=True)
    reliable = Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10),
                   Policy.Durability.Volatile, xcdr1)
    sensor = Qos(Policy.Reliability.BestEffort, Policy.History.KeepLast(5), Policy.Durability.Volatile, xcdr1)

    question_w = DataWriter(dp, Topic(dp, "rt/roep/question", String), qos=reliable)
    answer_r = DataReader(dp, Topic(dp, "rt/roep/answer", String), qos=reliable)
    twist_w = DataWriter(dp, Topic(dp, "rt/interop/twist_in", Twist), qos=reliable)
    echo_r = DataReader(dp, Topic(dp, "rt/interop/twist_out", Twist), qos=reliable)
    scan_exact_r = DataReader(dp, Topic(dp, "rt/interop/scan", LaserScan), qos=sensor)
    scan_sim_r = DataReader(dp, Topic(dp, "rt/scan", LaserScan), qos=sensor)

    sent_twist = Twist(linear=Vector3(0.125, -0.0625, 1e-3), angular=Vector3(-0.5, 0.25, 0.75))
    results = {}

    def report(name, ok, detail):
        if name in results:
            return
        results[name] = ok
        print(json.dumps({"check": name, "ok": ok, "detail": detail}), flush=True)

    deadline = time.monotonic() + args.timeout
    asked_at = None
    answer_seen = None
    while time.monotonic() < deadline and len(results) < 4:
        # Publish until matched and answered: DDS discovery takes a moment on each side.
        twist_w.write(sent_twist)
        if asked_at is None and question_w.get_matched_subscriptions() and answer_r.get_matched_publications():
            question_w.write(String(data=args.question))
            asked_at = time.monotonic()
        for s in scan_exact_r.take(N=10):
            expect_ranges = [0.5, 1.25, float("inf"), 7.75]
            ok = (
                s.header.stamp.sec == 12 and s.header.stamp.nanosec == 345_000_000
                and s.header.frame_id == "interop_laser"
                and s.angle_min == t_f32(-1.5) and s.angle_max == t_f32(1.5)
                and s.angle_increment == t_f32(1.0) and s.range_min == t_f32(0.05)
                and s.range_max == t_f32(8.0) and s.ranges == [t_f32(r) for r in expect_ranges]
                and s.intensities == [t_f32(v) for v in [10.0, 20.0, 30.0, 40.0]]
            )
            report("scan_exact", ok, {"ranges": [repr(r) for r in s.ranges], "frame_id": s.header.frame_id,
                                      "stamp": [s.header.stamp.sec, s.header.stamp.nanosec]})
        for s in scan_sim_r.take(N=10):
            ok = (len(s.ranges) == 541 and abs(s.angle_max - s.angle_min - math.radians(270.0)) < 1e-3
                  and s.range_max == t_f32(8.0)
                  and any(s.range_min <= r <= s.range_max for r in s.ranges))
            report("scan_sim", ok, {"beams": len(s.ranges), "angle_min": s.angle_min, "angle_max": s.angle_max,
                                    "stamp": s.header.stamp.sec + 1e-9 * s.header.stamp.nanosec})
        for tw in echo_r.take(N=10):
            report("twist_echo", tw == sent_twist, {"received": [tw.linear.x, tw.linear.y, tw.linear.z,
                                                                 tw.angular.x, tw.angular.y, tw.angular.z]})
        for a in answer_r.take(N=10):
            answer_seen = a.data
            report("answer", a.data == args.expect_answer,
                   {"question": args.question, "answer": a.data, "expected": args.expect_answer,
                    "seconds_after_asking": None if asked_at is None else round(time.monotonic() - asked_at, 3)})
        time.sleep(0.05)

    for name in ["scan_exact", "scan_sim", "twist_echo", "answer"]:
        if name not in results:
            report(name, False, {"error": f"nothing received within {args.timeout} s",
                                 "asked": asked_at is not None, "answer": answer_seen})
    del domain
    return 0 if all(results.values()) else 1


def t_f32(v: float) -> float:
    """The value a float32 field holds for `v`."""
    import struct
    return struct.unpack("<f", struct.pack("<f", v))[0]


if __name__ == "__main__":
    sys.exit(main())
