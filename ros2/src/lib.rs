//! ROS 2 over Zenoh without a ROS install, byte for byte as rmw_zenoh speaks it (Jazzy and later,
//! and Humble), in two halves. docs/ros2.md maps ROS 2 onto acr.
//!
//! [`wire`]: what goes over Zenoh, knowing nothing of acr's agents.
//! - [`wire::keys`]: key expressions, graph tokens, names, QoS and type hashes;
//! - [`wire::cdr`]: the CDR codec (reader and writer of plain little/big-endian CDR);
//! - [`wire::attachment`]: the 33-byte attachment on every sample;
//! - [`wire::msg`]: the ROS 2 messages acr reads and writes, with their type identity;
//! - [`wire::node`]: a ROS 2 node that publishes and subscribes with them.
//!
//! [`drivers`]: acr's agents and tools on top of the wire.
//! - [`drivers::camera`]: an RGB-D camera of a ROS 2 system as acr's camera driver;
//! - [`drivers::arm`]: a ROS 2 arm (TF in, pose goals out) as acr's platform driver;
//! - [`drivers::tf`]: the TF buffer the arm reads the hand pose from;
//! - [`drivers::image`]: ROS images and camera models to acr's and back;
//! - [`drivers::bag`]: ROS 2 MCAP bags as frames;
//! - [`drivers::monitor`]: a running job shown to ROS 2 tools;
//! - [`drivers::config`]: the `[ros2]` rig configuration section and its flags;
//! - [`drivers::agent`]: the camera and platform agents of a ROS 2 rig.
//!
//! Pose conventions: ROS TF transforms are `parent_from_child` (a transform from `base_link` to
//! `tool0` maps tool coordinates into the base), the same `b_from_a` reading as acr's poses.

pub mod drivers;
pub mod wire;

pub use drivers::config::{MonitorArgs, Ros2Config};
pub use wire::keys::{Distro, Domain, Namespace, NodeName, Qos, TopicName};
pub use wire::msg::RosMessage;
pub use wire::node::{Graph, Node, NodeError, Publisher, Received, Subscription};
