//! The plan sequencer against the virtual rig in simulated time: a plan
//! runs to the end, its recording replays to the same bytes, every abort
//! cause brings the rig to a safe stop, the link can drop and come back.
//! No sockets here: the same sequencer runs live in `tests/vcan.rs`.

mod support;

use chainrig::config::LoadedConfig;
use chainrig::core::analyse::Flag;
use chainrig::core::dbc::DecodeTable;
use chainrig::core::events::{AbortCause, RigEvent};
use chainrig::core::frame::Frame;
use chainrig::core::sequencer::{
    Command, CommandError, Output, Sequencer, chain_on_prompt, offset_prompt,
};
use chainrig::io::replay::{ReplayHooks, ReplayOptions, replay_file};
use chainrig::sim::rig::{SimItem, Truth, VirtualRig};
use support::cli::scratch;
use support::recording::record_outputs;
use support::rig::{Plan, RATE_HZ, SHORT, assert_fit_recovers, bench_points};

/// The virtual rig and the sequencer wired together with no delay; the
/// rig's own watchdog is the bench's (commands lost while the link is down).
struct Bench {
    rig: VirtualRig,
    seq: Sequencer,
    table: DecodeTable,
    recorded: Vec<Output>,
    next_tick_ns: u64,
    link_up: bool,
    last_cmd_ns: u64,
    items: Vec<SimItem>,
    finished: bool,
    /// DriveStatus State the rig reports instead of its own (fault injection).
    forced_drive_state: Option<u8>,
    /// While set, the caller is stalled: frames wait here and no tick comes.
    held: Option<Vec<Frame>>,
}

impl Bench {
    fn new(loaded: &LoadedConfig, seed: u64) -> Bench {
        Bench::with_truth(loaded, Truth::realistic(seed, RATE_HZ))
    }

    fn with_truth(loaded: &LoadedConfig, truth: Truth) -> Bench {
        let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name).unwrap();
        let rig = VirtualRig::follower(&loaded.config, table.clone(), truth).unwrap();
        let t0 = rig.now_ns();
        Bench {
            rig,
            seq: Sequencer::new(loaded, true).unwrap(),
            table,
            recorded: Vec::new(),
            next_tick_ns: t0,
            link_up: true,
            last_cmd_ns: t0,
            items: Vec::new(),
            finished: false,
            forced_drive_state: None,
            held: None,
        }
    }

    fn now(&self) -> u64 {
        self.rig.now_ns()
    }

    fn drain(&mut self) {
        while let Some(o) = self.seq.poll_output() {
            match &o {
                Output::Send(f) if self.link_up => {
                    self.rig.on_command(f);
                    self.last_cmd_ns = f.timestamp_ns;
                }
                Output::PlanFinished(_) => self.finished = true,
                _ => {}
            }
            self.recorded.push(o);
        }
    }

    /// One transducer period of the rig, then a tick if one is due.
    fn step(&mut self) {
        let now = self.now();
        let f = self.rig.follow_mut();
        let alive = now.saturating_sub(self.last_cmd_ns) <= 200_000_000;
        if !alive {
            f.drive_enable = false;
            f.brake_enable = false;
        }
        f.drive_state = self.forced_drive_state.unwrap_or(u8::from(f.drive_enable));
        if f.drive_state > 1 {
            f.drive_enable = false;
        }
        f.brake_state = u8::from(f.brake_enable);
        self.items.clear();
        self.rig.step(&mut self.items).unwrap();
        for item in std::mem::take(&mut self.items) {
            if let SimItem::Frame(_, frame) = item
                && self.link_up
            {
                if let Some(held) = &mut self.held {
                    held.push(frame);
                    continue;
                }
                self.seq.handle_frame(&frame);
                self.drain();
            }
        }
        if self.held.is_some() {
            self.next_tick_ns = now;
        } else if now >= self.next_tick_ns {
            self.next_tick_ns += 20_000_000;
            self.seq.handle_timeout(now);
            self.drain();
        }
    }

    fn command(&mut self, c: Command) -> Result<(), CommandError> {
        let r = self.seq.handle_command(self.now(), c);
        self.drain();
        r
    }

    fn run_until(&mut self, limit_s: f64, mut done: impl FnMut(&Bench) -> bool) {
        let end = self.now() + (limit_s * 1e9) as u64;
        while !done(self) {
            assert!(self.now() < end, "not done after {limit_s} s of rig time");
            self.step();
        }
    }

    fn events(&self) -> Vec<(u64, RigEvent)> {
        self.recorded
            .iter()
            .filter_map(|o| match o {
                Output::Event(t, e) => Some((*t, e.clone())),
                _ => None,
            })
            .collect()
    }

    fn runs(&self) -> Vec<chainrig::core::analyse::RunResult> {
        self.recorded
            .iter()
            .filter_map(|o| match o {
                Output::Run(_, r) => Some((**r).clone()),
                _ => None,
            })
            .collect()
    }

    /// Brake commands sent: (time, torque N·m, enabled).
    fn brake_commands(&self) -> Vec<(u64, f64, bool)> {
        self.commands("BrakeCommand", "TorqueSetpoint", 0x202)
    }

    /// Drive commands sent: (time, speed rpm, enabled).
    fn drive_commands(&self) -> Vec<(u64, f64, bool)> {
        self.commands("DriveCommand", "SpeedSetpoint", 0x201)
    }

    fn commands(&self, message: &str, setpoint: &str, id: u32) -> Vec<(u64, f64, bool)> {
        let sig = self.table.signal(message, setpoint).unwrap();
        let en = self.table.signal(message, "Enable").unwrap();
        self.sent(id)
            .map(|f| {
                (
                    f.timestamp_ns,
                    self.table.decode(sig, &f.data),
                    self.table.decode_bits(en, &f.data) != 0,
                )
            })
            .collect()
    }

    fn sent(&self, id: u32) -> impl Iterator<Item = &Frame> {
        self.recorded.iter().filter_map(move |o| match o {
            Output::Send(f) if f.id == id => Some(f),
            _ => None,
        })
    }

    fn start(&mut self) {
        self.command(Command::Start {
            recording: "plan.mcap".into(),
        })
        .unwrap();
    }

    /// The controller's error frame for bus-off, as the kernel delivers it.
    fn bus_off_frame(&mut self) {
        let f = Frame {
            timestamp_ns: self.now(),
            id: chainrig::core::frame::CAN_ERR_BUSOFF,
            is_error: true,
            dlc: 8,
            ..Frame::default()
        };
        self.seq.handle_frame(&f);
        self.drain();
    }

    /// An abort from the daemon's edges (a signal, the recorder failing).
    fn edge_abort(&mut self, cause: AbortCause, message: &str) {
        let now = self.now();
        self.seq.handle_abort(now, cause, message.into());
        self.drain();
    }

    /// The caller stops for `ms` (a stalled daemon): the rig runs on, its
    /// frames wait in the socket, then all arrive at once, then a tick.
    fn stall(&mut self, ms: u64) {
        let end = self.now() + ms * 1_000_000;
        self.held = Some(Vec::new());
        self.run_until(1.0 + ms as f64 * 1e-3, |b| b.now() >= end);
        for frame in self.held.take().unwrap() {
            self.seq.handle_frame(&frame);
            self.drain();
        }
    }

    /// Until the first run has gone for `into_s`.
    fn run_into_first_run(&mut self, into_s: f64) -> u64 {
        self.run_until(60.0, |b| {
            b.events()
                .iter()
                .any(|(_, e)| matches!(e, RigEvent::RunStart { .. }))
        });
        let t = self.now() + (into_s * 1e9) as u64;
        self.run_until(10.0, |b| b.now() >= t);
        self.now()
    }
}

#[test]
fn a_plan_runs_to_the_end_and_its_recording_replays_to_the_same_bytes() {
    let loaded = SHORT.loaded();
    let mut b = Bench::new(&loaded, 21);
    b.run_until(1.0, |b| b.now() > b.rig.truth().start_ns + 300_000_000);
    b.start();
    assert_eq!(
        b.command(Command::Start {
            recording: "again.mcap".into()
        }),
        Err(CommandError::Busy("tare"))
    );
    b.run_until(120.0, |b| b.finished);
    let runs = b.runs();
    assert_eq!(runs.len(), 4);
    for r in &runs {
        assert!(r.valid, "{:?}", r.flags);
        assert!(
            r.efficiency > 0.9 && r.efficiency < 1.0,
            "η {}",
            r.efficiency
        );
        assert!((r.speed_in_rpm - r.condition.speed_rpm).abs() < 0.5);
    }
    let kinds: Vec<&'static str> = b
        .events()
        .iter()
        .map(|(_, e)| match e {
            RigEvent::PlanStart { .. } => "plan_start",
            RigEvent::Tare { .. } => "tare",
            RigEvent::Prompt { .. } => "prompt",
            RigEvent::OperatorConfirm { .. } => "confirm",
            RigEvent::ConditionStart { .. } => "condition",
            RigEvent::SteadyReached { .. } => "steady",
            RigEvent::RunStart { .. } => "run_start",
            RigEvent::RunEnd { .. } => "run_end",
            RigEvent::SafeState => "safe",
            RigEvent::PlanEnd { completed: true } => "plan_end",
            e => panic!("unexpected event {e:?}"),
        })
        .collect();
    assert_eq!(
        kinds,
        [
            "plan_start",
            "tare",
            "prompt",
            "confirm",
            "condition",
            "steady",
            "run_start",
            "run_end",
            "run_start",
            "run_end",
            "condition",
            "steady",
            "run_start",
            "run_end",
            "run_start",
            "run_end",
            "safe",
            "plan_end"
        ]
    );
    // The last command leaves the drive and brake disabled.
    assert!(!b.drive_commands().last().unwrap().2);
    assert!(!b.brake_commands().last().unwrap().2);
    let live = b
        .recorded
        .iter()
        .find_map(|o| match o {
            Output::PlanFinished(r) => Some(r.to_json()),
            _ => None,
        })
        .unwrap();
    let dir = scratch("sequencer-replay");
    let path = dir.join("plan.mcap");
    record_outputs(&loaded, &b.recorded, &path);
    let replayed = replay_file(&path, ReplayOptions::default(), ReplayHooks::default())
        .unwrap()
        .report;
    assert_eq!(replayed.to_json(), live);
}

/// The results view the daemon refreshes in its control loop (made from
/// borrowed runs) is the cloned report's results.json, byte for byte, at
/// every state the plan goes through, with none, some and all runs done,
/// and after it ends.
#[test]
fn the_results_so_far_are_the_reports_json_at_every_state() {
    let loaded = SHORT.loaded();
    let mut b = Bench::new(&loaded, 23);
    b.run_until(1.0, |b| b.now() > b.rig.truth().start_ns + 300_000_000);
    assert_eq!(b.seq.report_json(), None, "no plan has run");
    b.start();
    let mut seen = std::collections::BTreeSet::new();
    let mut last = None;
    while !b.finished {
        b.step();
        let st = b.seq.status();
        let key = (st.state, st.runs_done);
        if last != Some(key) {
            last = Some(key);
            let report = b.seq.report().expect("a plan is running or has run");
            assert_eq!(
                b.seq.report_json().as_deref(),
                Some(report.to_json().as_str()),
                "in {key:?}"
            );
            assert_eq!(report.runs.len(), st.runs_done, "in {key:?}");
            assert_eq!(report.recording.as_deref(), Some("plan.mcap"));
            assert_eq!(report.config.as_deref(), Some(loaded.source.as_str()));
            seen.insert(st.runs_done);
        }
        assert!(
            b.now() < b.rig.truth().start_ns + 200_000_000_000,
            "the plan did not end"
        );
    }
    assert_eq!(seen, (0..=4).collect(), "runs done at the states checked");
    let end = b.seq.report().unwrap();
    assert_eq!(end.runs.len(), 4);
    assert_eq!(b.seq.report_json(), Some(end.to_json()));
}

#[test]
fn setpoints_ramp_at_the_configured_rates_and_stay_within_the_limits() {
    // Below the plan's 60 rpm on purpose: the command must be clamped.
    let loaded = SHORT.config(|c| c.limits.max_speed_rpm = 50.0);
    let mut b = Bench::new(&loaded, 22);
    b.start();
    b.run_until(120.0, |b| b.runs().len() >= 2);
    let t = b.now() + 3_000_000_000;
    b.run_until(5.0, |b| b.now() >= t);
    let drive = b.drive_commands();
    let brake = b.brake_commands();
    let rate = loaded.config.safety.speed_ramp_rpm_per_s;
    let torque_rate = loaded.config.safety.torque_ramp_nm_per_s;
    for w in drive.windows(2) {
        let dt = (w[1].0 - w[0].0) as f64 * 1e-9;
        assert!(w[1].1 <= 50.0 + 1e-9, "speed {} over the limit", w[1].1);
        assert!((w[1].1 - w[0].1).abs() <= rate * dt + 0.011, "{w:?}");
    }
    for w in brake.windows(2) {
        let dt = (w[1].0 - w[0].0) as f64 * 1e-9;
        assert!(
            (w[1].1 - w[0].1).abs() <= torque_rate * dt + 0.0011,
            "{w:?}"
        );
    }
    assert!(drive.iter().any(|d| (d.1 - 50.0).abs() < 1e-6));
    // 50 Hz with rolling counters.
    let counters: Vec<u8> = b.sent(0x201).map(|f| f.data[6]).collect();
    for w in counters.windows(2) {
        assert_eq!(w[1], w[0].wrapping_add(1));
    }
    let span_s = (drive.last().unwrap().0 - drive[0].0) as f64 * 1e-9;
    let hz = (drive.len() - 1) as f64 / span_s;
    assert!((hz - 50.0).abs() < 2.0, "{hz} Hz");
}

/// Injects a cause a second into the first run and checks the safe stop
/// and that the abort says `message`.
fn abort_case(cause: AbortCause, message: &str, inject: impl FnOnce(&mut Bench)) {
    let loaded = SHORT.loaded();
    let mut b = Bench::new(&loaded, 23);
    b.start();
    b.run_into_first_run(1.0);
    let t_fault = b.now();
    inject(&mut b);
    b.run_until(30.0, |b| b.finished);
    let events = b.events();
    let (t_abort, said) = events
        .iter()
        .find_map(|(t, e)| match e {
            RigEvent::Abort { cause: c, message } if *c == cause => Some((*t, message)),
            _ => None,
        })
        .unwrap_or_else(|| panic!("no abort for {cause:?}: {events:?}"));
    assert!(
        said.contains(message),
        "{cause:?}: the abort says «{said}», not «{message}»"
    );
    assert!(
        events
            .iter()
            .any(|(_, e)| matches!(e, RigEvent::RunAbort { repeat: 0, .. })),
        "{cause:?}: the run in progress is aborted"
    );
    assert!(matches!(
        events.last().unwrap().1,
        RigEvent::PlanEnd { completed: false }
    ));
    // Brake to zero in the first command after the abort, within 200 ms.
    let brake = b.brake_commands();
    let first = brake.iter().find(|c| c.0 >= t_abort).unwrap();
    assert_eq!((first.1, first.2), (0.0, false), "{cause:?}");
    assert!(
        first.0 - t_fault <= 200_000_000,
        "{cause:?}: brake released {} ms after the fault",
        (first.0 - t_fault) / 1_000_000
    );
    // Then the drive ramps down (never up) and ends disabled.
    let drive: Vec<_> = b
        .drive_commands()
        .into_iter()
        .filter(|c| c.0 >= t_abort)
        .collect();
    for w in drive.windows(2) {
        assert!(
            w[1].1 <= w[0].1,
            "{cause:?}: drive setpoint rose while stopping"
        );
    }
    assert_eq!(drive.last().unwrap().1, 0.0);
    assert!(!drive.last().unwrap().2);
    let runs = b.runs();
    assert_eq!(runs.len(), 1);
    assert!(!runs[0].valid && runs[0].flags.contains(&Flag::Aborted));
}

/// The abort table: one test per row, named for what it injects, with the
/// cause and a part of the message the abort must carry. Rig faults are
/// the follower's state as rig-sim's `--fault` sets it.
macro_rules! abort_cases {
    ($($test:ident: $cause:ident, $message:literal, $inject:expr;)+) => {
        $(
            #[test]
            fn $test() {
                abort_case(AbortCause::$cause, $message, $inject);
            }
        )+
    };
}

abort_cases! {
    a_transducer_fault_stops_the_rig: SensorFault, "transducer reports a fault",
        |b| b.rig.follow_mut().sensor_fault = true;
    an_overload_stops_the_rig: Overload, "transducer reports overload",
        |b| b.rig.follow_mut().sensor_overload = true;
    stale_data_stops_the_rig: Stale, "no complete transducer cycle",
        |b| b.rig.follow_mut().stale_speed_in = true;
    a_chain_skip_stops_the_rig: SpeedRatio, "(chain skip or snap)",
        |b| b.rig.follow_mut().output_speed_factor = 0.8;
    a_drive_fault_stops_the_rig: DriveFault, "drive reports fault code 7",
        |b| b.rig.follow_mut().drive_fault = 7;
    a_brake_fault_stops_the_rig: BrakeFault, "brake reports fault code 9",
        |b| b.rig.follow_mut().brake_fault = 9;
    a_drive_watchdog_trip_stops_the_rig: DriveWatchdog, "drive reports its command watchdog tripped",
        |b| b.forced_drive_state = Some(chainrig::core::protocol::STATE_WATCHDOG);
    a_stalled_caller_stops_the_rig_on_the_command_gap: CommandGap,
        "limit safety.command_gap_abort_ms = 100 ms",
        |b| b.stall(415);
    a_bus_off_stops_the_rig: BusOff, "error frame: CAN controller bus-off",
        Bench::bus_off_frame;
    an_operator_abort_stops_the_rig: Operator, "operator abort",
        |b| b.command(Command::Abort).unwrap();
    a_signal_stops_the_rig: Signal, "SIGTERM received",
        |b| b.edge_abort(AbortCause::Signal, "SIGTERM received");
    a_failed_recording_stops_the_rig: Recording, "No space left on device",
        |b| b.edge_abort(AbortCause::Recording, "No space left on device");
}

#[test]
fn a_link_outage_flags_the_run_and_the_plan_recovers() {
    let loaded = SHORT.loaded();
    let mut b = Bench::new(&loaded, 24);
    b.start();
    b.run_into_first_run(0.8);
    let now = b.now();
    b.seq.handle_link(now, false);
    b.link_up = false;
    let back = now + 600_000_000;
    b.run_until(5.0, |b| b.now() >= back);
    assert!(
        !b.rig.follow().drive_enable,
        "the rig's watchdog stopped it"
    );
    b.link_up = true;
    b.run_until(120.0, |b| b.finished);
    let runs = b.runs();
    assert_eq!(runs.len(), 5, "the interrupted repeat is done again");
    assert!(runs[0].flags.contains(&Flag::Aborted) && !runs[0].valid);
    assert_eq!((runs[0].condition.index, runs[0].repeat), (0, 0));
    assert_eq!((runs[1].condition.index, runs[1].repeat), (0, 0));
    assert!(runs[1..].iter().all(|r| r.valid), "{runs:?}");
    let events = b.events();
    assert!(
        events
            .iter()
            .any(|(_, e)| *e == RigEvent::Link { up: false })
    );
    assert!(
        events
            .iter()
            .any(|(_, e)| *e == RigEvent::Link { up: true })
    );
    assert!(matches!(
        events.last().unwrap().1,
        RigEvent::PlanEnd { completed: true }
    ));
}

#[test]
fn pause_and_resume_redo_the_interrupted_repeat() {
    let loaded = SHORT.loaded();
    let mut b = Bench::new(&loaded, 25);
    assert_eq!(
        b.command(Command::Pause),
        Err(CommandError::WrongState("pause", "idle"))
    );
    assert_eq!(b.command(Command::Abort), Err(CommandError::NotRunning));
    b.start();
    assert_eq!(
        b.command(Command::Confirm),
        Err(CommandError::WrongState("confirm", "tare"))
    );
    b.run_into_first_run(0.5);
    b.command(Command::Pause).unwrap();
    let t = b.now() + 3_000_000_000;
    b.run_until(5.0, |b| b.now() >= t);
    assert!(b.rig.speed_in_rpm() < 1.0, "paused means stopped");
    b.command(Command::Resume).unwrap();
    b.run_until(120.0, |b| b.finished);
    let runs = b.runs();
    assert_eq!(runs.len(), 5);
    assert!(runs[0].flags.contains(&Flag::Aborted));
    assert!(runs[1..].iter().all(|r| r.valid));
}

/// The time left that `/status` shows, against the plan as the virtual rig
/// then ran it: in a run, its count-down is the run's own end (its start
/// event plus the run length, as of the last input); at every state, the plan's is the time the
/// rig then took to the plan's end, less only the settling the rig needed
/// beyond what the config asks (the estimate is a floor: never above the
/// truth, and below it by the rig's lags only). Prompts are counted: the
/// chain-on prompt first, the second offset's later, each once.
#[test]
fn the_time_left_is_a_floor_of_the_time_the_plan_then_took() {
    let loaded = Plan {
        offsets: &[0.0, 2.0],
        ..SHORT
    }
    .loaded();
    let mut b = Bench::new(&loaded, 27);
    b.run_until(1.0, |b| b.now() > b.rig.truth().start_ns + 300_000_000);
    assert_eq!(b.seq.status().plan_left_s, None, "no plan, no time left");
    b.start();
    let mut seen = Vec::new();
    b.run_until(120.0, |b| {
        let s = b.seq.status();
        seen.push((
            b.now(),
            s.state,
            s.run_left_s,
            s.plan_left_s,
            s.prompts_left,
        ));
        b.finished
    });
    let events = b.events();
    let t_end = events
        .iter()
        .find_map(|(t, e)| matches!(e, RigEvent::PlanEnd { completed: true }).then_some(*t))
        .expect("the plan ends");
    let prompts: Vec<&str> = events
        .iter()
        .filter_map(|(_, e)| match e {
            RigEvent::Prompt { message } => Some(message.as_str()),
            _ => None,
        })
        .collect();
    assert_eq!(prompts, [chain_on_prompt(0.0), offset_prompt(2.0)]);
    let run_starts: Vec<u64> = events
        .iter()
        .filter_map(|(t, e)| matches!(e, RigEvent::RunStart { .. }).then_some(*t))
        .collect();
    assert_eq!(run_starts.len(), 8);

    let mut worst_over = f64::NEG_INFINITY;
    let mut worst_under = f64::NEG_INFINITY;
    let mut runs_checked = 0;
    for &(t, state, run_left, plan_left, _) in &seen {
        if state == "idle" {
            assert_eq!(plan_left, None);
            continue;
        }
        let truth = (t_end - t) as f64 * 1e-9;
        let plan_left = plan_left.unwrap_or_else(|| panic!("no time left in {state}"));
        worst_over = worst_over.max(plan_left - truth);
        worst_under = worst_under.max(truth - plan_left);
        if state == "run" {
            let start = run_starts.iter().rev().find(|&&s| s <= t).unwrap();
            let want = ((start + 2_000_000_000) as f64 - t as f64) * 1e-9;
            // The status is as of the last input, up to a transducer
            // period before the rig's clock.
            let late = run_left.unwrap() - want;
            assert!(
                (0.0..=1.0 / RATE_HZ + 1e-9).contains(&late),
                "{run_left:?} vs {want}"
            );
            runs_checked += 1;
        } else {
            assert_eq!(run_left, None, "{state}");
        }
    }
    assert!(runs_checked > 100, "{runs_checked}");
    eprintln!("time left: at most {worst_over:.3} s over, {worst_under:.3} s under the truth");
    // Never over (the status may lag the rig's clock by a sample).
    assert!(worst_over <= 1.0 / RATE_HZ, "{worst_over} s over the truth");
    // Under by the rig's own lags, which the plan cannot know: coming to
    // a standstill (at the prompt and the stop) and into band.
    let total = (t_end - seen[0].0) as f64 * 1e-9;
    assert!(
        worst_under <= 0.1 * total,
        "{worst_under} s under the truth, of {total} s"
    );
    // The prompts ahead: two from the start, one once the first is passed,
    // none after the second.
    let counts: Vec<usize> = seen.iter().filter(|s| s.1 != "idle").map(|s| s.4).collect();
    let mut changes = counts.clone();
    changes.dedup();
    assert_eq!(changes, [2, 1, 0], "{counts:?}");
}

#[test]
fn a_zero_beyond_its_limit_refuses_to_start() {
    let loaded = SHORT.loaded();
    let mut truth = Truth::realistic(24, RATE_HZ);
    truth.noise.zero_in_nm = 0.8; // limit 0.5 N·m
    let mut b = Bench::with_truth(&loaded, truth);
    b.start();
    b.run_until(20.0, |b| b.finished);
    let events = b.events();
    let tare = events
        .iter()
        .find_map(|(_, e)| match e {
            RigEvent::Tare {
                torque_in_zero_nm, ..
            } => Some(*torque_in_zero_nm),
            _ => None,
        })
        .expect("the tare is taken and recorded");
    assert!((tare - 0.8).abs() < 0.01, "{tare}");
    assert!(
        events.iter().any(|(_, e)| matches!(
            e,
            RigEvent::Abort {
                cause: AbortCause::ZeroOutOfLimit,
                ..
            }
        )),
        "{events:?}"
    );
    assert!(
        !events
            .iter()
            .any(|(_, e)| matches!(e, RigEvent::RunStart { .. } | RigEvent::Prompt { .. }))
    );
    // The drive was never commanded to move.
    assert!(b.drive_commands().iter().all(|c| c.1 == 0.0));
}

/// The short plan with a chain-off sweep over four speeds, 3 s holds.
fn sweep_config() -> LoadedConfig {
    SHORT.config(|c| {
        c.calibration.speeds_rpm = vec![50.0, 126.7, 203.3, 280.0];
        c.calibration.hold_s = 3.0;
    })
}

#[test]
fn the_calibration_plan_sweeps_the_input_shaft_and_calibrate_recovers_its_drag_law() {
    let loaded = sweep_config();
    let mut truth = Truth::realistic(61, RATE_HZ);
    truth.chain_off = true;
    let mut b = Bench::with_truth(&loaded, truth.clone());
    b.run_until(1.0, |b| b.now() > b.rig.truth().start_ns + 300_000_000);
    b.command(Command::StartCalibration {
        recording: "sweep.mcap".into(),
    })
    .unwrap();
    assert_eq!(b.seq.status().plan, "calibration");
    assert_eq!(b.seq.status().runs_total, 7, "4 speeds up, 3 down");
    b.run_until(300.0, |b| b.finished);
    let events = b.events();
    assert!(
        events.iter().any(|(_, e)| matches!(e,
            RigEvent::Prompt { message } if message == chainrig::core::sequencer::CHAIN_OFF_PROMPT)),
        "{events:?}"
    );
    assert!(
        events
            .iter()
            .any(|(_, e)| matches!(e, RigEvent::PlanEnd { completed: true })),
        "{events:?}"
    );
    let held: Vec<f64> = events
        .iter()
        .filter_map(|(_, e)| match e {
            RigEvent::RunStart { condition, .. } => {
                assert_eq!(condition.torque_nm, 0.0);
                Some(condition.speed_rpm)
            }
            _ => None,
        })
        .collect();
    assert_eq!(held, [50.0, 126.7, 203.3, 280.0, 203.3, 126.7, 50.0]);
    // The bearings alone: the brake is never enabled.
    assert!(b.brake_commands().iter().all(|&(_, t, on)| !on && t == 0.0));
    // Each hold is steady at its speed before it is recorded.
    let runs = b.runs();
    assert_eq!(runs.len(), 7);
    for (r, want) in runs.iter().zip(&held) {
        assert!(
            (r.speed_in_rpm - want).abs() < 0.5,
            "{} rpm held for {want}",
            r.speed_in_rpm
        );
        assert!(r.speed_out_rpm.abs() < 0.1, "output shaft turned");
    }

    let dir = scratch("sequencer-calibration");
    let path = dir.join("sweep.mcap");
    record_outputs(&loaded, &b.recorded, &path);
    let out_pts = bench_points(&truth.bearing_out, &[50.0, 165.0, 280.0]);
    let cal = chainrig::io::calibration::from_recording(
        &path,
        None,
        &chainrig::core::calibration::CalibrateOptions {
            form: chainrig::math::bearing_fit::FitForm::Polynomial,
            order: 1,
            input_csv: None,
            output_csv: Some(("bench.csv".into(), out_pts)),
        },
    )
    .unwrap();
    assert_eq!(cal.rig, "reference-rig");
    assert_eq!(cal.input.points.len(), 7);
    let f = &cal.input;
    assert_fit_recovers(f, &truth.bearing_in, 3.0, "daemon sweep, input");
}

#[test]
fn a_calibration_with_the_chain_still_on_stops_the_rig() {
    let loaded = sweep_config();
    let mut b = Bench::new(&loaded, 62);
    b.run_until(1.0, |b| b.now() > b.rig.truth().start_ns + 300_000_000);
    b.command(Command::StartCalibration {
        recording: "sweep.mcap".into(),
    })
    .unwrap();
    b.run_until(60.0, |b| b.finished);
    let abort = b
        .events()
        .into_iter()
        .find_map(|(_, e)| match e {
            RigEvent::Abort { cause, message } => Some((cause, message)),
            _ => None,
        })
        .expect("the plan aborts");
    assert_eq!(abort.0, AbortCause::SpeedRatio);
    assert!(abort.1.contains("is the chain still on?"), "{}", abort.1);
    // Caught while ramping to the first speed, before anything was held.
    assert!(b.runs().is_empty(), "{:?}", b.runs());
    assert!(!b.drive_commands().last().unwrap().2);
}

/// chainrig itself stops for 1.2 s in a run (SIGSTOP, SIGCONT) while the
/// rig runs on, and resumes as the daemon's loop does: the overdue deadline
/// first, then the backlog in batches. One command-gap abort names the
/// stall's length, no cause is raised twice, the commands come again at
/// once and then every period, and the plan ends with the rig safe.
fn stall_leaves_chainrig_in_control(loaded: &LoadedConfig, command_id: u32, what: &str) {
    const STALL_MS: u64 = 1200;
    let mut s = support::stand::Stand::new(loaded, Truth::realistic(7, RATE_HZ));
    s.start();
    s.run_until(60.0, |s| s.seq.state_name() == "run");
    let t = s.now() + 500_000_000;
    s.run_until(5.0, |s| s.now() >= t);
    let last_before = s
        .sent()
        .filter(|f| f.id == command_id)
        .last()
        .unwrap()
        .timestamp_ns;
    let resumed = s.stall(STALL_MS);
    s.run_until(30.0, |s| s.finished);
    // And on, idle: the commands (disabled) never stop.
    let t_end = s.now() + 1_000_000_000;
    s.run_until(2.0, |s| s.now() >= t_end);
    let events = s.events();
    let gaps: Vec<&String> = events
        .iter()
        .filter_map(|(_, e)| match e {
            RigEvent::Abort {
                cause: AbortCause::CommandGap,
                message,
            } => Some(message),
            _ => None,
        })
        .collect();
    assert_eq!(gaps.len(), 1, "{what}: one command-gap abort: {events:?}");
    // "no command sent for 1215 ms (limit …)": the stall's own length.
    let said_ms: f64 = gaps[0]
        .strip_prefix("no command sent for ")
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{what}: {}", gaps[0]));
    let gap_ms = (resumed - last_before) as f64 * 1e-6;
    assert!(
        (said_ms - gap_ms).abs() <= 1.0 && gap_ms >= STALL_MS as f64,
        "{what}: the abort says {said_ms} ms, the commands stopped for {gap_ms:.1} ms"
    );
    let mut faults: Vec<&str> = events
        .iter()
        .filter_map(|(_, e)| match e {
            RigEvent::Fault { source, .. } => Some(source.as_str()),
            _ => None,
        })
        .collect();
    let n = faults.len();
    faults.sort();
    faults.dedup();
    assert_eq!(faults.len(), n, "{what}: a cause raised twice: {events:?}");
    // The commands: the first at the moment the loop runs again, then at
    // the 50 Hz period to the end (the stand ticks once per rig step, so a
    // tick comes up to one step late).
    let after: Vec<u64> = s
        .sent()
        .filter(|f| f.id == command_id && f.timestamp_ns >= resumed)
        .map(|f| f.timestamp_ns)
        .collect();
    assert_eq!(
        after[0], resumed,
        "{what}: no command when the loop resumed"
    );
    let worst_ms = after
        .windows(2)
        .map(|w| (w[1] - w[0]) as f64 * 1e-6)
        .fold(0.0, f64::max);
    let limit_ms = 1e3 / loaded.config.safety.command_rate_hz + 1e3 / RATE_HZ;
    assert!(
        worst_ms <= limit_ms + 1e-6,
        "{what}: commands {worst_ms:.1} ms apart after the stall (limit {limit_ms:.1} ms)"
    );
    let span_s = (after.last().unwrap() - after[0]) as f64 * 1e-9;
    assert!(
        after.len() as f64 >= span_s * loaded.config.safety.command_rate_hz * 0.75,
        "{what}: {} commands in {span_s:.2} s after the stall",
        after.len()
    );
    assert!(events.iter().any(|(_, e)| *e == RigEvent::SafeState));
    assert!(matches!(
        events.last().unwrap().1,
        RigEvent::PlanEnd { completed: false }
    ));
    eprintln!(
        "{what}: stalled {gap_ms:.0} ms; {} commands after it, at most {worst_ms:.1} ms apart; faults {faults:?}",
        after.len()
    );
}

#[test]
fn a_stall_of_its_own_leaves_chainrig_in_control_on_the_reference_rig() {
    let loaded = SHORT.loaded();
    stall_leaves_chainrig_in_control(&loaded, 0x201, "reference rig");
}

#[test]
fn a_stall_of_its_own_leaves_chainrig_in_control_on_the_canopen_rig() {
    let loaded = SHORT.canopen(|_| {});
    stall_leaves_chainrig_in_control(&loaded, 0x205, "CANopen rig");
    // Only once the drive and brake show no power does the master stop
    // them: a drive that leaves Operational while enabled faults.
    let mut s = support::stand::Stand::new(&loaded, Truth::realistic(8, RATE_HZ));
    s.start();
    s.run_until(120.0, |s| s.finished);
    let nmt_stop = s
        .sent()
        .find(|f| f.id == 0 && f.data[0] == 0x02)
        .expect("NMT stop at the plan's end")
        .timestamp_ns;
    let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name).unwrap();
    for (msg, id) in [("DriveTpdo1", 0x185), ("BrakeTpdo1", 0x186)] {
        let sw = table.signal(msg, "Statusword").unwrap();
        let last = s
            .received()
            .filter(|f| f.id == id && f.timestamp_ns <= nmt_stop)
            .last()
            .unwrap_or_else(|| panic!("no {msg} before the NMT stop"));
        let state = chainrig::core::canopen::cia402::State402::from_statusword(
            table.decode_bits(sw, &last.data) as u16,
        );
        assert!(
            !matches!(
                state,
                chainrig::core::canopen::cia402::State402::OperationEnabled
                    | chainrig::core::canopen::cia402::State402::SwitchedOn
                    | chainrig::core::canopen::cia402::State402::QuickStopActive
            ),
            "{msg}: {} when the node was stopped",
            state.name()
        );
    }
    let events = s.events();
    assert!(
        !events
            .iter()
            .any(|(_, e)| matches!(e, RigEvent::Fault { source, .. } if source == "canopen")),
        "a normal end raises no CANopen fault: {events:?}"
    );
}
