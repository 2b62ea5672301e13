"""A Cyclone DDS reader of `/rosout` (`rcl_interfaces/msg/Log`, as rqt_console and
`ros2 topic echo /rosout` read it): prints "READY" once its reader exists, then one JSON line per
log record, and exits once it has seen every NEEDLE in some record's msg (exit 0) or after
TIMEOUT_S (exit 1).

usage: cyclone_rosout.py DOMAIN TIMEOUT_S NEEDLE..."""

import json
import sys
import time

from cyclonedds.core import Policy, Qos
from cyclonedds.util import duration

from cyclone_types import Log, check_loopback_only, take_data


def main():
    check_loopback_only()
    domain, timeout, needles = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3:]
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    dp = DomainParticipant(domain)
    # As rqt_console: reliable and transient local, so the record last sent before discovery
    # completed (rosout keeps one) arrives too.
    rosout_qos = Qos(
        Policy.Reliability.Reliable(duration(seconds=2)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepAll,
        Policy.DataRepresentation(use_cdrv0_representation=True),
    )
    reader = DataReader(dp, Topic(dp, "rt/rosout", Log), rosout_qos)
    print("READY", flush=True)
    missing = set(needles)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        for s in take_data(reader, 64):
            print(json.dumps({"name": s.name, "level": s.level, "msg": s.msg, "function": s.function}), flush=True)
            missing = {n for n in missing if n not in s.msg}
        if not missing:
            return 0
        time.sleep(0.005)
    print(f"timeout; not seen: {sorted(missing)}", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
