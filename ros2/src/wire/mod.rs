//! The wire: everything that goes over Zenoh as rmw_zenoh puts it there, key expressions and
//! graph tokens ([`keys`]), CDR ([`cdr`]), the per-sample attachment ([`attachment`]), the
//! messages acr needs ([`msg`]), and a node that publishes and subscribes with them ([`node`]).
//! Nothing here knows acr's agents: it depends on zenoh and the codec only, and the drivers
//! build on it.

pub mod attachment;
pub mod cdr;
pub mod keys;
pub mod msg;
pub mod node;
