//! DDS sockets bound to the interface the network config allows, not to the wildcard address.
//!
//! RustDDS binds every listener and its sender to `0.0.0.0`, whatever `with_only_networks` says:
//! that option only chooses the locators it announces and the interfaces it joins multicast
//! groups on. A peer that knows the machine's LAN address could still reach a "loopback-only"
//! node by unicast (a Cyclone DDS participant read `/roep/ground_truth` and engaged the e-stop
//! that way). RustDDS creates all of a participant's sockets inside
//! `DomainParticipantBuilder::build`, which returns only once its event loop is up, so while
//! [`with_bound_sockets`] runs a build, this module's `bind` (which the executable's own calls
//! resolve to instead of libc's) rewrites IPv4 wildcard binds of UDP sockets: the RTPS
//! well-known multicast ports (7400 + 250 * domain, +1 for user traffic) are bound to the
//! multicast group itself, which receives only group traffic on the interfaces that joined it;
//! every other port to the allowed interface's address. Outside a build every bind passes
//! through unchanged.

use std::net::Ipv4Addr;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Mutex;

use crate::error::Ros2Error;
use crate::topics::NetworkConfig;

/// The group RTPS discovery and user traffic use (RTPS 2.5, 9.6.1.4.1).
const RTPS_MULTICAST_GROUP: Ipv4Addr = Ipv4Addr::new(239, 255, 0, 1);

/// One participant build at a time: the rewrite is process-wide while it is on.
static BUILDS: Mutex<()> = Mutex::new(());
static ACTIVE: AtomicBool = AtomicBool::new(false);
/// The allowed address, in network byte order as `sockaddr_in` holds it.
static ADDRESS: AtomicU32 = AtomicU32::new(0);
/// The domain's two multicast ports, packed `discovery << 16 | user`.
static MULTICAST_PORTS: AtomicU32 = AtomicU32::new(0);

/// Where a participant's wildcard binds go, from the network config: `None` when it may use
/// every interface.
pub fn bind_address(net: &NetworkConfig) -> Result<Option<Ipv4Addr>, Ros2Error> {
    match net.interfaces.as_slice() {
        [] => Ok(None),
        [std::net::IpAddr::V4(a)] => Ok(Some(*a)),
        [std::net::IpAddr::V6(a)] => {
            Err(Ros2Error::Config(format!("interface {a}: DDS here speaks IPv4 only; give an IPv4 address of this machine")))
        }
        many => Err(Ros2Error::Config(format!(
            "interfaces {many:?}: DDS can be restricted to one interface address (--interface IP) or use every interface (--all-interfaces)"
        ))),
    }
}

/// Runs `build` (a DDS participant's construction) with its wildcard UDP binds rewritten to
/// `address` (see the module comment); `None` runs it unchanged.
pub fn with_bound_sockets<T>(address: Option<Ipv4Addr>, domain_id: u16, build: impl FnOnce() -> T) -> T {
    let Some(address) = address else { return build() };
    let _one = BUILDS.lock().unwrap_or_else(|p| p.into_inner());
    // Taking the function's address keeps this object file, and so the interposing `bind`, in
    // every executable that builds a participant.
    std::hint::black_box(bind as unsafe extern "C" fn(_, _, _) -> _);
    let discovery = 7400 + 250 * u32::from(domain_id);
    ADDRESS.store(u32::from(address).to_be(), Ordering::SeqCst);
    MULTICAST_PORTS.store(discovery << 16 | (discovery + 1), Ordering::SeqCst);
    ACTIVE.store(true, Ordering::SeqCst);
    struct Off;
    impl Drop for Off {
        fn drop(&mut self) {
            ACTIVE.store(false, Ordering::SeqCst);
        }
    }
    let _off = Off;
    build()
}

/// Whether `fd` is a datagram socket.
fn is_udp(fd: libc::c_int) -> bool {
    let mut ty: libc::c_int = 0;
    let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
    // SAFETY: `ty` and `len` are valid for writes of the sizes given.
    let r = unsafe { libc::getsockopt(fd, libc::SOL_SOCKET, libc::SO_TYPE, (&mut ty as *mut libc::c_int).cast(), &mut len) };
    r == 0 && ty == libc::SOCK_DGRAM
}

/// The address a wildcard bind on `port` (host order) is moved to.
fn rewritten(port: u16) -> u32 {
    let ports = MULTICAST_PORTS.load(Ordering::SeqCst);
    if u32::from(port) == ports >> 16 || u32::from(port) == ports & 0xffff {
        u32::from(RTPS_MULTICAST_GROUP).to_be()
    } else {
        ADDRESS.load(Ordering::SeqCst)
    }
}

/// `bind(2)`, interposed for the executable's own callers (libc's is a shared-library symbol,
/// so a definition in the executable takes precedence). It calls the system call directly.
///
/// # Safety
/// The contract of `bind(2)`: `addr` points to `len` readable bytes.
#[no_mangle]
pub unsafe extern "C" fn bind(fd: libc::c_int, addr: *const libc::sockaddr, len: libc::socklen_t) -> libc::c_int {
    let mut moved: libc::sockaddr_in;
    let mut target = addr;
    // SAFETY: the caller passes `len` readable bytes at `addr`; the family is read only when
    // they hold a whole sockaddr_in.
    if ACTIVE.load(Ordering::SeqCst) && !addr.is_null() && len as usize >= std::mem::size_of::<libc::sockaddr_in>() {
        let sin = unsafe { std::ptr::read_unaligned(addr.cast::<libc::sockaddr_in>()) };
        if i32::from(sin.sin_family) == libc::AF_INET && sin.sin_addr.s_addr == libc::INADDR_ANY && is_udp(fd) {
            moved = sin;
            moved.sin_addr.s_addr = rewritten(u16::from_be(sin.sin_port));
            target = (&moved as *const libc::sockaddr_in).cast();
        }
    }
    // SAFETY: as for bind(2); `target` is the caller's address or our copy of it.
    unsafe { libc::syscall(libc::SYS_bind, fd, target, len) as libc::c_int }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::{IpAddr, UdpSocket};

    #[test]
    fn one_ipv4_interface_is_the_bind_address() {
        let mut net = NetworkConfig::default();
        assert_eq!(bind_address(&net).unwrap(), Some(Ipv4Addr::LOCALHOST));
        net.interfaces.clear();
        assert_eq!(bind_address(&net).unwrap(), None);
        net.interfaces = vec![IpAddr::V4(Ipv4Addr::LOCALHOST), IpAddr::V4(Ipv4Addr::new(10, 0, 0, 2))];
        assert!(bind_address(&net).unwrap_err().to_string().contains("--all-interfaces"));
        net.interfaces = vec!["::1".parse().unwrap()];
        assert!(bind_address(&net).unwrap_err().to_string().contains("IPv4"));
    }

    #[test]
    fn wildcard_udp_binds_move_only_while_a_build_runs() {
        let inside = with_bound_sockets(Some(Ipv4Addr::LOCALHOST), 0, || {
            let s = UdpSocket::bind("0.0.0.0:0").unwrap();
            let tcp = std::net::TcpListener::bind("0.0.0.0:0").unwrap();
            (s.local_addr().unwrap(), tcp.local_addr().unwrap())
        });
        assert_eq!(inside.0.ip(), IpAddr::V4(Ipv4Addr::LOCALHOST), "UDP moved to the interface");
        assert!(inside.1.ip().is_unspecified(), "TCP is not DDS: left alone");
        let outside = UdpSocket::bind("0.0.0.0:0").unwrap();
        assert!(outside.local_addr().unwrap().ip().is_unspecified());
    }
}
