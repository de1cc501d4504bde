"""Review (wire contract vs msgs/jsonschema.py, the JSON Schema written into every bag's Schema record):
an array's fixed dimensions and its non-negative lengths are part of the contract (msgs/README.md: pose is
[4], velocity [3], points [N, 3]), but the schema only pins the number of dimensions."""
import base64

import msgpack
import pytest

jsonschema = pytest.importorskip("jsonschema")

import msgs
from msgs import examples
from msgs.jsonschema import json_schema


def _json(o):
    if isinstance(o, dict):
        return {k: _json(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_json(v) for v in o]
    if isinstance(o, bytes):
        return base64.b64encode(o).decode()   # the schema calls bin a string
    return o


def _scan_wire():
    return _json(msgpack.unpackb(msgs.encode(examples.lidar_scan(n_points=2))))


def test_the_schema_takes_a_valid_scan():
    jsonschema.validate(_scan_wire(), json_schema("LidarScan"))


@pytest.mark.parametrize("field,shape", [("pose", [5]), ("velocity", [4]), ("points", [2, 4]), ("points", [-1, 3])])
def test_the_schema_refuses_a_shape_the_spec_and_codec_refuse(field, shape):
    w = _scan_wire()
    w[field]["shape"] = shape
    with pytest.raises(jsonschema.ValidationError):   # accepted: only minItems/maxItems, items integer
        jsonschema.validate(w, json_schema("LidarScan"))
