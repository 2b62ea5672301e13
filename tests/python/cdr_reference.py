"""Independent CDR encoder for the project's messages: rosbags' serializer.

Reads JSON lines {"type": "pkg/msg/Type", "value": {...}} on stdin and prints, for each, one line with
the hex of rosbags' CDR encoding (little endian, with the 4-byte header). Our own `.msg` files are
registered from msgs/msg; our copies of the standard types are registered too, so rosbags refuses
them if they differ from the ROS 2 Jazzy definitions it ships.
"""

import json
import sys
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.base import Nodetype

ROOT = Path(__file__).resolve().parents[2]
NUMPY = {
    'bool': np.bool_, 'byte': np.uint8, 'char': np.uint8, 'int8': np.int8, 'uint8': np.uint8,
    'int16': np.int16, 'uint16': np.uint16, 'int32': np.int32, 'uint32': np.uint32,
    'int64': np.int64, 'uint64': np.uint64, 'float32': np.float32, 'float64': np.float64,
}


def typestore():
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for path in sorted((ROOT / 'msgs' / 'msg').glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'furuta_msgs/msg/{path.stem}'))
    for section in (ROOT / 'msgs' / 'ros2_std' / 'defs.txt').read_text().split('### ')[1:]:
        name, text = section.split('\n', 1)
        types.update(get_types_from_msg(text, name.strip()))
    store.register(types)  # raises TypesysError if a standard copy differs from Jazzy's
    return store


def build(store, typename, value):
    _, fields = store.fielddefs[typename]
    kwargs = {}
    for name, (node, detail) in fields:
        kwargs[name] = convert(store, node, detail, value[name])
    return store.types[typename](**kwargs)


def convert(store, node, detail, value):
    if node == Nodetype.BASE:
        base = detail[0]
        return value if base == 'string' else NUMPY[base](value).item()
    if node == Nodetype.NAME:
        return build(store, detail, value)
    (inner_node, inner_detail), _size = detail
    if inner_node == Nodetype.BASE and inner_detail[0] != 'string':
        return np.array(value, dtype=NUMPY[inner_detail[0]])
    return [convert(store, inner_node, inner_detail, item) for item in value]


def main():
    store = typestore()
    for line in sys.stdin:
        if not line.strip():
            continue
        item = json.loads(line)
        msg = build(store, item['type'], item['value'])
        print(bytes(store.serialize_cdr(msg, item['type'])).hex())


if __name__ == '__main__':
    main()
