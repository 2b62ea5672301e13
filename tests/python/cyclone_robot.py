"""A Cyclone DDS reader of `/robot_description` as RViz's RobotModel display asks for it (reliable,
transient local, depth 1): prints "READY" once its reader exists, then the URDF as one JSON line
{"data": ...} and exits 0 once it has one, or exits 1 after TIMEOUT_S.

usage: cyclone_robot.py DOMAIN TIMEOUT_S"""

import json
import sys
import time
from dataclasses import dataclass

import cyclonedds.idl.annotations as annotate
from cyclonedds.core import Policy, Qos
from cyclonedds.idl import IdlStruct
from cyclonedds.util import duration

from cyclone_types import check_loopback_only, take_data


@dataclass
@annotate.final
@annotate.cdrv0
class String(IdlStruct, typename="std_msgs::msg::dds_::String_"):
    data: str


def main():
    check_loopback_only()
    domain, timeout = int(sys.argv[1]), float(sys.argv[2])
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    dp = DomainParticipant(domain)
    latched = Qos(
        Policy.Reliability.Reliable(duration(seconds=2)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )
    reader = DataReader(dp, Topic(dp, "rt/robot_description", String), latched)
    print("READY", flush=True)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for s in take_data(reader, 4):
            print(json.dumps({"data": s.data}), flush=True)
            return 0
        time.sleep(0.01)
    print("timeout: no /robot_description", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
