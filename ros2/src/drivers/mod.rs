//! The drivers: acr's agents and tools on top of the [`wire`](crate::wire). A ROS 2 RGB-D camera
//! ([`camera`]) and arm ([`arm`], reading the hand from a TF buffer, [`tf`]) as acr's camera and
//! platform drivers, served as agents ([`agent`]) with the settings of [`config`]; ROS images and
//! camera models converted to acr's ([`image`]); ROS 2 bags as frames ([`bag`]); and a running
//! job published for ROS 2 tools ([`monitor`]).

pub mod agent;
pub mod arm;
pub mod bag;
pub mod camera;
pub mod config;
pub mod image;
pub mod monitor;
pub mod tf;
