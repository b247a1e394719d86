//! What the daemon checks before it starts: the bearer token, the data
//! directory, and the UTC stamps its recordings are named by.

use std::path::Path;

use crate::daemon::error::DaemonError;

/// Shortest token accepted: a guessable token is no token.
pub const MIN_TOKEN_LEN: usize = 16;

/// Reads a bearer token: one line, surrounding whitespace ignored.
pub fn load_token(path: &Path, origin: &str) -> Result<String, DaemonError> {
    let err = |message: String| DaemonError::Token {
        file: path.display().to_string(),
        origin: origin.into(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    let mode = std::os::unix::fs::PermissionsExt::mode(
        &std::fs::metadata(path)
            .map_err(|e| err(format!("cannot read: {e}")))?
            .permissions(),
    );
    // Anyone who can read the token can drive the rig.
    if mode & 0o006 != 0 || mode & 0o020 != 0 {
        return Err(err(format!(
            "is readable or writable by other users (mode {:04o}); expected access for its owner (and at most read for its group): run `chmod 600 {}`",
            mode & 0o7777,
            path.display()
        )));
    }
    let token = text.trim();
    if token.is_empty() {
        return Err(err(format!(
            "is empty; expected one line holding the token (at least {MIN_TOKEN_LEN} characters, e.g. from `openssl rand -hex 32`)"
        )));
    }
    if token.lines().count() > 1 {
        return Err(err("expected one line, found several".into()));
    }
    if token.len() < MIN_TOKEN_LEN || token.chars().any(|c| c.is_whitespace() || c.is_control()) {
        return Err(err(format!(
            "expected a token of at least {MIN_TOKEN_LEN} printable characters without spaces, found {} characters",
            token.chars().count()
        )));
    }
    Ok(token.to_string())
}

/// A non-loopback address needs `allow_remote`: the API is plain HTTP, so
/// the bearer token crosses the network readable by anyone on it.
pub fn check_listen(
    addr: std::net::SocketAddr,
    origin: &str,
    allow_remote: bool,
) -> Result<(), DaemonError> {
    if addr.ip().is_loopback() {
        return Ok(());
    }
    if !allow_remote {
        return Err(DaemonError::Remote {
            addr: addr.to_string(),
            origin: origin.into(),
        });
    }
    crate::daemon::log::log!(
        "chainrig: warning: listening on {addr} (from {origin}, --allow-remote): the API is plain HTTP, so the bearer token and every reply cross the network unencrypted; use it on an isolated rig network only, or keep 127.0.0.1 and tunnel with `ssh -L`"
    );
    Ok(())
}

/// Creates the data directory if needed and proves it writable.
pub fn prepare_data_dir(dir: &Path, origin: &str) -> Result<(), DaemonError> {
    let err = |message: String| DaemonError::DataDir {
        dir: dir.display().to_string(),
        origin: origin.into(),
        message,
    };
    std::fs::create_dir_all(dir).map_err(|e| err(format!("cannot create: {e}")))?;
    let probe = dir.join(".chainrig-write-test");
    std::fs::write(&probe, b"ok").map_err(|e| {
        err(format!(
            "not writable: {e}; expected a directory the daemon may write recordings to"
        ))
    })?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("chainrig-daemon-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn bad_token_files_are_refused_with_the_file_and_what_was_expected() {
        let d = scratch("token");
        let missing = load_token(&d.join("nope"), "cfg.toml: daemon.token_file").unwrap_err();
        let m = missing.to_string();
        assert!(
            m.contains("nope") && m.contains("daemon.token_file") && m.contains("cannot read"),
            "{m}"
        );
        std::fs::write(d.join("empty"), "\n  \n").unwrap();
        private(&d.join("empty"));
        let m = load_token(&d.join("empty"), "--token-file")
            .unwrap_err()
            .to_string();
        assert!(
            m.contains("empty") && m.contains("expected one line"),
            "{m}"
        );
        std::fs::write(d.join("short"), "abc\n").unwrap();
        private(&d.join("short"));
        let m = load_token(&d.join("short"), "--token-file")
            .unwrap_err()
            .to_string();
        assert!(m.contains("at least 16"), "{m}");
        std::fs::write(d.join("two"), "0123456789abcdef\n0123456789abcdef\n").unwrap();
        private(&d.join("two"));
        let m = load_token(&d.join("two"), "--token-file")
            .unwrap_err()
            .to_string();
        assert!(m.contains("one line"), "{m}");
        std::fs::write(d.join("good"), "  0123456789abcdef0123\n").unwrap();
        private(&d.join("good"));
        assert_eq!(
            load_token(&d.join("good"), "--token-file").unwrap(),
            "0123456789abcdef0123"
        );
    }

    fn private(p: &Path) {
        set_mode(p, 0o600);
    }

    fn set_mode(p: &Path, mode: u32) {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
    }

    #[test]
    fn a_token_file_others_can_read_is_refused_with_the_chmod_that_fixes_it() {
        let d = scratch("token-mode");
        let f = d.join("token");
        std::fs::write(&f, "0123456789abcdef0123\n").unwrap();
        for mode in [0o644, 0o604, 0o660, 0o666] {
            set_mode(&f, mode);
            let m = load_token(&f, "rig.toml: daemon.token_file")
                .unwrap_err()
                .to_string();
            assert!(
                m.contains(&format!("mode {mode:04o}"))
                    && m.contains(&format!("chmod 600 {}", f.display()))
                    && m.contains("daemon.token_file"),
                "{m}"
            );
        }
        for mode in [0o600, 0o400, 0o640] {
            set_mode(&f, mode);
            assert_eq!(
                load_token(&f, "--token-file").unwrap(),
                "0123456789abcdef0123"
            );
        }
    }

    #[test]
    fn an_unwritable_data_dir_is_refused_naming_it() {
        let d = scratch("datadir");
        let file = d.join("a-file");
        std::fs::write(&file, "x").unwrap();
        let m = prepare_data_dir(&file.join("sub"), "--data-dir")
            .unwrap_err()
            .to_string();
        assert!(
            m.contains("a-file/sub") && m.contains("--data-dir") && m.contains("cannot create"),
            "{m}"
        );
        prepare_data_dir(&d.join("fresh/dir"), "--data-dir").unwrap();
        assert!(d.join("fresh/dir").is_dir());
    }
}
