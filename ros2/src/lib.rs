//! ROS 2 over Zenoh without a ROS install, byte for byte as rmw_zenoh speaks it (Jazzy and later,
//! and Humble): key expressions and graph tokens ([`keys`]), CDR ([`cdr`]), the per-sample
//! attachment ([`attachment`]), the messages acr needs ([`msg`]), and a node that publishes and
//! subscribes with them ([`node`]). docs/ros2.md maps ROS 2 onto acr.
//!
//! Pose conventions: ROS TF transforms are `parent_from_child` (a transform from `base_link` to
//! `tool0` maps tool coordinates into the base), the same `b_from_a` reading as acr's poses.

pub mod attachment;
pub mod cdr;
pub mod keys;
pub mod msg;
pub mod node;

pub use keys::{Distro, Domain, Namespace, NodeName, Qos, TopicName};
pub use msg::RosMessage;
pub use node::{Graph, Node, NodeError, Publisher, Received, Subscription};
pub mod agent;
pub mod arm;
pub mod bag;
pub mod camera;
pub mod config;
pub mod image;
pub mod monitor;
pub mod tf;
