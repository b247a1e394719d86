//! Operator commands from the API (start, pause, resume, abort, confirm):
//! refused while the recorder is stalled, a free recording name picked for
//! a start, then handed to the sequencer. Apart because it is the only way
//! in for the operator, HTTP and `--start` alike.

use crate::core::sequencer::Command;
use crate::daemon::api::ApiCommand;
use crate::daemon::control::state::Loop;
use crate::io::can;
use crate::math::dates::utc_stamp;

impl Loop {
    fn new_recording_name(&mut self, t_ns: u64, suffix: &str) -> String {
        let base = format!(
            "{}-{}{suffix}",
            self.loaded.config.rig.name,
            utc_stamp(t_ns)
        );
        let mut name = format!("{base}.mcap");
        let mut n = 2;
        // The recorder creates it with O_EXCL, so a recording is never
        // overwritten; this only picks a free name.
        while self.used_names.contains(&name) || self.data_dir.join(&name).exists() {
            name = format!("{base}-{n}.mcap");
            n += 1;
        }
        self.used_names.insert(name.clone());
        name
    }

    pub(in crate::daemon) fn command(&mut self, cmd: ApiCommand) -> Result<String, String> {
        let now = can::now_ns();
        let c = match cmd {
            ApiCommand::Start | ApiCommand::StartCalibration => {
                let stalled = self.recorder.stalled_for();
                if stalled >= self.stall_limit {
                    return Err(format!(
                        "the recorder is {} messages behind: the disk has taken nothing for {} ms; start again once it has caught up (see recorder in /status)",
                        self.recorder.stats().queued,
                        stalled.as_millis()
                    ));
                }
                if cmd == ApiCommand::Start {
                    Command::Start {
                        recording: self.new_recording_name(now, ""),
                    }
                } else {
                    Command::StartCalibration {
                        recording: self.new_recording_name(now, "-bearing-sweep"),
                    }
                }
            }
            ApiCommand::Pause => Command::Pause,
            ApiCommand::Resume => Command::Resume,
            ApiCommand::Abort => Command::Abort,
            ApiCommand::Confirm => Command::Confirm,
        };
        self.seq.handle_command(now, c).map_err(|e| e.to_string())?;
        Ok(self.seq.state_name().to_string())
    }
}
