//! The loop itself: what woke it, in the biased select's order (signals,
//! the control deadline, the API, recorder notices, housekeeping, then
//! frames in batches of [`FRAME_BATCH`]), one step a turn, the clock
//! checked after a batch, and the end once the rig is safe. Apart from the
//! steps' handling, which lives with each concern.

use tokio::sync::mpsc;

use crate::daemon::api::ApiRequest;
use crate::daemon::control::deadline::Deadline;
use crate::daemon::control::frames::{Bus, FRAME_BATCH, Reads};
use crate::daemon::control::housekeeping::HouseTimer;
use crate::daemon::control::signals::Signals;
use crate::daemon::control::state::Loop;
use crate::daemon::error::DaemonError;
use crate::daemon::log::log;
use crate::daemon::recorder::RecNotice;
use crate::io::bus::recv_batch;
use crate::io::can;
use crate::math::units::NS_PER_MS;

/// What woke the loop.
enum Woke {
    Frames(std::io::Result<()>),
    Notice(RecNotice),
    Signal(&'static str),
    Api(ApiRequest),
    Control,
    Housekeeping,
}

/// Runs the loop until the rig is safe and a signal, `exit_after_plan` or a
/// recorder given up on ends it.
pub(in crate::daemon) async fn main_loop(
    lp: &mut Loop,
    bus: &mut Bus,
    mut api_rx: mpsc::Receiver<ApiRequest>,
    mut note_rx: mpsc::UnboundedReceiver<RecNotice>,
    exit_after_plan: bool,
) -> Result<(), DaemonError> {
    let mut signals = Signals::listen()?;
    if let Some(n) = &lp.notifier {
        n.send("READY=1");
    }
    let mut house = HouseTimer::start();
    let control = tokio::time::sleep_until(tokio::time::Instant::now());
    tokio::pin!(control);
    let mut deadline = Deadline::unarmed();
    let mut reads = Reads::new();
    lp.process(bus);
    loop {
        deadline.arm(lp.seq.poll_timeout(), control.as_mut());
        let woke = tokio::select! {
            biased;
            _ = signals.term.recv() => Woke::Signal("SIGTERM"),
            _ = signals.int.recv() => Woke::Signal("SIGINT"),
            _ = signals.hup.recv() => Woke::Signal("SIGHUP"),
            _ = signals.quit.recv() => Woke::Signal("SIGQUIT"),
            () = &mut control => Woke::Control,
            Some(req) = api_rx.recv() => Woke::Api(req),
            Some(n) = note_rx.recv() => Woke::Notice(n),
            _ = house.interval.tick() => Woke::Housekeeping,
            r = recv_batch(bus, &mut reads.frames, FRAME_BATCH) => Woke::Frames(r),
        };
        let woke_at = std::time::Instant::now();
        let took_frames = matches!(woke, Woke::Frames(Ok(())));
        let what = lp
            .serve(woke, bus, &mut reads, &mut deadline, &mut house)
            .await;
        lp.process(bus);
        lp.timing.busy(what, woke_at.elapsed());
        if took_frames {
            lp.after_batch(bus, &mut deadline, &mut house);
        }
        if lp.seq.is_idle()
            && let Some(end) = lp.end(exit_after_plan)
        {
            return end;
        }
    }
}

impl Loop {
    /// What woke the loop, handled; what it was, for the timing account.
    async fn serve(
        &mut self,
        woke: Woke,
        bus: &mut Bus,
        reads: &mut Reads,
        deadline: &mut Deadline,
        house: &mut HouseTimer,
    ) -> &'static str {
        match woke {
            Woke::Frames(Ok(())) => {
                self.on_batch(bus, reads);
                "received frames"
            }
            Woke::Frames(Err(e)) => {
                self.on_read_error(e, reads).await;
                "a read error"
            }
            Woke::Notice(n) => {
                self.on_notice(n);
                "a recorder notice"
            }
            Woke::Signal(name) => {
                self.shutdown(name);
                "a signal"
            }
            Woke::Api(req) => {
                let r = self.command(req.command);
                let _ = req.reply.send(r);
                "an API command"
            }
            Woke::Control => {
                self.on_deadline(deadline);
                "the control deadline"
            }
            Woke::Housekeeping => {
                house.next_ns = can::now_ns() + 100 * NS_PER_MS as u64;
                house.count += 1;
                self.housekeeping(house.count);
                "housekeeping"
            }
        }
    }

    /// After a batch of frames: the deadline and housekeeping, if the clock
    /// says they are due.
    fn after_batch(&mut self, bus: &mut Bus, deadline: &mut Deadline, house: &mut HouseTimer) {
        // Tokio fires its timers only between polls: after a batch the
        // clock says whether the deadline or housekeeping is due,
        // whatever the timer has yet to notice.
        let now = can::now_ns();
        if deadline.is_due(now) {
            let t = std::time::Instant::now();
            self.on_deadline(deadline);
            self.process(bus);
            self.timing.busy("the control deadline", t.elapsed());
        }
        if now >= house.next_ns {
            let t = std::time::Instant::now();
            house.interval.reset();
            house.next_ns = now + 100 * NS_PER_MS as u64;
            house.count += 1;
            self.housekeeping(house.count);
            self.process(bus);
            self.timing.busy("housekeeping", t.elapsed());
        }
    }

    /// The sequencer idle: the loop's end, if the recorder was given up on,
    /// a signal asked for it or (`exit_after_plan`) a plan has finished.
    fn end(&mut self, exit_after_plan: bool) -> Option<Result<(), DaemonError>> {
        let timing = || serde_json::to_string(&self.timing.status()).unwrap_or_default();
        if let Some(why) = self.recorder_given_up.clone() {
            log!("chainrig: control timing since the start: {}", timing());
            self.refresh_shared();
            log!("chainrig: rig safe, exiting: {why}");
            return Some(Err(DaemonError::RecorderDead(why)));
        }
        if self.shutting_down || (exit_after_plan && self.plans_finished > 0) {
            log!("chainrig: control timing since the start: {}", timing());
            self.refresh_shared();
            log!("chainrig: rig safe, exiting");
            return Some(Ok(()));
        }
        None
    }
}
