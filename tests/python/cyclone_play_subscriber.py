"""A Cyclone DDS subscriber for `furuta bag play`: reads `/qube/state`, `/qube/command` (or their
remapped names) and `/clock`, and prints one JSON line per sample with its arrival time
(time.monotonic(), seconds): "READY <time.monotonic()>" first, once its readers exist. Exits after QUIET_S seconds
without a sample once at least one arrived (exit 0), or after TIMEOUT_S (exit 1).

usage: cyclone_play_subscriber.py DOMAIN STATE_TOPIC COMMAND_TOPIC QUIET_S TIMEOUT_S"""

import json
import sys
import time

from cyclonedds.core import Policy, Qos

from cyclone_types import Clock, QubeCommand, QubeState, as_json, check_loopback_only, qos, take_data


def main():
    check_loopback_only()
    domain, state_topic, command_topic = int(sys.argv[1]), sys.argv[2], sys.argv[3]
    quiet, timeout = float(sys.argv[4]), float(sys.argv[5])
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    dp = DomainParticipant(domain)
    # /clock is best effort (as ROS 2 publishes it); a reliable reader would not match it.
    clock_qos = Qos(Policy.Reliability.BestEffort, Policy.DataRepresentation(use_cdrv0_representation=True))
    readers = [
        ("state", DataReader(dp, Topic(dp, "rt" + state_topic, QubeState), qos())),
        ("command", DataReader(dp, Topic(dp, "rt" + command_topic, QubeCommand), qos())),
        ("clock", DataReader(dp, Topic(dp, "rt/clock", Clock), clock_qos)),
    ]
    print(f"READY {time.monotonic()}", flush=True)
    out = sys.stdout
    start = time.monotonic()
    last = None
    while True:
        busy = False
        for name, reader in readers:
            for s in take_data(reader, 256):
                arrived = time.monotonic()
                out.write(json.dumps({"kind": name, "t": arrived, **as_json(s)}) + "\n")
                last = arrived
                busy = True
        if busy:
            continue
        # Quiet only when a take found nothing: a starved script still takes what is queued.
        now = time.monotonic()
        if last is not None and now - last > quiet:
            out.flush()
            return 0
        if now - start > timeout:
            out.flush()
            print("timeout", file=sys.stderr)
            return 1
        time.sleep(0.001)


if __name__ == "__main__":
    sys.exit(main())
