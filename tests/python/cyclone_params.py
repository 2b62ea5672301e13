"""A Cyclone DDS client of a node's ROS 2 parameter services, as `ros2 param` on rmw_cyclonedds
calls them: the services' `rq/<node>/<service>Request` and `rr/<node>/<service>Reply` topics with
rcl_interfaces' request and response types, each sample led by rmw_cyclonedds' request header
(`cdds_request_header_t`: the client's 64-bit id and the request's sequence number), which the
server copies into its reply. The types are written here from rcl_interfaces' .msg/.srv files.

Reads JSON calls from argv (one per argument), prints one JSON line per reply, in order:
  {"node": "controller", "call": "list"}                                 (prefixes [], depth 0: every name)
  {"node": "plant", "call": "list", "prefixes": ["model"], "depth": 1}
  {"node": "controller", "call": "get", "names": [...]}
  {"node": "controller", "call": "describe", "names": [...]}
  {"node": "controller", "call": "set", "name": "voltage_limit", "double": 1.0}   (or "integer"/"bool"/"string")

usage: cyclone_params.py DOMAIN TIMEOUT_S CALL..."""

import json
import math
import sys
import time
from dataclasses import dataclass

from cyclonedds.idl import IdlStruct
import cyclonedds.idl.annotations as annotate
import cyclonedds.idl.types as t

from cyclone_types import check_loopback_only, qos, take_data

CLIENT_ID = 0x0123456789ABCDEF


# rcl_interfaces/msg
@dataclass
@annotate.final
@annotate.cdrv0
class ParameterValue(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterValue_"):
    type: t.uint8
    bool_value: bool
    integer_value: t.int64
    double_value: t.float64
    string_value: str
    byte_array_value: t.sequence[t.uint8]
    bool_array_value: t.sequence[bool]
    integer_array_value: t.sequence[t.int64]
    double_array_value: t.sequence[t.float64]
    string_array_value: t.sequence[str]


@dataclass
@annotate.final
@annotate.cdrv0
class Parameter(IdlStruct, typename="rcl_interfaces::msg::dds_::Parameter_"):
    name: str
    value: ParameterValue


@dataclass
@annotate.final
@annotate.cdrv0
class SetParametersResult(IdlStruct, typename="rcl_interfaces::msg::dds_::SetParametersResult_"):
    successful: bool
    reason: str


@dataclass
@annotate.final
@annotate.cdrv0
class FloatingPointRange(IdlStruct, typename="rcl_interfaces::msg::dds_::FloatingPointRange_"):
    from_value: t.float64
    to_value: t.float64
    step: t.float64


@dataclass
@annotate.final
@annotate.cdrv0
class IntegerRange(IdlStruct, typename="rcl_interfaces::msg::dds_::IntegerRange_"):
    from_value: t.int64
    to_value: t.int64
    step: t.uint64


@dataclass
@annotate.final
@annotate.cdrv0
class ParameterDescriptor(IdlStruct, typename="rcl_interfaces::msg::dds_::ParameterDescriptor_"):
    name: str
    type: t.uint8
    description: str
    additional_constraints: str
    read_only: bool
    dynamic_typing: bool
    floating_point_range: t.sequence[FloatingPointRange, 1]
    integer_range: t.sequence[IntegerRange, 1]


@dataclass
@annotate.final
@annotate.cdrv0
class ListParametersResult(IdlStruct, typename="rcl_interfaces::msg::dds_::ListParametersResult_"):
    names: t.sequence[str]
    prefixes: t.sequence[str]


# rcl_interfaces/srv, each with rmw_cyclonedds' header in front.
@dataclass
@annotate.final
@annotate.cdrv0
class ListParametersRequest(IdlStruct, typename="rcl_interfaces::srv::dds_::ListParameters_Request_"):
    client: t.uint64
    seq: t.int64
    prefixes: t.sequence[str]
    depth: t.uint64


@dataclass
@annotate.final
@annotate.cdrv0
class ListParametersResponse(IdlStruct, typename="rcl_interfaces::srv::dds_::ListParameters_Response_"):
    client: t.uint64
    seq: t.int64
    result: ListParametersResult


@dataclass
@annotate.final
@annotate.cdrv0
class GetParametersRequest(IdlStruct, typename="rcl_interfaces::srv::dds_::GetParameters_Request_"):
    client: t.uint64
    seq: t.int64
    names: t.sequence[str]


@dataclass
@annotate.final
@annotate.cdrv0
class GetParametersResponse(IdlStruct, typename="rcl_interfaces::srv::dds_::GetParameters_Response_"):
    client: t.uint64
    seq: t.int64
    values: t.sequence[ParameterValue]


@dataclass
@annotate.final
@annotate.cdrv0
class DescribeParametersRequest(IdlStruct, typename="rcl_interfaces::srv::dds_::DescribeParameters_Request_"):
    client: t.uint64
    seq: t.int64
    names: t.sequence[str]


@dataclass
@annotate.final
@annotate.cdrv0
class DescribeParametersResponse(IdlStruct, typename="rcl_interfaces::srv::dds_::DescribeParameters_Response_"):
    client: t.uint64
    seq: t.int64
    descriptors: t.sequence[ParameterDescriptor]


@dataclass
@annotate.final
@annotate.cdrv0
class SetParametersRequest(IdlStruct, typename="rcl_interfaces::srv::dds_::SetParameters_Request_"):
    client: t.uint64
    seq: t.int64
    parameters: t.sequence[Parameter]


@dataclass
@annotate.final
@annotate.cdrv0
class SetParametersResponse(IdlStruct, typename="rcl_interfaces::srv::dds_::SetParameters_Response_"):
    client: t.uint64
    seq: t.int64
    results: t.sequence[SetParametersResult]


SERVICES = {
    "list": ("list_parameters", ListParametersRequest, ListParametersResponse),
    "get": ("get_parameters", GetParametersRequest, GetParametersResponse),
    "describe": ("describe_parameters", DescribeParametersRequest, DescribeParametersResponse),
    "set": ("set_parameters", SetParametersRequest, SetParametersResponse),
}


def value_json(v):
    kinds = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value", 6: "bool_array_value",
             7: "integer_array_value", 8: "double_array_value", 9: "string_array_value"}
    if v.type not in kinds:
        return {"type": v.type}
    value = getattr(v, kinds[v.type])
    if isinstance(value, float) and not math.isfinite(value):
        value = repr(value)
    return {"type": v.type, "value": list(value) if isinstance(value, (list, tuple)) else value}


def parameter_value(call):
    empty = dict(bool_value=False, integer_value=0, double_value=0.0, string_value="", byte_array_value=[],
                 bool_array_value=[], integer_array_value=[], double_array_value=[], string_array_value=[])
    if "double" in call:
        return ParameterValue(type=3, **{**empty, "double_value": float(call["double"])})
    if "integer" in call:
        return ParameterValue(type=2, **{**empty, "integer_value": int(call["integer"])})
    if "bool" in call:
        return ParameterValue(type=1, **{**empty, "bool_value": bool(call["bool"])})
    return ParameterValue(type=4, **{**empty, "string_value": str(call["string"])})


class Client:
    def __init__(self, dp, node, kind):
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic

        service, self.request_type, response_type = SERVICES[kind]
        self.writer = DataWriter(dp, Topic(dp, f"rq/{node}/{service}Request", self.request_type), qos())
        self.reader = DataReader(dp, Topic(dp, f"rr/{node}/{service}Reply", response_type), qos())
        self.seq = 0

    def call(self, deadline, **fields):
        # As rmw_cyclonedds' service_is_available: both directions matched before the request.
        while not (self.writer.get_matched_subscriptions() and self.reader.get_matched_publications()):
            if time.monotonic() > deadline:
                raise SystemExit("the service was not discovered")
            time.sleep(0.02)
        # Matched on our side does not mean matched on the server's: a reply written before the
        # server's writer has matched our reader is lost (volatile), so a request unanswered for
        # a second is sent again under a new sequence number (every call here is idempotent).
        while time.monotonic() < deadline:
            self.seq += 1
            self.writer.write(self.request_type(client=CLIENT_ID, seq=self.seq, **fields))
            retry_at = time.monotonic() + 1.0
            while time.monotonic() < min(retry_at, deadline):
                for s in take_data(self.reader, 16):
                    if s.client == CLIENT_ID and s.seq == self.seq:
                        return s
                time.sleep(0.005)
            print(f"no reply to request {self.seq} within 1 s: sending it again", file=sys.stderr)
        raise SystemExit(f"no reply to request {self.seq}")


def main():
    check_loopback_only()
    from cyclonedds.domain import DomainParticipant

    domain, timeout = int(sys.argv[1]), float(sys.argv[2])
    calls = [json.loads(a) for a in sys.argv[3:]]
    deadline = time.monotonic() + timeout
    dp = DomainParticipant(domain)
    clients = {}
    for call in calls:
        key = (call["node"], call["call"])
        if key not in clients:
            clients[key] = Client(dp, *key)
        client = clients[key]
        kind = call["call"]
        if kind == "list":
            reply = client.call(deadline, prefixes=call.get("prefixes", []), depth=call.get("depth", 0))
            out = {"names": list(reply.result.names), "prefixes": list(reply.result.prefixes)}
        elif kind == "get":
            reply = client.call(deadline, names=call["names"])
            out = {"values": [value_json(v) for v in reply.values]}
        elif kind == "describe":
            reply = client.call(deadline, names=call["names"])
            out = {"descriptors": [{
                "name": d.name, "type": d.type, "description": d.description,
                "additional_constraints": d.additional_constraints, "read_only": d.read_only,
                "floating_point_range": [[r.from_value, r.to_value] for r in d.floating_point_range],
                "integer_range": [[r.from_value, r.to_value] for r in d.integer_range],
            } for d in reply.descriptors]}
        else:
            reply = client.call(deadline, parameters=[Parameter(name=call["name"], value=parameter_value(call))])
            out = {"results": [{"successful": r.successful, "reason": r.reason} for r in reply.results]}
        print(json.dumps({"call": call, **out}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
