"""Byte compatibility of acr's ROS 2 wire format, judged by implementations acr did not write.

Reads a JSON request on stdin: {"cases": [{"type": ROS type, "hex": CDR payload}], "types": [...],
"tokens": [...]}. For each case, rosbags decodes acr's bytes, re-encodes them (little and big
endian) and reports the field values; for each type, rosbags' RIHS01 hash; for each token, its
XXH3-128 (Python's xxhash) as rmw_zenoh lays out a GID. Writes the answer as JSON on stdout.
"""

import json
import sys

import numpy as np
import xxhash
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_JAZZY)


def plain(value):
    """A decoded message as JSON: uint8 arrays as hex, other arrays as lists."""
    if hasattr(value, "__dataclass_fields__"):
        return {k: plain(getattr(value, k)) for k in value.__dataclass_fields__ if k != "__msgtype__"}
    if isinstance(value, np.ndarray):
        return value.tobytes().hex() if value.dtype == np.uint8 else [float(v) for v in value]
    if isinstance(value, list):
        return [plain(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value)
    if isinstance(value, (np.integer, int, bool)):
        return int(value)
    return value


def main():
    request = json.load(sys.stdin)
    answer = {"cases": [], "hashes": {}, "gids": {}}
    for case in request["cases"]:
        raw = bytes.fromhex(case["hex"])
        msg = STORE.deserialize_cdr(raw, case["type"])
        answer["cases"].append(
            {
                "type": case["type"],
                "value": plain(msg),
                "reencoded": bytes(STORE.serialize_cdr(msg, case["type"])).hex(),
                "big_endian": bytes(STORE.serialize_cdr(msg, case["type"], little_endian=False)).hex(),
            }
        )
    for typename in request["types"]:
        answer["hashes"][typename] = STORE.hash_rihs01(typename)
    for token in request["tokens"]:
        answer["gids"][token] = xxhash.xxh3_128_intdigest(token.encode()).to_bytes(16, "little").hex()
    json.dump(answer, sys.stdout)


main()
