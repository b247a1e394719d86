//! The virtual rig as a recorder: it runs a plan, feeds every frame and
//! event to a measurement session exactly as the daemon does, and records
//! frames, events, live results and signals to MCAP — or keeps it all in
//! memory for tests.

use std::collections::BTreeMap;
use std::path::Path;

use crate::config::{BEARINGS_FORMAT, BearingCalibration, LoadedConfig};
use crate::core::campaign::CampaignReport;
use crate::core::dbc::DecodeTable;
use crate::core::events::TimedEvent;
use crate::core::pipeline::{Output, SegmentMode};
use crate::core::session::{Session, SessionError};
use crate::io::mcap::attachments::{RECORDING_METADATA, recording_metadata, write_attachments};
use crate::io::mcap::layout::{EVENTS_TOPIC, RESULTS_TOPIC, SIGNALS_TOPIC};
use crate::io::mcap::{RecordError, RecordingWriter, WriterOptions};
use crate::math::bearing_fit::{BearingFit, FitForm};
use crate::sim::rig::{SimError, SimItem, Truth, TruthReport, VirtualRig};

/// The metadata record that holds the virtual rig's ground truth.
pub const TRUTH_METADATA: &str = "chainrig.sim.truth";

/// Why a simulation could not run or be recorded.
#[derive(Debug, thiserror::Error)]
pub enum SimulateError {
    /// The session could not be built from the config.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// The virtual rig could not be built or stepped.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The recording could not be written.
    #[error(transparent)]
    Record(#[from] RecordError),
    /// The DBC could not be loaded.
    #[error(transparent)]
    Dbc(#[from] crate::core::dbc::DbcLoadError),
}

/// Receives every item the virtual rig emits, with what the session made of it.
type EmitFn<'a> = dyn FnMut(&SimItem, &[Output]) -> Result<(), SimulateError> + 'a;

/// What the virtual rig runs.
#[derive(Debug, Clone, PartialEq)]
pub enum Schedule {
    /// The config's test plan.
    Plan,
    /// The bearing-calibration sweep with the chain off.
    CalibrationSweep {
        /// Input shaft speeds held, rpm (swept up, then down).
        speeds_rpm: Vec<f64>,
        /// How long each speed is recorded once steady, s.
        hold_s: f64,
    },
}

/// Run the plan on the virtual rig, feeding `sink` with every item and
/// every output of the live session.
fn run(
    loaded: &LoadedConfig,
    truth: Truth,
    schedule: &Schedule,
    mode: SegmentMode,
    emit_signals: bool,
    sink: &mut EmitFn,
) -> Result<(CampaignReport, TruthReport), SimulateError> {
    let table = DecodeTable::from_dbc_str(&loaded.dbc_text, &loaded.dbc_name)?;
    let mut rig = match schedule {
        Schedule::Plan => VirtualRig::new(&loaded.config, table, truth)?,
        Schedule::CalibrationSweep { speeds_rpm, hold_s } => {
            VirtualRig::calibration_sweep(&loaded.config, table, truth, speeds_rpm, *hold_s)?
        }
    };
    let mut session = Session::new(loaded, mode, emit_signals)?;
    let mut items = Vec::with_capacity(16);
    let mut outs = Vec::with_capacity(16);
    loop {
        items.clear();
        let more = rig.step(&mut items)?;
        for item in &items {
            match item {
                SimItem::Frame(dir, f) => session.handle_frame(*dir, f),
                SimItem::Event(t, e) => session.handle_event(*t, e),
            }
            outs.clear();
            outs.extend(std::iter::from_fn(|| session.poll_output()));
            sink(item, &outs)?;
        }
        if !more {
            break;
        }
    }
    let mut report = session.finish();
    report.config = Some(loaded.source.clone());
    Ok((report, rig.report().clone()))
}

/// Simulate a campaign in memory: the session's report and the ground truth.
pub fn simulate_in_memory(
    loaded: &LoadedConfig,
    truth: Truth,
    mode: SegmentMode,
    mut on_item: impl FnMut(&SimItem),
) -> Result<(CampaignReport, TruthReport), SimulateError> {
    run(
        loaded,
        truth,
        &Schedule::Plan,
        mode,
        false,
        &mut |item, _| {
            on_item(item);
            Ok(())
        },
    )
}

/// Simulate a campaign into an MCAP recording, with the config, DBC and
/// calibration attached and the truth as metadata.
pub fn simulate_to_mcap(
    loaded: &LoadedConfig,
    truth: Truth,
    path: &Path,
    opts: WriterOptions,
    command_line: &str,
) -> Result<(CampaignReport, TruthReport), SimulateError> {
    record_to_mcap(loaded, truth, &Schedule::Plan, path, opts, command_line)
}

/// Any schedule of the virtual rig into an MCAP recording.
pub fn record_to_mcap(
    loaded: &LoadedConfig,
    truth: Truth,
    schedule: &Schedule,
    path: &Path,
    opts: WriterOptions,
    command_line: &str,
) -> Result<(CampaignReport, TruthReport), SimulateError> {
    let mut w = RecordingWriter::create(path, opts)?;
    let iface = loaded.config.can.interfaces[0].clone();
    let t0 = truth.start_ns;
    write_attachments(&mut w, loaded, t0)?;
    let truth_json = serde_json::to_string(&truth).expect("truth serialises");
    let mut json = Vec::with_capacity(512);
    let (report, truth_report) = run(
        loaded,
        truth,
        schedule,
        SegmentMode::Auto,
        true,
        &mut |item, out| {
            match item {
                SimItem::Frame(dir, f) => w.write_frame(&iface, *dir, f)?,
                SimItem::Event(t, e) => {
                    json.clear();
                    serde_json::to_writer(
                        &mut json,
                        &TimedEvent {
                            t_ns: *t,
                            event: e.clone(),
                        },
                    )
                    .expect("events serialise");
                    w.write_json(EVENTS_TOPIC, *t, &json)?;
                }
            }
            let t = match item {
                SimItem::Frame(_, f) => f.timestamp_ns,
                SimItem::Event(t, _) => *t,
            };
            for o in out {
                json.clear();
                match o {
                    Output::Run(r) => {
                        serde_json::to_writer(&mut json, r).expect("results serialise");
                        w.write_json(RESULTS_TOPIC, t, &json)?;
                    }
                    Output::Signal(s) => {
                        serde_json::to_writer(&mut json, s).expect("signals serialise");
                        w.write_json(SIGNALS_TOPIC, t, &json)?;
                    }
                }
            }
            Ok(())
        },
    )?;
    let mut meta = BTreeMap::new();
    meta.insert("truth".to_string(), truth_json);
    meta.insert(
        "report".to_string(),
        serde_json::to_string(&truth_report).expect("truth report serialises"),
    );
    w.write_metadata(TRUTH_METADATA, meta)?;
    w.write_metadata(
        RECORDING_METADATA,
        recording_metadata("virtual rig (chainrig simulate)", command_line),
    )?;
    w.finish()?;
    Ok((report, truth_report))
}

/// A bearing calibration as a chain-off sweep on the virtual rig would give
/// it: the truth's drag law measured at `speeds_rpm` (up and down) with
/// `sd_nm` of noise on each averaged point, then fitted.
pub fn simulated_calibration(
    truth: &Truth,
    rig: &str,
    speeds_rpm: &[f64],
    sd_nm: f64,
) -> BearingCalibration {
    use rand::SeedableRng;
    use rand_distr::{Distribution, StandardNormal};
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(truth.seed ^ 0xbea7_1265);
    let mut sweep = |law: &crate::sim::rig::DragLaw| {
        let points: Vec<(f64, f64, f64)> = speeds_rpm
            .iter()
            .chain(speeds_rpm.iter().rev())
            .map(|&rpm| {
                let e: f64 = StandardNormal.sample(&mut rng);
                (
                    rpm,
                    law.torque_nm(crate::math::units::rpm_to_rad_s(rpm)) + sd_nm * e,
                    1.0,
                )
            })
            .collect();
        BearingFit::fit(&points, FitForm::Polynomial, 1).expect("a sweep over distinct speeds fits")
    };
    BearingCalibration {
        format: BEARINGS_FORMAT.to_string(),
        rig: rig.to_string(),
        date: "2026-12-01".to_string(),
        source: format!("virtual rig chain-off sweep, seed {}", truth.seed),
        source_sha256: String::new(),
        input: sweep(&truth.bearing_in),
        output: sweep(&truth.bearing_out),
    }
}
