"""A Cyclone DDS subscriber of the distributed graph: prints every `/qube/state` and
`/evaluator/evaluation` sample it receives as JSON lines on stdout ("READY" first, once its
readers exist and the states reader has matched a writer: the plant is started before it), and exits after N evaluations and the states still queued (exit 0) or a timeout (exit 1).

usage: cyclone_subscriber.py DOMAIN N_EVALUATIONS TIMEOUT_S"""

import json
import sys
import time

from cyclone_types import Evaluation, QubeState, as_json, check_loopback_only, qos, take_data


def main():
    check_loopback_only()
    domain, wanted, timeout = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    dp = DomainParticipant(domain)
    states = DataReader(dp, Topic(dp, "rt/qube/state", QubeState), qos=qos())
    evaluations = DataReader(dp, Topic(dp, "rt/evaluator/evaluation", Evaluation), qos=qos(100))
    end = time.monotonic() + timeout
    # The states come from another process: discovery of its writer is separate from the
    # evaluation's, and a state sent before it completes is not delivered (volatile).
    while not states.get_matched_publications():
        if time.monotonic() > end:
            print("timeout: no /qube/state writer matched", file=sys.stderr)
            return 1
        time.sleep(0.01)
    print("READY", flush=True)
    got = 0
    out = sys.stdout
    while time.monotonic() < end:
        busy = False
        for s in take_data(states, 512):
            out.write(json.dumps({"topic": "/qube/state", **as_json(s)}) + "\n")
            busy = True
        for e in take_data(evaluations, 16):
            out.write(json.dumps({"topic": "/evaluator/evaluation", **as_json(e)}) + "\n")
            got += 1
            busy = True
        if got >= wanted and not busy:
            # Drain what is still queued (the states precede the evaluation), then stop.
            quiet_until = time.monotonic() + 0.5
            while time.monotonic() < quiet_until:
                batch = take_data(states, 512)
                for s in batch:
                    out.write(json.dumps({"topic": "/qube/state", **as_json(s)}) + "\n")
                if batch:
                    quiet_until = time.monotonic() + 0.5
                else:
                    time.sleep(0.01)
            out.flush()
            return 0
        if not busy:
            time.sleep(0.002)
    out.flush()
    print(f"timeout: {got} of {wanted} evaluations", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
