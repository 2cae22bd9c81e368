//! Where wildcard binds cannot be rewritten (outside Linux), a restricted network is refused
//! rather than silently opened to every interface.

use std::net::Ipv4Addr;

use crate::error::Ros2Error;
use crate::topics::NetworkConfig;

/// `None` (every interface) is the only choice this platform can keep.
pub fn bind_address(net: &NetworkConfig) -> Result<Option<Ipv4Addr>, Ros2Error> {
    if net.interfaces.is_empty() {
        Ok(None)
    } else {
        Err(Ros2Error::Config("binding DDS to one interface is only implemented on Linux; pass --all-interfaces".into()))
    }
}

/// Runs `build` unchanged.
pub fn with_bound_sockets<T>(_address: Option<Ipv4Addr>, _domain_id: u16, build: impl FnOnce() -> T) -> T {
    build()
}
