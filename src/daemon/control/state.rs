//! `Loop`: everything the control loop holds between two wake-ups, and
//! how it is made. The central type: this file imports no other file of
//! the folder; each concern adds its methods from its own file.

use std::collections::BTreeSet;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use crate::config::LoadedConfig;
use crate::core::sequencer::Sequencer;
use crate::daemon::api::Shared;
use crate::daemon::counters::BusCounters;
use crate::daemon::live::{FaultHistory, LiveFeed, PromptClock};
use crate::daemon::notify::Notifier;
use crate::daemon::recorder::Recorder;
use crate::daemon::reports::{PlanFiles, ReportJob};
use crate::io::can::{self, KernelDrops};

pub(crate) struct Loop {
    pub(super) loaded: Arc<LoadedConfig>,
    pub(super) iface: String,
    pub(super) data_dir: PathBuf,
    pub(super) seq: Sequencer,
    pub(super) recorder: Recorder,
    pub(super) shared: Arc<Mutex<Shared>>,
    pub(super) bus: BusCounters,
    pub(super) bits_window: f64,
    pub(super) frames_window: u64,
    pub(super) window_start_ns: u64,
    pub(super) drops_at_start: Option<KernelDrops>,
    pub(super) recording: Option<PathBuf>,
    pub(super) recorder_error: Option<String>,
    pub(super) shutting_down: bool,
    pub(super) plans_finished: u32,
    pub(super) command_line: String,
    pub(super) link_down: bool,
    /// `daemon.recorder_stall_abort_ms`.
    pub(super) stall_limit: Duration,
    /// The plan running was already stopped for a stalled recorder.
    pub(super) stall_aborted: bool,
    pub(super) messages_dropped_seen: u64,
    pub(super) notifier: Option<Notifier>,
    /// Recording names this process gave out (two plans in one second).
    pub(super) used_names: BTreeSet<String>,
    pub(super) live: LiveFeed,
    pub(super) fault_history: FaultHistory,
    pub(super) prompt_clock: PromptClock,
    /// The report thread's queue; a send never waits.
    pub(super) reporter: std::sync::mpsc::Sender<ReportJob>,
    /// The finished plan's results, until its results directory exists.
    pub(super) pending_report: Option<Box<crate::core::campaign::CampaignReport>>,
    /// The last finished plan's files, for the dashboard's links.
    pub(super) plan_files: Option<PlanFiles>,
    /// (runs done, state, plans finished) when the results were last sent:
    /// the results JSON is made again only when one of them moves.
    pub(super) results_key: Option<(usize, &'static str, u32)>,
    /// `--foxglove`: everything the recording gets, offered live.
    pub(super) foxglove: Option<crate::daemon::foxglove::FoxgloveLive>,
    /// How punctual the loop has been since the daemon started.
    pub(super) timing: crate::daemon::timing::LoopTiming,
    /// `daemon.lock_memory` took effect; else why not (when asked for).
    pub(super) memory_locked: bool,
    pub(super) memory_lock_error: Option<String>,
    /// `daemon.realtime_priority`: asked for, granted, or why not.
    pub(super) realtime: crate::io::realtime::RealtimeStatus,
    /// Times the recorder thread died and was started again.
    pub(super) recorder_deaths: u32,
    /// The accept policy every listener shares, for `/status`.
    pub(super) policy: Arc<crate::daemon::accept::Policy>,
    /// Set when the recorder died too often: the daemon exits non-zero
    /// once the rig is safe, for systemd to start it afresh.
    pub(super) recorder_given_up: Option<String>,
}

/// What [`Loop::new`] is made of; the rest starts empty.
pub(in crate::daemon) struct LoopParts {
    pub loaded: Arc<LoadedConfig>,
    pub iface: String,
    pub data_dir: PathBuf,
    pub seq: Sequencer,
    pub recorder: Recorder,
    pub shared: Arc<Mutex<Shared>>,
    pub live: LiveFeed,
    pub reporter: std::sync::mpsc::Sender<ReportJob>,
    pub foxglove: Option<crate::daemon::foxglove::FoxgloveLive>,
    pub policy: Arc<crate::daemon::accept::Policy>,
    pub command_line: String,
    pub memory_locked: bool,
    pub memory_lock_error: Option<String>,
    pub realtime: crate::io::realtime::RealtimeStatus,
}

impl Loop {
    /// Made on the control thread, whose clocks its timing account reads.
    pub(in crate::daemon) fn new(p: LoopParts) -> Loop {
        let d = &p.loaded.config.daemon;
        let stall_limit = Duration::from_secs_f64(d.recorder_stall_abort_ms * 1e-3);
        let period_ms = 1e3 / p.loaded.config.safety.command_rate_hz;
        Loop {
            timing: crate::daemon::timing::LoopTiming::new(period_ms),
            stall_limit,
            loaded: p.loaded,
            iface: p.iface,
            data_dir: p.data_dir,
            seq: p.seq,
            recorder: p.recorder,
            shared: p.shared,
            live: p.live,
            reporter: p.reporter,
            foxglove: p.foxglove,
            policy: p.policy,
            command_line: p.command_line,
            memory_locked: p.memory_locked,
            memory_lock_error: p.memory_lock_error,
            realtime: p.realtime,
            bus: BusCounters::default(),
            bits_window: 0.0,
            frames_window: 0,
            window_start_ns: can::now_ns(),
            drops_at_start: None,
            recording: None,
            recorder_error: None,
            shutting_down: false,
            plans_finished: 0,
            link_down: false,
            stall_aborted: false,
            messages_dropped_seen: 0,
            notifier: crate::daemon::notify::Notifier::from_env(),
            used_names: Default::default(),
            fault_history: Default::default(),
            prompt_clock: Default::default(),
            pending_report: None,
            plan_files: None,
            results_key: None,
            recorder_deaths: 0,
            recorder_given_up: None,
        }
    }

    /// The recorder, to finish its file once the loop has ended.
    pub(in crate::daemon) fn into_recorder(self) -> Recorder {
        self.recorder
    }
}
