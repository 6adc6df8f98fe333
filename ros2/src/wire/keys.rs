//! Every Zenoh key and liveliness token acr uses to speak ROS 2, built here and nowhere else, as
//! rmw_zenoh builds them (its `liveliness_utils.cpp`; docs/ros2.md has worked examples):
//!
//! - data: `<domain>/<topic without its leading '/'>/<DDS type>/<type hash>`, the hash being
//!   `RIHS01_<sha256>` from Jazzy on and the literal `TypeHashNotSupported` on Humble;
//! - node: `@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>`;
//! - endpoint: `@ros2_lv/<domain>/<zid>/<nid>/<eid>/<MP|MS>/<enclave>/<namespace>/<node>/<topic>/
//!   <DDS type>/<type hash>/<qos>`, every name "mangled" (`/` written `%`);
//! - an endpoint's GID: XXH3-128 of its token, low 64 bits first, both little endian.
//!
//! Names are validated once when made ([`TopicName`], [`NodeName`], [`Namespace`]) by the ROS 2
//! rules, so nothing from a flag or a file can add a chunk or a wildcard to a key.

use std::fmt;
use std::str::FromStr;

use thiserror::Error;

use crate::wire::msg::RosMessage;

/// Admin space of rmw_zenoh's graph tokens; `*` and `**` never match it.
pub const ADMIN_SPACE: &str = "@ros2_lv";
/// Humble's type hash chunk: Humble has no type hashes.
pub const HUMBLE_TYPE_HASH: &str = "TypeHashNotSupported";
/// Highest ROS domain id (`ROS_DOMAIN_ID`; 0-101 and 215-232 map to free UDP ports under DDS).
pub const MAX_DOMAIN: u32 = 232;

/// A name that ROS 2 would refuse.
#[derive(Debug, Error, PartialEq, Eq)]
pub enum NameError {
    /// Not a topic name.
    #[error("ROS topic name {name:?}: {why}")]
    Topic {
        /// The name.
        name: String,
        /// The rule it breaks.
        why: &'static str,
    },
    /// Not a node name.
    #[error("ROS node name {name:?} is not [A-Za-z_][A-Za-z0-9_]*")]
    Node {
        /// The name.
        name: String,
    },
    /// Not a namespace.
    #[error("ROS namespace {name:?}: {why}")]
    Namespace {
        /// The name.
        name: String,
        /// The rule it breaks.
        why: &'static str,
    },
    /// A domain id over [`MAX_DOMAIN`].
    #[error("ROS domain {domain} is over {MAX_DOMAIN}")]
    Domain {
        /// The id.
        domain: u32,
    },
    /// A distribution acr does not speak.
    #[error("ROS distribution {name:?} is not one of jazzy (also kilted, lyrical, rolling) or humble")]
    Distro {
        /// The name.
        name: String,
    },
}

/// Which rmw_zenoh dialect to speak. Jazzy, Kilted, Lyrical and Rolling put RIHS01 type hashes
/// into keys and tokens; Humble puts `TypeHashNotSupported`. Everything else is the same.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Distro {
    /// Jazzy, and Kilted, Lyrical, Rolling: type hashes in keys.
    #[default]
    Jazzy,
    /// Humble: no type hashes.
    Humble,
}

impl Distro {
    /// The type hash chunk of `M` in this distribution.
    pub fn type_hash<M: RosMessage>(self) -> &'static str {
        match self {
            Distro::Jazzy => M::TYPE_HASH,
            Distro::Humble => HUMBLE_TYPE_HASH,
        }
    }

    /// `jazzy` or `humble`.
    pub fn as_str(self) -> &'static str {
        match self {
            Distro::Jazzy => "jazzy",
            Distro::Humble => "humble",
        }
    }
}

impl FromStr for Distro {
    type Err = NameError;
    fn from_str(s: &str) -> Result<Self, NameError> {
        match s {
            "jazzy" | "kilted" | "lyrical" | "rolling" => Ok(Distro::Jazzy),
            "humble" => Ok(Distro::Humble),
            _ => Err(NameError::Distro { name: s.to_string() }),
        }
    }
}

impl fmt::Display for Distro {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// `ROS_DOMAIN_ID`: the first chunk of every key; nodes of different domains never meet.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Domain(u32);

impl Domain {
    /// Domain `domain`, at most [`MAX_DOMAIN`].
    pub fn new(domain: u32) -> Result<Self, NameError> {
        if domain > MAX_DOMAIN {
            return Err(NameError::Domain { domain });
        }
        Ok(Domain(domain))
    }

    /// The `ROS_DOMAIN_ID`.
    pub fn id(self) -> u32 {
        self.0
    }
}

impl fmt::Display for Domain {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

/// One token of a name: `[A-Za-z_][A-Za-z0-9_]*`.
fn valid_token(t: &str) -> bool {
    let mut chars = t.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

/// A node's namespace, fully qualified: `/` or `/robot1/arm`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Namespace(String);

impl Namespace {
    /// `/`.
    pub fn root() -> Self {
        Namespace("/".into())
    }

    /// `robot1`, `/robot1` and `/robot1/` all name `/robot1`.
    pub fn new(name: &str) -> Result<Self, NameError> {
        let err = |why| NameError::Namespace { name: name.to_string(), why };
        let inner = name.trim_start_matches('/').trim_end_matches('/');
        if inner.is_empty() {
            return Ok(Self::root());
        }
        if !inner.split('/').all(valid_token) {
            return Err(err("each part must be [A-Za-z_][A-Za-z0-9_]*"));
        }
        Ok(Namespace(format!("/{inner}")))
    }

    /// The name as ROS writes it.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl Default for Namespace {
    fn default() -> Self {
        Self::root()
    }
}

/// A node name: `[A-Za-z_][A-Za-z0-9_]*`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct NodeName(String);

impl NodeName {
    /// A single token, no slashes.
    pub fn new(name: &str) -> Result<Self, NameError> {
        if !valid_token(name) {
            return Err(NameError::Node { name: name.to_string() });
        }
        Ok(NodeName(name.to_string()))
    }

    /// `prefix` and an acr id (`[a-z0-9_-]`), `-` written `_` (ROS names have no dashes).
    pub fn for_agent(prefix: &str, id: &str) -> Result<Self, NameError> {
        Self::new(&format!("{prefix}_{}", id.replace('-', "_")))
    }

    /// The name as ROS writes it.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

/// A fully qualified topic name, `/camera/color/image_raw`: tokens of `[A-Za-z_][A-Za-z0-9_]*`
/// joined by single `/`. A relative name is put under the node's namespace; `~` and
/// substitutions are not supported.
#[derive(Clone, Debug, PartialEq, Eq, Hash)]
pub struct TopicName(String);

impl TopicName {
    /// `name`, fully qualified (in `namespace` when relative).
    pub fn new(name: &str, namespace: &Namespace) -> Result<Self, NameError> {
        let err = |why| NameError::Topic { name: name.to_string(), why };
        if name.is_empty() {
            return Err(err("empty"));
        }
        if name.ends_with('/') {
            return Err(err("ends with '/'"));
        }
        let full = match name.strip_prefix('/') {
            Some(_) => name.to_string(),
            None if namespace.as_str() == "/" => format!("/{name}"),
            None => format!("{}/{name}", namespace.as_str()),
        };
        if !full[1..].split('/').all(valid_token) {
            return Err(err("each part must be [A-Za-z_][A-Za-z0-9_]* (no '//', '~', '{}' or '-')"));
        }
        Ok(TopicName(full))
    }

    /// A fully qualified name written in the code. Panics on an invalid literal: a bug.
    pub fn from_static(name: &'static str) -> Self {
        match Self::new(name, &Namespace::root()) {
            Ok(t) => t,
            Err(e) => panic!("{e}"),
        }
    }

    /// The name as ROS writes it.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for TopicName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// rmw_zenoh's name mangling in tokens: every `/` becomes `%`.
fn mangle(s: &str) -> String {
    s.replace('/', "%")
}

/// The data key of topic `topic` carrying `M`: what publishers put on and subscribers match.
pub fn data_key<M: RosMessage>(domain: Domain, distro: Distro, topic: &TopicName) -> String {
    format!("{domain}/{}/{}/{}", &topic.0[1..], M::DDS_TYPE, distro.type_hash::<M>())
}

/// What a subscriber of `topic` listens on: the data key with any type hash, so that Humble
/// and Jazzy publishers are both heard whatever `--ros-distro` says.
pub fn data_key_any_hash<M: RosMessage>(domain: Domain, topic: &TopicName) -> String {
    format!("{domain}/{}/{}/*", &topic.0[1..], M::DDS_TYPE)
}

/// The quality of service an endpoint announces in its token (`ros2 topic info -v` shows it).
/// Data flow does not depend on it: Zenoh routes by key.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Reliable, or best effort.
    pub reliable: bool,
    /// Transient local (late joiners get the last samples), or volatile.
    pub transient_local: bool,
    /// History depth (keep last).
    pub depth: u32,
}

/// rmw_zenoh's default profile, against which the token's QoS is written: a field is written
/// only where it differs (reliable, volatile, keep last, depth 42, infinite durations).
const DEFAULT_DEPTH: u32 = 42;

impl Qos {
    /// rclcpp's `QoS(depth)`: reliable, volatile.
    pub const fn reliable(depth: u32) -> Self {
        Qos { reliable: true, transient_local: false, depth }
    }

    /// `rclcpp::SensorDataQoS`: best effort, volatile, depth 5.
    pub const SENSOR_DATA: Qos = Qos { reliable: false, transient_local: false, depth: 5 };

    /// `rclcpp::StaticBroadcaster`'s profile for `/tf_static`: reliable, transient local, depth 1.
    pub const TF_STATIC: Qos = Qos { reliable: true, transient_local: true, depth: 1 };

    /// The token chunk: `<rel>:<dur>:<hist>,<depth>:<deadline>:<lifespan>:<liveliness>,<lease>`.
    pub fn to_keyexpr(self) -> String {
        let reliability = if self.reliable { "" } else { "2" };
        let durability = if self.transient_local { "1" } else { "" };
        let depth = if self.depth == DEFAULT_DEPTH { String::new() } else { self.depth.to_string() };
        format!("{reliability}:{durability}:,{depth}:,:,:,,")
    }
}

/// Whether an endpoint publishes or subscribes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EndpointKind {
    /// A publisher (`MP` in tokens).
    Publisher,
    /// A subscription (`MS` in tokens).
    Subscription,
}

impl EndpointKind {
    fn as_str(self) -> &'static str {
        match self {
            EndpointKind::Publisher => "MP",
            EndpointKind::Subscription => "MS",
        }
    }
}

/// Who a node is in the ROS graph: its domain, session, id within the session, namespace, name.
#[derive(Clone, Debug)]
pub struct NodeIdentity {
    /// The ROS domain.
    pub domain: Domain,
    /// The dialect its keys are written in.
    pub distro: Distro,
    /// `session.zid().to_string()`.
    pub zid: String,
    /// The node's number within its session (entities of the session share the count).
    pub node_id: u64,
    /// The node's namespace.
    pub namespace: Namespace,
    /// The node's name.
    pub name: NodeName,
}

impl NodeIdentity {
    /// The node's liveliness token: `ros2 node list` shows the node while it is declared.
    pub fn node_token(&self) -> String {
        let n = &self;
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{}/NN/%/{}/{}",
            n.domain,
            n.zid,
            n.node_id,
            n.node_id,
            mangle(n.namespace.as_str()),
            n.name.as_str()
        )
    }

    /// The liveliness token of endpoint `entity_id` of this node on `topic`, carrying `M`.
    pub fn endpoint_token<M: RosMessage>(
        &self,
        entity_id: u64,
        kind: EndpointKind,
        topic: &TopicName,
        qos: Qos,
    ) -> String {
        let n = &self;
        format!(
            "{ADMIN_SPACE}/{}/{}/{}/{entity_id}/{}/%/{}/{}/{}/{}/{}/{}",
            n.domain,
            n.zid,
            n.node_id,
            kind.as_str(),
            mangle(n.namespace.as_str()),
            n.name.as_str(),
            mangle(topic.as_str()),
            mangle(M::DDS_TYPE),
            mangle(n.distro.type_hash::<M>()),
            qos.to_keyexpr()
        )
    }
}

/// An endpoint's GID as rmw_zenoh derives it from its liveliness token, and sends in every
/// message's attachment.
pub fn gid(token: &str) -> [u8; 16] {
    xxhash_rust::xxh3::xxh3_128(token.as_bytes()).to_le_bytes()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::msg::{Image, StringMsg};

    fn talker(domain: u32, node_id: u64) -> NodeIdentity {
        NodeIdentity {
            domain: Domain::new(domain).unwrap(),
            distro: Distro::Jazzy,
            zid: "8b20917502ee955ac4476e0266340d5c".into(),
            node_id,
            namespace: Namespace::root(),
            name: NodeName::new("talker").unwrap(),
        }
    }

    /// The talker of rmw_zenoh's design.md (domain 0): its token, and the GID of that token
    /// (XXH3-128 computed independently with Python's xxhash: tests/ros2_cdr.rs checks more).
    #[test]
    fn design_doc_talker_token_and_gid() {
        let chatter = TopicName::new("chatter", &Namespace::root()).unwrap();
        let token = talker(0, 0).endpoint_token::<StringMsg>(10, EndpointKind::Publisher, &chatter, Qos::reliable(7));
        assert_eq!(
            token,
            "@ros2_lv/0/8b20917502ee955ac4476e0266340d5c/0/10/MP/%/%/talker/%chatter/std_msgs::msg::dds_::String_/\
             RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18/::,7:,:,:,,"
        );
        let hex: String = gid(&token).iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(hex, "eb85fa883b7846dc448a4501890ad062");
        assert_eq!(talker(2, 0).node_token(), "@ros2_lv/2/8b20917502ee955ac4476e0266340d5c/0/0/NN/%/%/talker");
    }

    #[test]
    fn keys_of_both_distributions() {
        let ns = Namespace::new("robot1").unwrap();
        let topic = TopicName::new("camera/image_raw", &ns).unwrap();
        assert_eq!(topic.as_str(), "/robot1/camera/image_raw");
        let d = Domain::new(0).unwrap();
        assert_eq!(
            data_key::<Image>(d, Distro::Jazzy, &topic),
            "0/robot1/camera/image_raw/sensor_msgs::msg::dds_::Image_/\
             RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47"
        );
        assert_eq!(
            data_key::<Image>(d, Distro::Humble, &topic),
            "0/robot1/camera/image_raw/sensor_msgs::msg::dds_::Image_/TypeHashNotSupported"
        );
        assert_eq!(data_key_any_hash::<Image>(d, &topic), "0/robot1/camera/image_raw/sensor_msgs::msg::dds_::Image_/*");
        let mut node = talker(0, 3);
        node.namespace = ns;
        node.distro = Distro::Humble;
        let token = node.endpoint_token::<Image>(12, EndpointKind::Subscription, &topic, Qos::SENSOR_DATA);
        assert!(
            token.ends_with("/3/12/MS/%/%robot1/talker/%robot1%camera%image_raw/sensor_msgs::msg::dds_::Image_/TypeHashNotSupported/2::,5:,:,:,,"),
            "{token}"
        );
    }

    #[test]
    fn qos_strings_match_rmw_zenoh() {
        assert_eq!(Qos::reliable(10).to_keyexpr(), "::,10:,:,:,,");
        assert_eq!(Qos::SENSOR_DATA.to_keyexpr(), "2::,5:,:,:,,");
        assert_eq!(Qos::TF_STATIC.to_keyexpr(), ":1:,1:,:,:,,");
        assert_eq!(Qos::reliable(42).to_keyexpr(), "::,:,:,:,,");
    }

    #[test]
    fn names_that_ros_refuses_are_refused() {
        let root = Namespace::root();
        for bad in ["", "/", "a//b", "a/", "/1cam", "cam-era", "~/x", "a/{b}", "a*", "a/$x"] {
            assert!(TopicName::new(bad, &root).is_err(), "{bad:?}");
        }
        assert_eq!(TopicName::new("/tf", &Namespace::new("/r1").unwrap()).unwrap().as_str(), "/tf");
        assert!(NodeName::new("acr-camera").is_err());
        assert_eq!(NodeName::for_agent("acr_camera", "rig-1").unwrap().as_str(), "acr_camera_rig_1");
        assert!(Namespace::new("/a/-b").is_err());
        assert!(Domain::new(233).is_err());
        assert_eq!("kilted".parse::<Distro>().unwrap(), Distro::Jazzy);
        assert!("iron".parse::<Distro>().is_err());
    }
}
