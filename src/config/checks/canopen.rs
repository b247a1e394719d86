//! `[canopen]`, `[actuators]` and the send-on-change channels: the
//! master's and nodes' settings, each CiA 402 axis against its node, the
//! rig's limits and the daemon's own command-gap abort.

use crate::config::canopen::ActuatorProtocol;
use crate::config::parse::ConfigError;
use crate::config::rig::RigConfig;

/// Each naming its key; the first problem found is the error.
pub(super) fn check(c: &RigConfig, file: &str) -> Result<(), ConfigError> {
    send_on_change(c, file)?;
    section(c, file)?;
    axes(c, file)
}

/// A channel that sends only on change needs a timeout of its own.
fn send_on_change(c: &RigConfig, file: &str) -> Result<(), ConfigError> {
    let bad = |key: String, message: String| {
        Err(ConfigError::Invalid {
            file: file.into(),
            key,
            message,
        })
    };
    let s = &c.signals;
    for (role, ch) in [
        ("torque_in", &s.torque_in),
        ("torque_out", &s.torque_out),
        ("speed_in", &s.speed_in),
        ("speed_out", &s.speed_out),
        ("angle_in", &s.angle_in),
        ("angle_out", &s.angle_out),
    ] {
        match ch.stale_timeout_ms {
            Some(v) if !(v.is_finite() && v > 0.0) => {
                return bad(
                    format!("signals.{role}.stale_timeout_ms"),
                    format!("expected a positive number, found {v}"),
                );
            }
            None if ch.send_on_change => {
                return bad(
                    format!("signals.{role}.stale_timeout_ms"),
                    "a send-on-change channel needs its own stale timeout (ms)".into(),
                );
            }
            _ => {}
        }
    }
    Ok(())
}

/// The master's node id, heartbeat, SYNC and timeouts, and each node's
/// id, heartbeat and start-up writes.
fn section(c: &RigConfig, file: &str) -> Result<(), ConfigError> {
    let bad = |key: String, message: String| {
        Err(ConfigError::Invalid {
            file: file.into(),
            key,
            message,
        })
    };
    if let Some(co) = &c.canopen {
        if !(1..=127).contains(&co.master_node_id) {
            return bad(
                "canopen.master_node_id".into(),
                format!("expected 1..=127, found {}", co.master_node_id),
            );
        }
        if co.heartbeat_ms == 0 {
            return bad(
                "canopen.heartbeat_ms".into(),
                "expected a positive period".into(),
            );
        }
        for (key, v, zero_ok) in [
            ("canopen.sync_period_ms", co.sync_period_ms, true),
            ("canopen.boot_timeout_ms", co.boot_timeout_ms, false),
            ("canopen.sdo_timeout_ms", co.sdo_timeout_ms, false),
        ] {
            if !(v.is_finite() && (v > 0.0 || (zero_ok && v == 0.0))) {
                return bad(key.into(), format!("expected a positive number, found {v}"));
            }
        }
        if co.nodes.is_empty() {
            return bad("canopen.nodes".into(), "expected at least one node".into());
        }
        for (i, n) in co.nodes.iter().enumerate() {
            let key = |k: &str| format!("canopen.nodes[{i}].{k}");
            if !(1..=127).contains(&n.node_id) || n.node_id == co.master_node_id {
                return bad(
                    key("node_id"),
                    format!(
                        "expected 1..=127 other than canopen.master_node_id ({}), found {}",
                        co.master_node_id, n.node_id
                    ),
                );
            }
            if let Some(j) = co.nodes[..i]
                .iter()
                .position(|m| m.node_id == n.node_id || m.name == n.name)
            {
                return bad(
                    key("node_id"),
                    format!(
                        "node \"{}\" (id {}) repeats node {j} (\"{}\", id {})",
                        n.name, n.node_id, co.nodes[j].name, co.nodes[j].node_id
                    ),
                );
            }
            if n.heartbeat_ms == 0
                || !(n.heartbeat_timeout_ms.is_finite()
                    && n.heartbeat_timeout_ms > f64::from(n.heartbeat_ms))
            {
                return bad(
                    key("heartbeat_timeout_ms"),
                    format!(
                        "expected a heartbeat_ms > 0 and a timeout longer than it, found {} ms and {} ms",
                        n.heartbeat_ms, n.heartbeat_timeout_ms
                    ),
                );
            }
            for (k, w) in n.sdo.iter().enumerate() {
                if ![1, 2, 4].contains(&w.size) {
                    return bad(
                        format!("canopen.nodes[{i}].sdo[{k}].size"),
                        format!("expected 1, 2 or 4 bytes, found {}", w.size),
                    );
                }
                let bits = 8 * u32::from(w.size);
                let fits = if bits == 32 {
                    w.value >= i64::from(i32::MIN) && w.value <= i64::from(u32::MAX)
                } else {
                    w.value >= -(1 << (bits - 1)) && w.value < (1 << bits)
                };
                if !fits {
                    return bad(
                        format!("canopen.nodes[{i}].sdo[{k}].value"),
                        format!("{} does not fit in {} bytes", w.value, w.size),
                    );
                }
            }
        }
    }
    Ok(())
}

/// CiA 402 axes: a node each, the right mode, heartbeat consumers above
/// the master's heartbeat and the daemon's command gap, limits within the
/// rig's.
fn axes(c: &RigConfig, file: &str) -> Result<(), ConfigError> {
    let bad = |key: String, message: String| {
        Err(ConfigError::Invalid {
            file: file.into(),
            key,
            message,
        })
    };
    let a = &c.actuators;
    if a.protocol == ActuatorProtocol::Reference {
        return Ok(());
    }
    let Some(co) = &c.canopen else {
        return bad(
            "actuators.protocol".into(),
            "\"cia402\" needs a [canopen] section with the drive's and brake's nodes".into(),
        );
    };
    for (side, axis, velocity) in [("drive", &a.drive, true), ("brake", &a.brake, false)] {
        let Some(x) = axis else {
            return bad(
                format!("actuators.{side}"),
                "expected a CiA 402 axis for protocol \"cia402\"".into(),
            );
        };
        let key = |k: &str| format!("actuators.{side}.{k}");
        if co.node(&x.node).is_none() {
            let names: Vec<&str> = co.nodes.iter().map(|n| n.name.as_str()).collect();
            return bad(
                key("node"),
                format!(
                    "no [[canopen.nodes]] is named \"{}\" (nodes: {})",
                    x.node,
                    names.join(", ")
                ),
            );
        }
        if x.mode.is_velocity() != velocity {
            return bad(
                key("mode"),
                format!(
                    "the {side} needs a {} mode, found {:?}",
                    if velocity { "velocity" } else { "torque" },
                    x.mode
                ),
            );
        }
        if u32::from(x.heartbeat_consumer_ms) < 2 * u32::from(co.heartbeat_ms) {
            return bad(
                key("heartbeat_consumer_ms"),
                format!(
                    "expected at least twice canopen.heartbeat_ms ({} ms), found {}",
                    co.heartbeat_ms, x.heartbeat_consumer_ms
                ),
            );
        }
        // The drive's and brake's heartbeat consumers are the CiA 402 form
        // of the command watchdog: the daemon's own abort on a stalled loop
        // must come before they stop the rig mid-run.
        if c.safety.command_gap_abort_ms >= f64::from(x.heartbeat_consumer_ms) {
            return bad(
                key("heartbeat_consumer_ms"),
                format!(
                    "expected more than safety.command_gap_abort_ms ({} ms): the daemon's own abort on missing commands must come before the {side}'s heartbeat consumer stops the rig, found {}",
                    c.safety.command_gap_abort_ms, x.heartbeat_consumer_ms
                ),
            );
        }
        if let Some(v) = x.max_profile_velocity_rpm
            && !(v.is_finite() && v >= c.limits.max_speed_rpm)
        {
            return bad(
                key("max_profile_velocity_rpm"),
                format!(
                    "expected at least limits.max_speed_rpm ({}): the drive's limit is the second layer, found {v}",
                    c.limits.max_speed_rpm
                ),
            );
        }
        if let Some(p) = x.max_torque_permille
            && !(1..=5000).contains(&p)
        {
            return bad(
                key("max_torque_permille"),
                format!("expected 1..=5000 ‰, found {p}"),
            );
        }
        if !velocity {
            match x.rated_torque_nm {
                Some(r) if r.is_finite() && r >= c.limits.max_torque_nm => {}
                found => {
                    return bad(
                        key("rated_torque_nm"),
                        format!(
                            "expected the brake's rated torque, at least limits.max_torque_nm ({}), found {found:?}",
                            c.limits.max_torque_nm
                        ),
                    );
                }
            }
        }
    }
    Ok(())
}
