#!/usr/bin/env python3
"""An acr platform driver for a platform with an HTTP interface (GET /translate, /rotate,
/gohome, answering 200 once the motion has settled), run by acr as
    acr platform --rig r1 --driver exec -- python3 ops/drivers/http_platform.py http://HOST:PORT
It reads one JSON request per line on stdin and answers one JSON line on stdout (docs/drivers.md).
"""
import json
import math
import sys
import urllib.error
import urllib.parse
import urllib.request

BASE = sys.argv[1].rstrip("/")
TIMEOUT_S = 60  # the slowest motion; acr's own --exec-timeout-s should be longer


def get(path, **params):
    url = f"{BASE}{path}?{urllib.parse.urlencode(params)}"
    with urllib.request.urlopen(url, timeout=TIMEOUT_S) as reply:
        reply.read()  # urlopen raises on anything but 2xx


def answer(**fields):
    print(json.dumps(fields), flush=True)


for line in sys.stdin:
    request = json.loads(line)
    if request["op"] in ("state", "home"):
        if request["op"] == "home":
            get("/gohome")
        answer(ok=True)
        continue
    # A move: translate (metres -> mm) in the hand frame, then rotate (rotation vector, radians ->
    # degrees) about the hand's origin: acr's before_from_after, T(t) * R.
    x, y, z = (1000 * v for v in request["translation"])
    rx, ry, rz = (math.degrees(v) for v in request["rotation"])
    sent = False
    try:
        get("/translate", x=x, y=y, z=z)
        sent = True
        get("/rotate", rx=rx, ry=ry, rz=rz)
        answer(id=request["id"], ok=True)
    except urllib.error.URLError as e:  # only a refused first connection surely moved nothing
        moved = sent or not isinstance(e.reason, ConnectionRefusedError)
        answer(id=request["id"], ok=False, moved=moved, error=str(e))
    # Anything else (a timeout) ends this process: acr then reports the outcome as unknown.
