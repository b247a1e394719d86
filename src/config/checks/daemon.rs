//! `[daemon]`: its timeouts, priority, connection caps, descriptor
//! reserve, host names and listen address.

use crate::config::parse::ConfigError;
use crate::config::rig::RigConfig;

use super::invalid::Check;

pub(super) fn check(c: &RigConfig, ch: &Check) -> Result<(), ConfigError> {
    let bad = |key: &str, message: String| ch.bad(key, message);
    if c.daemon.realtime_priority > 99 {
        return bad(
            "daemon.realtime_priority",
            format!(
                "expected a SCHED_FIFO priority 1 to 99, or 0 for normal scheduling, found {}",
                c.daemon.realtime_priority
            ),
        );
    }
    if !(8..=65_536).contains(&c.daemon.max_connections) {
        return bad(
            "daemon.max_connections",
            format!(
                "expected 8 to 65536 connections, found {}",
                c.daemon.max_connections
            ),
        );
    }
    if !(1..=1024).contains(&c.daemon.authorised_connections) {
        return bad(
            "daemon.authorised_connections",
            format!(
                "expected 1 to 1024 connections, found {}",
                c.daemon.authorised_connections
            ),
        );
    }
    if !(16..=65_536).contains(&c.daemon.fd_reserve) {
        return bad(
            "daemon.fd_reserve",
            format!(
                "expected 16 to 65536 descriptors, found {}",
                c.daemon.fd_reserve
            ),
        );
    }
    if let Some(h) = c.daemon.allowed_hosts.iter().find(|h| !valid_host_name(h)) {
        return bad(
            "daemon.allowed_hosts",
            format!(
                "expected host names without port or scheme (such as rig-pc.lab), found \"{h}\""
            ),
        );
    }
    if c.daemon.listen.parse::<std::net::SocketAddr>().is_err() {
        return bad(
            "daemon.listen",
            format!(
                "expected an address and port such as 127.0.0.1:8080, found \"{}\"",
                c.daemon.listen
            ),
        );
    }
    Ok(())
}

fn valid_host_name(h: &str) -> bool {
    !h.is_empty()
        && h.len() <= 253
        && h.split('.').all(|l| {
            !l.is_empty()
                && l.len() <= 63
                && l.bytes().all(|c| c.is_ascii_alphanumeric() || c == b'-')
        })
}
