//! The daemon's log lines, written by a thread of their own: stderr is a
//! pipe to journald, and a stuck reader must not stall the control loop.
//! When the queue is full, lines are dropped and the count is logged once
//! the queue has room again.

use std::sync::OnceLock;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{SyncSender, TrySendError};

enum Msg {
    Line(String),
    Flush(SyncSender<()>),
}

static LOG: OnceLock<SyncSender<Msg>> = OnceLock::new();
static DROPPED: AtomicU64 = AtomicU64::new(0);

/// Starts the log thread; until then (and in tests) lines go to stderr directly.
pub fn start() {
    LOG.get_or_init(|| {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Msg>(4096);
        std::thread::Builder::new()
            .name("chainrig-log".into())
            .spawn(move || {
                for msg in rx {
                    match msg {
                        Msg::Line(line) => eprintln!("{line}"),
                        Msg::Flush(done) => {
                            let _ = done.send(());
                        }
                    }
                }
            })
            .expect("spawning the log thread");
        tx
    });
}

/// One line, never waiting.
pub fn line(text: String) {
    let Some(tx) = LOG.get() else {
        eprintln!("{text}");
        return;
    };
    let dropped = DROPPED.load(Ordering::Relaxed);
    if dropped > 0
        && tx
            .try_send(Msg::Line(format!(
                "chainrig: {dropped} log lines dropped (stderr was not read)"
            )))
            .is_ok()
    {
        DROPPED.fetch_sub(dropped, Ordering::Relaxed);
    }
    if let Err(TrySendError::Full(_)) = tx.try_send(Msg::Line(text)) {
        DROPPED.fetch_add(1, Ordering::Relaxed);
    }
}

/// Waits (at most `limit`) until every line so far is written: at exit.
pub fn flush(limit: std::time::Duration) {
    if let Some(tx) = LOG.get() {
        let (done, wait) = std::sync::mpsc::sync_channel(1);
        if tx.send(Msg::Flush(done)).is_ok() {
            let _ = wait.recv_timeout(limit);
        }
    }
}

/// `log!("...", args)`: a formatted [`line`].
macro_rules! log {
    ($($arg:tt)*) => {
        $crate::daemon::log::line(format!($($arg)*))
    };
}
pub(crate) use log;
