#!/usr/bin/env python3
"""Check a training bag's robot model with independent code.

    check_robot.py BAG --lr M --lp M --mr KG --mp KG --jr KGM2 --jp KGM2

BAG is a rosbag2 bag directory, read with rosbags' AnyReader. Checks:

1. /robot_description: exactly one std_msgs/String, a URDF that urdf_parser_py (the ROS URDF
   parser's Python port) parses; links base_link, arm_link, pendulum_link; joint `arm` (continuous,
   base_link -> arm_link, axis z) and joint `pendulum` (continuous, arm_link -> pendulum_link, at
   (Lr, 0, 0), axis x); the arm's cylinder Lr long, the pendulum's Lp long from its pivot upwards;
   the masses and inertias, centres of mass at the rods' middles, as the plant's parameters.
2. /tf: every message holds base_link -> arm_link and arm_link -> pendulum_link stamped as a
   /qube/joint_states message, one-to-one (an episode's last sample and the next one's first share
   a stamp in sim time: the /tf then matches one of them, each used once); each transform equals the forward kinematics computed
   here from the parsed URDF (joint origin xyz/rpy, then the axis rotated by the joint's angle,
   Rodrigues) at that joint state's positions; and the pendulum's tip in base_link is where the
   plant's model puts it: Lr e_r - Lp sin(beta) e_t + Lp cos(beta) e_z above the arm (beta = 0
   upright, alpha about the vertical).

Prints one line per check; exits 1 on the first failure.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from urdf_parser_py.urdf import URDF

TOL = 1e-9


def rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx  # URDF: fixed-axis roll, then pitch, then yaw


def axis_angle(axis, angle: float) -> np.ndarray:
    k = np.asarray(axis, dtype=float)
    k = k / np.linalg.norm(k)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def homogeneous(rot: np.ndarray, trans) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rot
    t[:3, 3] = trans
    return t


def joint_transform(joint, q: float) -> np.ndarray:
    """Parent link -> child link of a revolute/continuous URDF joint at angle q."""
    origin = joint.origin
    xyz = origin.xyz if origin is not None and origin.xyz is not None else [0, 0, 0]
    rpy = origin.rpy if origin is not None and origin.rpy is not None else [0, 0, 0]
    return homogeneous(rpy_matrix(rpy), xyz) @ homogeneous(axis_angle(joint.axis, q), [0, 0, 0])


def quaternion_matrix(q) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    assert abs(x * x + y * y + z * z + w * w - 1) < 1e-12, f"quaternion not unit: {q}"
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def tf_matrix(t) -> np.ndarray:
    tr = t.transform.translation
    return homogeneous(quaternion_matrix(t.transform.rotation), [tr.x, tr.y, tr.z])


def close(a, b, what: str, tol: float = TOL):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or not np.allclose(a, b, atol=tol, rtol=0):
        raise AssertionError(f"{what}: {a.tolist()} != {b.tolist()}")


def check_urdf(robot: URDF, p) -> dict:
    links = {l.name: l for l in robot.links}
    joints = {j.name: j for j in robot.joints}
    assert set(links) == {"base_link", "arm_link", "pendulum_link"}, f"links {sorted(links)}"
    assert set(joints) == {"arm", "pendulum"}, f"joints {sorted(joints)}"
    assert robot.get_root() == "base_link", f"root {robot.get_root()}"
    arm, pend = joints["arm"], joints["pendulum"]
    assert (arm.type, arm.parent, arm.child) == ("continuous", "base_link", "arm_link"), vars(arm)
    assert (pend.type, pend.parent, pend.child) == ("continuous", "arm_link", "pendulum_link"), vars(pend)
    close(arm.axis, [0, 0, 1], "arm axis")
    close(arm.origin.xyz[:2], [0, 0], "arm joint on the base's vertical")
    assert arm.origin.xyz[2] > p.lp, f"the hanging pendulum reaches below the table: axis at {arm.origin.xyz[2]}"
    close(arm.origin.rpy, [0, 0, 0], "arm joint rpy")
    close(pend.axis, [1, 0, 0], "pendulum axis (along the arm)")
    close(pend.origin.xyz, [p.lr, 0, 0], "pendulum pivot at Lr along the arm")
    close(pend.origin.rpy, [0, 0, 0], "pendulum joint rpy")

    # The rods as drawn: the arm's cylinder from the motor axis to the pivot, the pendulum's from
    # its pivot upwards (β = 0 is upright).
    def cylinder(link):
        (v,) = [v for v in link.visuals if type(v.geometry).__name__ == "Cylinder"]
        end = homogeneous(rpy_matrix(v.origin.rpy), v.origin.xyz) @ np.array([0, 0, v.geometry.length / 2, 1])
        start = homogeneous(rpy_matrix(v.origin.rpy), v.origin.xyz) @ np.array([0, 0, -v.geometry.length / 2, 1])
        return v.geometry.length, sorted([start[:3].tolist(), end[:3].tolist()])

    length, ends = cylinder(links["arm_link"])
    close(length, p.lr, "arm cylinder length")
    close(ends, sorted([[0, 0, 0], [p.lr, 0, 0]]), "arm cylinder ends", 1e-12)
    length, ends = cylinder(links["pendulum_link"])
    close(length, p.lp, "pendulum cylinder length")
    close(ends, sorted([[0, 0, 0], [0, 0, p.lp]]), "pendulum cylinder ends", 1e-12)

    for name, mass, com, inertia_across, across in (
        ("arm_link", p.mr, [p.lr / 2, 0, 0], p.jr, ("iyy", "izz")),
        ("pendulum_link", p.mp, [0, 0, p.lp / 2], p.jp, ("ixx", "iyy")),
    ):
        inertial = links[name].inertial
        close(inertial.mass, mass, f"{name} mass")
        close(inertial.origin.xyz, com, f"{name} centre of mass")
        for key in across:
            close(getattr(inertial.inertia, key), inertia_across, f"{name} {key}")
    return joints


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("bag", type=Path)
    for name in ("lr", "lp", "mr", "mp", "jr", "jp"):
        ap.add_argument(f"--{name}", type=float, required=True)
    p = ap.parse_args()

    descriptions, joint_states, tfs = [], {}, []
    with AnyReader([p.bag]) as reader:
        wanted = [c for c in reader.connections if c.topic in ("/robot_description", "/qube/joint_states", "/tf")]
        types = {c.topic: c.msgtype for c in wanted}
        assert types.get("/robot_description") == "std_msgs/msg/String", types
        assert types.get("/tf") == "tf2_msgs/msg/TFMessage", types
        for conn, _t, raw in reader.messages(connections=wanted):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/robot_description":
                descriptions.append(msg.data)
            elif conn.topic == "/qube/joint_states":
                stamp = (msg.header.stamp.sec, msg.header.stamp.nanosec)
                joint_states.setdefault(stamp, []).append(dict(zip(msg.name, msg.position.tolist())))
            else:
                tfs.append(msg)
    assert len(descriptions) == 1, f"{len(descriptions)} /robot_description messages"
    robot = URDF.from_xml_string(descriptions[0])
    joints = check_urdf(robot, p)
    print(f"PASS urdf_parser_py parses /robot_description: {len(robot.links)} links, {len(robot.joints)} joints as the plant's parameters")

    assert tfs, "no /tf"
    states = sum(len(v) for v in joint_states.values())
    assert len(tfs) == states, f"{len(tfs)} /tf messages, {states} joint states"
    worst, tips = 0.0, 0
    for msg in tfs:
        pair = {(t.header.frame_id, t.child_frame_id): t for t in msg.transforms}
        assert set(pair) == {("base_link", "arm_link"), ("arm_link", "pendulum_link")}, sorted(pair)
        stamps = {(t.header.stamp.sec, t.header.stamp.nanosec) for t in msg.transforms}
        assert len(stamps) == 1, stamps
        (stamp,) = stamps
        candidates = joint_states.get(stamp, [])
        assert candidates, f"/tf at {stamp} has no (unused) joint state"
        arm_tf, pend_tf = tf_matrix(pair[("base_link", "arm_link")]), tf_matrix(pair[("arm_link", "pendulum_link")])

        def distance(q):
            fk = (joint_transform(joints["arm"], q["arm"]), joint_transform(joints["pendulum"], q["pendulum"]))
            return max(float(np.abs(arm_tf - fk[0]).max()), float(np.abs(pend_tf - fk[1]).max()))

        q = candidates.pop(min(range(len(candidates)), key=lambda i: distance(candidates[i])))
        arm_fk = joint_transform(joints["arm"], q["arm"])
        pend_fk = joint_transform(joints["pendulum"], q["pendulum"])
        close(arm_tf, arm_fk, f"base_link->arm_link at {stamp} (alpha {q['arm']})")
        close(pend_tf, pend_fk, f"arm_link->pendulum_link at {stamp} (beta {q['pendulum']})")
        worst = max(worst, float(np.abs(arm_tf - arm_fk).max()), float(np.abs(pend_tf - pend_fk).max()))
        # The tip in base_link against the model's own kinematics.
        tip = (arm_tf @ pend_tf @ np.array([0, 0, p.lp, 1]))[:3]
        a, b = q["arm"], q["pendulum"]
        er, et = np.array([math.cos(a), math.sin(a), 0]), np.array([-math.sin(a), math.cos(a), 0])
        model_tip = p.lr * er - p.lp * math.sin(b) * et + np.array([0, 0, p.lp * math.cos(b) + joints["arm"].origin.xyz[2]])
        close(tip, model_tip, f"pendulum tip at {stamp}")
        tips += 1
    print(f"PASS rosbags: {len(tfs)} /tf messages equal the URDF's forward kinematics at their joint states (max |diff| {worst:.1e}), {tips} tips where the model puts them")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except AssertionError as exc:
        print(f"FAIL {exc}")
        sys.exit(1)
