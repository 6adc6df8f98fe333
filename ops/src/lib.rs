//! Deployment: rig configuration files ([`rig_config`], what a rig's agents must know about its
//! hardware) and secure deployments ([`secure`], `acr ops secure`: a CA, an identity per agent and
//! default-deny access control for `zenohd`).

pub mod rig_config;
pub mod secure;
