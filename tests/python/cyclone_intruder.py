"""A Cyclone DDS participant without security keys on a graph's domain: for SECONDS, and for at
least 200 commands however slow the machine, it lists the publications it discovers and publishes a
command (6 V) on `/qube/command` every 10 ms, then prints
one JSON line: the participants it saw, the topics of the publications it discovered (its own left
out), whether any subscription matched its command writer, and how many commands it wrote.

usage: cyclone_intruder.py DOMAIN SECONDS"""

import json
import sys
import time

from cyclone_types import QubeCommand, Time, check_loopback_only, qos


def main():
    check_loopback_only()
    domain, seconds = int(sys.argv[1]), float(sys.argv[2])
    from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsParticipant, BuiltinTopicDcpsPublication
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic

    dp = DomainParticipant(domain)
    own = str(dp.guid)
    participants = BuiltinDataReader(dp, BuiltinTopicDcpsParticipant)
    publications = BuiltinDataReader(dp, BuiltinTopicDcpsPublication)
    writer = DataWriter(dp, Topic(dp, "rt/qube/command", QubeCommand), qos=qos(100))
    seen_participants, topics, matched, sent = set(), set(), False, 0
    end = time.monotonic() + seconds
    while time.monotonic() < end or sent < 200:
        writer.write(QubeCommand(stamp=Time(sec=0, nanosec=0), episode_id=0, step=sent, voltage=6.0))
        sent += 1
        for p in participants.take(N=64):
            if str(p.key) != own:
                seen_participants.add(str(p.key))
        for p in publications.take(N=256):
            if str(p.participant_key) != own:
                topics.add(p.topic_name)
        matched = matched or bool(writer.get_matched_subscriptions())
        time.sleep(0.01)
    print(json.dumps({"participants": len(seen_participants), "topics": sorted(topics), "matched": matched, "sent": sent}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
