"""Write a ROS 2 bag (MCAP storage, as `ros2 bag record -s mcap` does) with rosbags:
    make_bag.py DIR
Three colour images (rgb8, 8x6, each pixel (x, y, frame)), 32FC1 depth in metres 3 ms after each,
a plumb_bob camera_info before them, and a /tf message acr must ignore. Prints the .mcap path.
"""

import sys
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

STORE = get_typestore(Stores.ROS2_JAZZY)
T = STORE.types
W, H = 8, 6
T0 = 1_700_000_000 * 10**9


def header(ns):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9), frame_id="cam")


def main():
    out = Path(sys.argv[1]) / "bag"
    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as bag:
        conn = {
            name: bag.add_connection(topic, msgtype, typestore=STORE)
            for name, topic, msgtype in [
                ("info", "/camera/color/camera_info", "sensor_msgs/msg/CameraInfo"),
                ("color", "/camera/color/image_raw", "sensor_msgs/msg/Image"),
                ("depth", "/camera/aligned_depth_to_color/image_raw", "sensor_msgs/msg/Image"),
                ("tf", "/tf", "tf2_msgs/msg/TFMessage"),
            ]
        }
        roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
        info = T["sensor_msgs/msg/CameraInfo"](
            header=header(T0), height=H, width=W, distortion_model="plumb_bob", d=np.array([0.01, -0.02, 0.0, 0.0, 0.001]),
            k=np.array([6.0, 0, 4.0, 0, 6.5, 3.0, 0, 0, 1.0]), r=np.eye(3).reshape(-1),
            p=np.array([6.0, 0, 4.0, 0, 0, 6.5, 3.0, 0, 0, 0, 1.0, 0]), binning_x=0, binning_y=0, roi=roi,
        )
        bag.write(conn["info"], T0, STORE.serialize_cdr(info, "sensor_msgs/msg/CameraInfo"))
        bag.write(conn["tf"], T0, STORE.serialize_cdr(T["tf2_msgs/msg/TFMessage"](transforms=[]), "tf2_msgs/msg/TFMessage"))
        for i in range(3):
            ns = T0 + (i + 1) * 100_000_000
            rgb = np.array([[[x, y, i] for x in range(W)] for y in range(H)], dtype=np.uint8).reshape(-1)
            img = T["sensor_msgs/msg/Image"](header=header(ns), height=H, width=W, encoding="rgb8", is_bigendian=0, step=3 * W, data=rgb)
            bag.write(conn["color"], ns, STORE.serialize_cdr(img, "sensor_msgs/msg/Image"))
            metres = np.full((H, W), 0.5 + 0.25 * i, dtype="<f4")
            depth = T["sensor_msgs/msg/Image"](
                header=header(ns + 3_000_000), height=H, width=W, encoding="32FC1", is_bigendian=0, step=4 * W,
                data=np.frombuffer(metres.tobytes(), dtype=np.uint8),
            )
            bag.write(conn["depth"], ns + 3_000_000, STORE.serialize_cdr(depth, "sensor_msgs/msg/Image"))
    print(next(out.glob("*.mcap")))


main()
