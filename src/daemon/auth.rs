//! Who may talk to the daemon, the same for every door: the bearer token
//! (an `Authorization: Bearer` header, or a `token` query parameter where
//! a browser cannot set headers: `EventSource`, a WebSocket URL), and the
//! Host and Origin a request names, which must be this daemon (against DNS
//! rebinding and against any web page the operator happens to open).

use std::net::IpAddr;

/// Compares without an early exit, so response time does not leak the token.
pub fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

/// The credential of an `Authorization` header value, if its scheme is
/// Bearer (RFC 7235: the scheme is case-insensitive).
pub fn bearer(value: &str) -> Option<&str> {
    value
        .trim_start()
        .split_once(' ')
        .and_then(|(scheme, cred)| scheme.eq_ignore_ascii_case("bearer").then_some(cred.trim()))
}

/// The `token` parameter of a URI's query, percent-decoded.
pub fn query_token(query: Option<&str>) -> Option<String> {
    query?.split('&').find_map(|kv| {
        let (k, v) = kv.split_once('=')?;
        (k == "token").then(|| percent_decode(v))
    })
}

fn percent_decode(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        let hex = |c: u8| (c as char).to_digit(16);
        match b[i] {
            b'%' if i + 2 < b.len() => match (hex(b[i + 1]), hex(b[i + 2])) {
                (Some(h), Some(l)) => {
                    out.push((h * 16 + l) as u8);
                    i += 3;
                    continue;
                }
                _ => out.push(b'%'),
            },
            b'+' => out.push(b' '),
            c => out.push(c),
        }
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// Whether `given` is the configured token.
pub fn is_token(given: Option<&str>, token: Option<&str>) -> bool {
    matches!((given, token), (Some(g), Some(t)) if same(g.as_bytes(), t.as_bytes()))
}

/// What the Host and Origin checks accept.
#[derive(Debug, Clone)]
pub struct Hosts {
    /// Names besides IP literals and `localhost` (`daemon.allowed_hosts`).
    pub allowed: Vec<String>,
    /// The port the door is bound to: a Host with another port is not for it.
    pub port: u16,
}

impl Hosts {
    /// A Host header value: an IP literal (a rebinding page cannot make the
    /// browser send one), `localhost`, or a configured name; with this
    /// door's port or none.
    pub fn host_is_ours(&self, host: &str) -> bool {
        let Some((name, port)) = split_host(host) else {
            return false;
        };
        let port_ok = port.is_none_or(|p| p.parse::<u16>().is_ok_and(|p| p == self.port));
        port_ok && self.name_is_ours(name)
    }

    /// An Origin header value (`scheme://host[:port]`): a page served from
    /// one of the names [`host_is_ours`](Self::host_is_ours) accepts, on
    /// any port (the dashboard's origin is the HTTP port, not Foxglove's).
    /// `null` and anything unparsable are refused.
    pub fn origin_is_ours(&self, origin: &str) -> bool {
        let Some((_, rest)) = origin.split_once("://") else {
            return false;
        };
        let authority = rest.split('/').next().unwrap_or_default();
        match split_host(authority) {
            Some((name, port)) => {
                port.is_none_or(|p| p.parse::<u16>().is_ok()) && self.name_is_ours(name)
            }
            None => false,
        }
    }

    fn name_is_ours(&self, name: &str) -> bool {
        name.parse::<IpAddr>().is_ok()
            || name.eq_ignore_ascii_case("localhost")
            || self.allowed.iter().any(|a| a.eq_ignore_ascii_case(name))
    }
}

/// `name[:port]` or `[v6][:port]`.
fn split_host(host: &str) -> Option<(&str, Option<&str>)> {
    if let Some(rest) = host.strip_prefix('[') {
        let (v6, tail) = rest.split_once(']')?;
        if !tail.is_empty() && !tail.starts_with(':') {
            return None;
        }
        Some((v6, tail.strip_prefix(':')))
    } else {
        Some(match host.rsplit_once(':') {
            Some((n, p)) => (n, Some(p)),
            None => (host, None),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hosts() -> Hosts {
        Hosts {
            allowed: vec!["rig-pc.lab".into()],
            port: 8080,
        }
    }

    #[test]
    fn only_ip_literals_localhost_and_configured_names_on_our_port_are_ours() {
        let h = hosts();
        for ok in [
            "127.0.0.1:8080",
            "localhost:8080",
            "LOCALHOST",
            "[::1]:8080",
            "10.0.0.5:8080",
            "rig-pc.lab:8080",
            "Rig-PC.lab",
        ] {
            assert!(h.host_is_ours(ok), "{ok}");
        }
        for bad in [
            "evil.example:8080",
            "127.0.0.1.evil.example:8080",
            "localhost:8081",
            "[::1:8080",
            "rig-pc.lab.evil:8080",
            "localhost:http",
        ] {
            assert!(!h.host_is_ours(bad), "{bad}");
        }
    }

    #[test]
    fn origins_of_our_own_names_on_any_port_are_ours_and_no_other() {
        let h = hosts();
        for ok in [
            "http://127.0.0.1:8080",
            "http://localhost:5173",
            "https://rig-pc.lab",
            "http://[::1]:8080",
        ] {
            assert!(h.origin_is_ours(ok), "{ok}");
        }
        for bad in [
            "http://evil.example",
            "null",
            "http://127.0.0.1.evil.example:8080",
            "file://",
            "http://localhost:port",
        ] {
            assert!(!h.origin_is_ours(bad), "{bad}");
        }
    }

    #[test]
    fn tokens_come_from_the_bearer_header_or_the_query() {
        assert_eq!(bearer("Bearer abc"), Some("abc"));
        assert_eq!(bearer("bearer  abc "), Some("abc"));
        assert_eq!(bearer("Basic abc"), None);
        assert_eq!(
            query_token(Some("x=1&token=a%2Bb%20c")),
            Some("a+b c".into())
        );
        assert_eq!(query_token(Some("tokens=1")), None);
        assert_eq!(query_token(None), None);
        assert!(is_token(Some("s3cret"), Some("s3cret")));
        assert!(!is_token(Some("s3cre"), Some("s3cret")));
        assert!(!is_token(None, Some("s3cret")));
        assert!(!is_token(Some("s3cret"), None));
    }
}
