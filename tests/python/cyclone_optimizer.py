"""An external optimiser on Cyclone DDS: publishes one Candidate on `/optimizer/candidate` once the
evaluator's reader has matched, waits for its Evaluation on `/evaluator/evaluation` and prints it
as one JSON line (exit 0), or times out (exit 1).

usage: cyclone_optimizer.py DOMAIN TIMEOUT_S CANDIDATE_ID G1 G2 G3 G4"""

import json
import sys
import time

from cyclone_types import Candidate, Evaluation, as_json, check_loopback_only, qos, take_data


def main():
    check_loopback_only()
    domain, timeout, cid = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
    gains = [float(g) for g in sys.argv[4:8]]
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    dp = DomainParticipant(domain)
    evaluations = DataReader(dp, Topic(dp, "rt/evaluator/evaluation", Evaluation), qos=qos(100))
    writer = DataWriter(dp, Topic(dp, "rt/optimizer/candidate", Candidate), qos=qos(100))
    end = time.monotonic() + timeout
    # A volatile sample written before the evaluator matched would be lost to it.
    while not writer.get_matched_subscriptions():
        if time.monotonic() > end:
            print("timeout: no evaluator matched /optimizer/candidate", file=sys.stderr)
            return 1
        time.sleep(0.01)
    time.sleep(0.2)  # the other direction of discovery (its reader learning about this writer)
    writer.write(Candidate(candidate_id=cid, gains=gains, method="cyclone"))
    print("SENT", file=sys.stderr, flush=True)
    while time.monotonic() < end:
        for e in take_data(evaluations, 16):
            if e.candidate_id == cid:
                print(json.dumps(as_json(e)), flush=True)
                return 0
        time.sleep(0.005)
    print("timeout: no evaluation", file=sys.stderr)
    return 1


if __name__ == "__main__":
    sys.exit(main())
