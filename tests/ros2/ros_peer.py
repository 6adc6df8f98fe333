"""A ROS 2 node as rmw_zenoh would be, written without acr: keys, CDR (rosbags), attachments
and GIDs built here from the rmw_zenoh rules, over the eclipse-zenoh binding.

    ros_peer.py camera PORT SECONDS   publish a known colour, depth and camera_info at 20 Hz
    ros_peer.py arm PORT SECONDS      publish TF base_link -> tool0 at 50 Hz; take PoseStamped
                                      goals on /acr/hand_goal, check them, jump there; print one
                                      JSON line per new goal
    ros_peer.py watch PORT SECONDS    subscribe to acr's /acr/demo/{reference,frame,estimate,status};
                                      print what arrived once a status says the job ended

Domain 0, Jazzy type hashes. Exits after SECONDS.
"""

import json
import struct
import sys
import threading
import time

import numpy as np
import xxhash
import zenoh
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
W, H = 8, 6


def dds(ros_type):
    pkg, _, name = ros_type.split("/")
    return f"{pkg}::msg::dds_::{name}_"


def key(topic, ros_type):
    return f"0/{topic.strip('/')}/{dds(ros_type)}/{STORE.hash_rihs01(ros_type)}"


class Publisher:
    """A publisher with its graph token, GID and rmw_zenoh attachment."""

    def __init__(self, session, zid, eid, topic, ros_type):
        self.ros_type = ros_type
        self.token_key = (
            f"@ros2_lv/0/{zid}/0/{eid}/MP/%/%/ros_peer/{topic.replace('/', '%')}/{dds(ros_type)}/"
            f"{STORE.hash_rihs01(ros_type)}/::,10:,:,:,,"
        )
        self.token = session.liveliness().declare_token(self.token_key)
        self.gid = xxhash.xxh3_128_intdigest(self.token_key.encode()).to_bytes(16, "little")
        self.pub = session.declare_publisher(key(topic, ros_type))
        self.seq = 0

    def put(self, msg):
        self.seq += 1
        attachment = struct.pack("<qq", self.seq, time.time_ns()) + bytes([16]) + self.gid
        self.pub.put(bytes(STORE.serialize_cdr(msg, self.ros_type)), attachment=attachment)


def header(ns, frame):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)


def camera(session, zid, seconds):
    color = Publisher(session, zid, 1, "/camera/color/image_raw", "sensor_msgs/msg/Image")
    depth = Publisher(session, zid, 2, "/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image")
    info = Publisher(session, zid, 3, "/camera/color/camera_info", "sensor_msgs/msg/CameraInfo")
    # bgr8 with a padded row (step 26 > 8 * 3): acr must reorder to RGB and drop the padding.
    bgr = np.zeros((H, 26), dtype=np.uint8)
    for y in range(H):
        for x in range(W):
            bgr[y, 3 * x : 3 * x + 3] = [x, y, 100]  # b, g, r
    mm = np.array([[1000 + 10 * x + y for x in range(W)] for y in range(H)], dtype="<u2")
    end = time.time() + seconds
    while time.time() < end:
        ns = time.time_ns()
        Img = T["sensor_msgs/msg/Image"]
        color.put(Img(header=header(ns, "cam"), height=H, width=W, encoding="bgr8", is_bigendian=0, step=26, data=bgr.reshape(-1)))
        depth.put(Img(header=header(ns + 2_000_000, "cam"), height=H, width=W, encoding="16UC1", is_bigendian=0, step=2 * W, data=np.frombuffer(mm.tobytes(), dtype=np.uint8)))
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        info.put(
            T["sensor_msgs/msg/CameraInfo"](
                header=header(ns, "cam"), height=H, width=W, distortion_model="rational_polynomial",
                d=np.array([0.1, -0.2, 0.001, 0.002, 0.01, 0.3, 0.02, 0.003]),
                k=np.array([5.5, 0, 3.5, 0, 5.25, 2.5, 0, 0, 1.0]), r=np.eye(3).reshape(-1),
                p=np.array([5.5, 0, 3.5, 0, 0, 5.25, 2.5, 0, 0, 0, 1.0, 0]), binning_x=0, binning_y=0, roi=roi,
            )
        )
        time.sleep(0.05)


def arm(session, zid, seconds):
    tf = Publisher(session, zid, 1, "/tf", "tf2_msgs/msg/TFMessage")
    pose = {"t": [0.0, 0.0, 0.0], "q": [0.0, 0.0, 0.0, 1.0]}
    seen = {}
    lock = threading.Lock()
    goal_type = "geometry_msgs/msg/PoseStamped"

    def on_goal(sample):
        raw = sample.payload.to_bytes()
        att = sample.attachment.to_bytes() if sample.attachment is not None else b""
        msg = STORE.deserialize_cdr(raw, goal_type)
        p, o = msg.pose.position, msg.pose.orientation
        goal = ([p.x, p.y, p.z], [o.x, o.y, o.z, o.w])
        with lock:
            new = seen.get("goal") != goal
            seen["goal"] = goal
            pose["t"], pose["q"] = goal
        if not new:
            return
        # The publisher's GID must be the XXH3-128 of a goal publisher token in the graph.
        tokens = [str(r.ok.key_expr) for r in session.liveliness().get("@ros2_lv/0/**", timeout=5.0) if r.ok]
        goal_tokens = [t for t in tokens if "/MP/" in t and "%acr%hand_goal/" + dds(goal_type) + "/" in t]
        gids = {xxhash.xxh3_128_intdigest(t.encode()).to_bytes(16, "little") for t in goal_tokens}
        nodes = [t.split("/")[-1] for t in tokens if "/NN/" in t]
        seq, stamp = struct.unpack("<qq", att[:16]) if len(att) == 33 else (None, None)
        print(
            json.dumps(
                {
                    "attachment_len": len(att),
                    "seq": seq,
                    "stamp_age_s": (time.time_ns() - stamp) / 1e9 if stamp else None,
                    "gid_in_graph": len(att) == 33 and att[16] == 16 and att[17:] in gids,
                    "frame_id": msg.header.frame_id,
                    "position": goal[0],
                    "nodes": nodes,
                    "payload_reencodes": bytes(STORE.serialize_cdr(msg, goal_type)) == raw,
                }
            ),
            flush=True,
        )

    sub = session.declare_subscriber(key("/acr/hand_goal", goal_type), on_goal)
    end = time.time() + seconds
    while time.time() < end:
        with lock:
            t, q = pose["t"], pose["q"]
        V, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        ts = T["geometry_msgs/msg/TransformStamped"](
            header=header(time.time_ns(), "base_link"), child_frame_id="tool0",
            transform=T["geometry_msgs/msg/Transform"](translation=V(x=t[0], y=t[1], z=t[2]), rotation=Q(x=q[0], y=q[1], z=q[2], w=q[3])),
        )
        tf.put(T["tf2_msgs/msg/TFMessage"](transforms=[ts]))
        time.sleep(0.02)
    del sub


def watch(session, zid, seconds):
    topics = {
        "reference": "sensor_msgs/msg/Image",
        "frame": "sensor_msgs/msg/Image",
        "estimate": "geometry_msgs/msg/PoseStamped",
        "status": "diagnostic_msgs/msg/DiagnosticArray",
    }
    seen = {name: [] for name in topics}
    done = threading.Event()

    def on(name, ros_type):
        def cb(sample):
            att = sample.attachment.to_bytes() if sample.attachment is not None else b""
            msg = STORE.deserialize_cdr(sample.payload.to_bytes(), ros_type)
            if name in ("reference", "frame"):
                item = {"encoding": msg.encoding, "width": msg.width, "height": msg.height, "bytes": len(msg.data)}
            elif name == "estimate":
                item = {"frame_id": msg.header.frame_id, "z": msg.pose.position.z}
            else:
                st = msg.status[0]
                item = {"name": st.name, "level": int(st.level), "values": {kv.key: kv.value for kv in st.values}}
                if item["values"].get("state") in ("converged", "failed"):
                    done.set()
            item["attachment_len"] = len(att)
            seen[name].append(item)

        return cb

    subs = [session.declare_subscriber(key(f"/acr/demo/{n}", t), on(n, t)) for n, t in topics.items()]
    done.wait(seconds)
    time.sleep(0.5)
    print(json.dumps({name: items[-3:] + [{"count": len(items)}] for name, items in seen.items()}), flush=True)
    del subs


def main():
    mode, port, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(conf) as session:
        zid = str(session.zid())
        node = session.liveliness().declare_token(f"@ros2_lv/0/{zid}/0/0/NN/%/%/ros_peer")
        print(json.dumps({"ready": True}), flush=True)
        {"camera": camera, "arm": arm, "watch": watch}[mode](session, zid, seconds)
        del node


main()
