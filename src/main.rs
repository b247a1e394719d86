//! The `chainrig` command line: the front doors to one measurement core.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};

use chainrig::compare::{CompareOptions, compare};
use chainrig::config::{LoadedConfig, load_calibration_file};
use chainrig::fit::{FitOptions, FitParameter, FitResult, fit_reports};
use chainrig::grid::{GridSpec, parse_axis};
use chainrig::inputs::{LoadedCampaign, load_campaign};
use chainrig::model::{EfficiencyMap, EfficiencyModel, ModelOptions, Preset, ZhangTak};
use chainrig::pipeline::SegmentMode;
use chainrig::record::{Compression, WriterOptions};
use chainrig::replay::{ReplayOptions, replay_file};
use chainrig::report::{CampaignInput, ReportOptions, fmt_sig};
use chainrig::sim::Truth;
use chainrig::simulate::simulated_calibration;

#[derive(Parser)]
#[command(
    name = "chainrig",
    version,
    about = "Roller-chain efficiency rig: acquisition, replay, comparison"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum Segment {
    Auto,
    Events,
    SteadyState,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
enum NoiseLevel {
    Realistic,
    None,
}

#[derive(Clone, Copy, ValueEnum)]
enum Codec {
    Zstd,
    Lz4,
    None,
}

#[derive(Subcommand)]
enum Command {
    /// Replay a recording into per-run and per-condition results.
    Replay {
        /// MCAP recording (ours, or any ROS 2 can_msgs/msg/Frame producer's).
        file: PathBuf,
        /// Rig config; default: the one attached to the recording.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Bearing calibration to apply instead of the one in force.
        #[arg(long)]
        bearings: Option<PathBuf>,
        /// Where to write results.json, runs.csv, conditions.csv, series.csv.
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long, value_enum, default_value = "auto")]
        segment: Segment,
        /// Threads for chunk decompression (results do not depend on it).
        #[arg(long)]
        threads: Option<usize>,
        /// No progress bar and no table.
        #[arg(long)]
        quiet: bool,
    },
    /// Make a bearing-loss calibration from a chain-off sweep recording
    /// and/or CSV points (`speed_rpm,drag_nm[,sd_nm]`).
    Calibrate {
        /// The sweep recording (`chainrig simulate --calibration-sweep`, or the daemon's).
        recording: Option<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        /// Points for the input shaft instead of the recording's.
        #[arg(long)]
        input_csv: Option<PathBuf>,
        /// Points for the output shaft (it does not turn with the chain off).
        #[arg(long)]
        output_csv: Option<PathBuf>,
        /// Polynomial order (1 or 2).
        #[arg(long, default_value_t = 1)]
        order: usize,
        /// Fit c0·sign(ω) + c1·ω instead of a polynomial.
        #[arg(long)]
        coulomb_viscous: bool,
        /// With CSV points only: the rig's name and the date of the measurement.
        #[arg(long)]
        rig: Option<String>,
        #[arg(long)]
        date: Option<String>,
    },
    /// Rewrite a damaged recording into a valid, indexed MCAP file.
    Recover { input: PathBuf, output: PathBuf },
    /// Turn a can-utils `candump -l` log into a chainrig recording.
    Import {
        log: PathBuf,
        #[arg(long, default_value = "rig-configs/reference-rig.toml")]
        config: PathBuf,
        #[arg(long)]
        out: PathBuf,
    },
    /// Write a recording's frames as a can-utils `candump -l` log.
    Export {
        file: PathBuf,
        #[arg(long)]
        candump: PathBuf,
    },
    /// Run the test plan on the virtual rig and record it to MCAP.
    Simulate {
        #[arg(long, default_value = "rig-configs/reference-rig.toml")]
        config: PathBuf,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, value_enum, default_value = "realistic")]
        noise: NoiseLevel,
        /// Transducer frame rate (overrides can.transducer_rate_hz).
        #[arg(long)]
        rate_hz: Option<f64>,
        #[arg(long, value_delimiter = ',')]
        speeds: Option<Vec<f64>>,
        #[arg(long, value_delimiter = ',')]
        torques: Option<Vec<f64>>,
        #[arg(long, value_delimiter = ',')]
        offsets: Option<Vec<f64>>,
        #[arg(long)]
        repeats: Option<u32>,
        #[arg(long)]
        run_length_s: Option<f64>,
        /// Set a transducer fault status in the middle of run COND:REPEAT.
        #[arg(long)]
        fault_run: Option<String>,
        #[arg(long, value_enum, default_value = "zstd")]
        compression: Codec,
        #[arg(long, default_value_t = 3)]
        zstd_level: u32,
        /// Also write the virtual rig's simulated chain-off bearing calibration here.
        #[arg(long)]
        write_bearings: Option<PathBuf>,
        /// Run the bearing-calibration sweep with the chain off instead of the
        /// plan: the input shaft at each of these speeds (rpm), up then down.
        #[arg(long, value_delimiter = ',', num_args = 0.., default_missing_value = "50,75.6,101.1,126.7,152.2,177.8,203.3,228.9,254.4,280")]
        calibration_sweep: Option<Vec<f64>>,
        /// Seconds recorded at each speed of the sweep, after settling.
        #[arg(long, default_value_t = 5.0)]
        hold_s: f64,
    },
    /// The rig PC's service: live acquisition over SocketCAN, the test-plan
    /// sequencer, safety, MCAP recording and the HTTP API.
    Daemon {
        #[arg(long)]
        config: PathBuf,
        /// Where recordings go (default: daemon.data_dir of the config).
        #[arg(long)]
        data_dir: Option<PathBuf>,
        /// HTTP address (default: daemon.listen of the config, 127.0.0.1:8080).
        #[arg(long)]
        listen: Option<std::net::SocketAddr>,
        /// CAN interface (default: the config's can.interfaces).
        #[arg(long)]
        iface: Option<String>,
        /// Bearer token file (default: daemon.token_file of the config).
        #[arg(long)]
        token_file: Option<PathBuf>,
        /// Start the plan at once instead of waiting for POST /plan/start.
        #[arg(long)]
        start: bool,
        /// With --start: the chain-off bearing-calibration plan ([calibration])
        /// instead of the test plan (also POST /plan/calibration/start).
        #[arg(long, requires = "start")]
        calibration: bool,
        /// Confirm operator prompts automatically (unattended virtual-rig runs only).
        #[arg(long)]
        auto_confirm: bool,
        /// Exit once a plan has ended.
        #[arg(long)]
        exit_after_plan: bool,
        /// Drive the in-process virtual rig instead of the CAN interface (demo, dashboard test).
        #[arg(long)]
        virtual_rig: bool,
    },
    /// The virtual rig in real time on a CAN interface: follows DriveCommand
    /// and BrakeCommand, stops on its 200 ms watchdogs, injects faults.
    RigSim {
        #[arg(long)]
        iface: String,
        #[arg(long, default_value = "rig-configs/reference-rig.toml")]
        config: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        #[arg(long, value_enum, default_value = "realistic")]
        noise: NoiseLevel,
        /// Transducer frame rate (default: can.transducer_rate_hz).
        #[arg(long)]
        rate_hz: Option<f64>,
        /// KIND@SECONDS after the drive is first enabled; KIND: sensor,
        /// overload, stale, chain-skip, bus-off, drive-fault, brake-fault, drops.
        #[arg(long)]
        fault: Vec<String>,
        /// Lateral offset the rig is set to (moved by hand on a real rig).
        #[arg(long, default_value_t = 0.0)]
        offset_deg: f64,
        /// Stop after this many seconds.
        #[arg(long)]
        duration_s: Option<f64>,
        /// The chain is off: the output shaft stands still and the input
        /// transducer reads the bearings' drag alone (calibration plan).
        #[arg(long)]
        chain_off: bool,
    },
    /// Model predictions over a grid (default: the paper's grid).
    Model {
        #[arg(long, default_value = "rig-configs/reference-rig.toml")]
        config: PathBuf,
        #[command(flatten)]
        reading: Reading,
        /// Input speeds: a list (40,60,80) or start:stop:step [default: 40:80:10].
        #[arg(long)]
        speeds: Option<String>,
        /// Output torques, or input torques with --tension-from input [default: 5:9:1].
        #[arg(long)]
        torques: Option<String>,
        /// Lateral offset angles in degrees [default: 0,1,2,3].
        #[arg(long)]
        offsets: Option<String>,
        /// D_chain values in N·s/m [default: 40,60,80].
        #[arg(long)]
        damping: Option<String>,
        /// μ1 (pin–bush) instead of the config's.
        #[arg(long)]
        mu1: Option<f64>,
        /// μ2 (bush–roller) instead of the config's.
        #[arg(long)]
        mu2: Option<f64>,
        /// Use an efficiency map (CSV: speed_rpm,torque_nm,efficiency_percent)
        /// instead of Zhang–Tak.
        #[arg(long)]
        map: Option<PathBuf>,
        /// Write the grid here: .csv or .json.
        #[arg(long)]
        out: Option<PathBuf>,
        /// No table on stdout.
        #[arg(long)]
        quiet: bool,
    },
    /// Compare campaigns with the model: report.html, report.md, comparison.csv.
    Report {
        /// results.json files (from `replay --out`) or .mcap recordings.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        /// Rig config: geometry for results.json inputs; for recordings it
        /// replaces the attached one, as in `replay --config`.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Campaign names in plots and tables, one per input.
        #[arg(long, value_delimiter = ',')]
        labels: Option<Vec<String>>,
        /// Model preset instead of the config's.
        #[arg(long)]
        preset: Option<String>,
        /// Also fit the model to each campaign and draw the fitted model.
        #[arg(long)]
        fit: bool,
        /// Parameters to fit with --fit.
        #[arg(long, value_delimiter = ',', default_value = "mu,damping")]
        free: Vec<String>,
        /// Offset to assume for conditions whose recording does not know it.
        #[arg(long)]
        offset_deg: Option<f64>,
        #[arg(long)]
        threads: Option<usize>,
    },
    /// Least-squares fit of μ and D_chain to measured conditions (pooled).
    Fit {
        /// results.json files or .mcap recordings of one chain.
        #[arg(required = true)]
        inputs: Vec<PathBuf>,
        /// Rig config (geometry, model reading); default: the recordings' own.
        #[arg(long)]
        config: Option<PathBuf>,
        #[arg(long)]
        preset: Option<String>,
        /// Parameters to fit: mu (μ1 = μ2), mu1, mu2, damping.
        #[arg(long, value_delimiter = ',', default_value = "mu,damping")]
        free: Vec<String>,
        /// Write the fit as JSON here.
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long)]
        offset_deg: Option<f64>,
        #[arg(long)]
        threads: Option<usize>,
    },
}

/// The reading of the Zhang–Tak model, overriding the config's [model].
#[derive(clap::Args)]
struct Reading {
    /// zhang-tak-2020 | literal-si | per-revolution
    #[arg(long)]
    preset: Option<String>,
    /// sqrt | square
    #[arg(long)]
    contact_factor: Option<String>,
    /// alpha_m | two_pi_over_n
    #[arg(long)]
    theta_from: Option<String>,
    /// max_pressure_angle | a pressure angle in degrees
    #[arg(long)]
    beta: Option<String>,
    /// output | input
    #[arg(long)]
    tension_from: Option<String>,
}

/// A config-file enum from a command-line string, with the option named.
fn parse_enum<T: serde::de::DeserializeOwned>(
    value: &str,
    option: &str,
    expected: &str,
) -> Result<T> {
    use serde::de::IntoDeserializer;
    let de: serde::de::value::StrDeserializer<'_, serde::de::value::Error> =
        value.into_deserializer();
    T::deserialize(de)
        .map_err(|_| anyhow::anyhow!("{option}: unknown value '{value}', expected {expected}"))
}

impl Reading {
    fn apply(&self, o: &mut ModelOptions) -> Result<()> {
        if let Some(p) = &self.preset {
            o.preset = p.parse::<Preset>().context("--preset")?;
        }
        if let Some(v) = &self.contact_factor {
            o.contact_factor = parse_enum(v, "--contact-factor", "sqrt or square")?;
        }
        if let Some(v) = &self.theta_from {
            o.theta_from = parse_enum(v, "--theta-from", "alpha_m or two_pi_over_n")?;
        }
        if let Some(v) = &self.beta {
            o.beta = match v.as_str() {
                "max_pressure_angle" => chainrig::model::Beta::MaxPressureAngle,
                d => chainrig::model::Beta::Degrees(d.parse().map_err(|_| {
                    anyhow::anyhow!(
                        "--beta: '{d}' is neither max_pressure_angle nor a number of degrees"
                    )
                })?),
            };
        }
        if let Some(v) = &self.tension_from {
            o.tension_from = parse_enum(v, "--tension-from", "output or input")?;
        }
        Ok(())
    }
}

fn threads(n: Option<usize>) -> usize {
    n.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(4)
    })
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Model {
            config,
            reading,
            speeds,
            torques,
            offsets,
            damping,
            mu1,
            mu2,
            map,
            out,
            quiet,
        } => model_cmd(
            &config,
            &reading,
            [speeds, torques, offsets, damping],
            (mu1, mu2),
            map.as_deref(),
            out.as_deref(),
            quiet,
        ),
        Command::Report {
            inputs,
            out,
            config,
            labels,
            preset,
            fit,
            free,
            offset_deg,
            threads: t,
        } => report_cmd(
            &inputs,
            &out,
            config.as_deref(),
            labels,
            preset.as_deref(),
            fit.then_some(free),
            offset_deg,
            threads(t),
        ),
        Command::Fit {
            inputs,
            config,
            preset,
            free,
            out,
            offset_deg,
            threads: t,
        } => fit_cmd(
            &inputs,
            config.as_deref(),
            preset.as_deref(),
            &free,
            out.as_deref(),
            offset_deg,
            threads(t),
        ),
        Command::Replay {
            file,
            config,
            bearings,
            out,
            segment,
            threads: t,
            quiet,
        } => replay(&file, config, bearings, out, segment, threads(t), quiet),
        Command::Daemon {
            config,
            data_dir,
            listen,
            iface,
            token_file,
            start,
            calibration,
            auto_confirm,
            exit_after_plan,
            virtual_rig,
        } => daemon(chainrig::daemon::DaemonOptions {
            config,
            data_dir,
            listen,
            iface,
            token_file,
            start,
            calibration,
            auto_confirm,
            exit_after_plan,
            virtual_rig,
            command_line: std::env::args().skip(1).collect::<Vec<_>>().join(" "),
        }),
        Command::RigSim {
            iface,
            config,
            seed,
            noise,
            rate_hz,
            fault,
            offset_deg,
            duration_s,
            chain_off,
        } => {
            let mut loaded = LoadedConfig::load(&config)?;
            if let Some(r) = rate_hz {
                loaded.config.can.transducer_rate_hz = r;
            }
            let rate = loaded.config.can.transducer_rate_hz;
            let mut truth = match noise {
                NoiseLevel::Realistic => Truth::realistic(seed, rate),
                NoiseLevel::None => Truth::noise_free(seed, rate),
            };
            truth.chain_off = chain_off;
            let faults = fault
                .iter()
                .map(|f| chainrig::rigsim::parse_fault(f))
                .collect::<Result<Vec<_>, _>>()?;
            chainrig::rigsim::run(
                &loaded,
                chainrig::rigsim::RigSimOptions {
                    iface,
                    truth,
                    faults,
                    offset_deg,
                    duration_s,
                },
            )?;
            Ok(())
        }
        Command::Calibrate {
            recording,
            out,
            input_csv,
            output_csv,
            order,
            coulomb_viscous,
            rig,
            date,
        } => {
            use chainrig::calibrate::{
                CalibrateOptions, from_csv, from_recording, read_points_csv,
            };
            let csv =
                |p: Option<PathBuf>| -> Result<Option<(String, chainrig::calibrate::Points)>> {
                    p.map(|p| {
                        let text = std::fs::read_to_string(&p)
                            .with_context(|| format!("reading {}", p.display()))?;
                        let name = chainrig::config::file_name(&p);
                        Ok((name.clone(), read_points_csv(&text, &name)?))
                    })
                    .transpose()
                };
            let opts = CalibrateOptions {
                form: if coulomb_viscous {
                    chainrig::bearing::FitForm::CoulombViscous
                } else {
                    chainrig::bearing::FitForm::Polynomial
                },
                order,
                input_csv: csv(input_csv)?,
                output_csv: csv(output_csv)?,
            };
            let cal = match recording {
                Some(r) => from_recording(&r, &opts)?,
                None => {
                    let rig = rig.context("--rig: needed when calibrating from CSV alone")?;
                    let date =
                        date.context("--date YYYY-MM-DD: needed when calibrating from CSV alone")?;
                    from_csv(&rig, &date, &opts)?
                }
            };
            let text = cal.to_toml_string();
            // What we write must load: the same checks as any calibration file.
            chainrig::bearing::BearingCalibration::from_toml_str(
                &text,
                &out.display().to_string(),
            )?;
            std::fs::write(&out, text).with_context(|| format!("writing {}", out.display()))?;
            for (shaft, f) in [("input", &cal.input), ("output", &cal.output)] {
                eprintln!(
                    "{shaft}: T_b = {:.5} N·m + {:.3e} N·m/(rad/s)·ω  (u {:.1e}, {:.1e}; residual sd {:.2e} N·m, R² {:.4}, {:.0}–{:.0} rpm, {} points)",
                    f.coefficients[0],
                    f.coefficients[1],
                    f.covariance[0][0].sqrt(),
                    f.covariance[1][1].sqrt(),
                    f.residual_sd_nm,
                    f.r_squared,
                    f.speed_min_rpm,
                    f.speed_max_rpm,
                    f.points.len()
                );
            }
            eprintln!("wrote {}", out.display());
            Ok(())
        }
        Command::Recover { input, output } => {
            let r = chainrig::recover::recover(&input, &output)?;
            if let Some(t) = &r.read.truncated {
                eprintln!("{}: {}", input.display(), t.message);
            }
            for s in &r.read.skipped {
                eprintln!(
                    "{}: skipped at byte {}: {}",
                    input.display(),
                    s.at_byte,
                    s.reason
                );
            }
            eprintln!(
                "wrote {}: {} frames, {} JSON messages, {} attachments, {} metadata{}",
                output.display(),
                r.frames,
                r.json_messages,
                r.attachments,
                r.metadata,
                if r.dropped_other > 0 {
                    format!("; {} messages of unknown schemas dropped", r.dropped_other)
                } else {
                    String::new()
                }
            );
            Ok(())
        }
        Command::Import { log, config, out } => {
            let loaded = LoadedConfig::load(&config)?;
            let n = chainrig::candump::files::import(&log, &loaded, &out)?;
            eprintln!("wrote {}: {n} frames", out.display());
            Ok(())
        }
        Command::Export { file, candump } => {
            let n = chainrig::candump::files::export(&file, &candump)?;
            eprintln!("wrote {}: {n} frames", candump.display());
            Ok(())
        }
        Command::Simulate {
            config,
            out,
            seed,
            noise,
            rate_hz,
            speeds,
            torques,
            offsets,
            repeats,
            run_length_s,
            fault_run,
            compression,
            zstd_level,
            write_bearings,
            calibration_sweep,
            hold_s,
        } => {
            let mut loaded = LoadedConfig::load(&config)?;
            let c = &mut loaded.config;
            let overridden = rate_hz.is_some()
                || speeds.is_some()
                || torques.is_some()
                || offsets.is_some()
                || repeats.is_some()
                || run_length_s.is_some();
            if let Some(r) = rate_hz {
                c.can.transducer_rate_hz = r;
            }
            if let Some(v) = speeds {
                c.plan.speeds_rpm = v;
            }
            if let Some(v) = torques {
                c.plan.torques_nm = v;
            }
            if let Some(v) = offsets {
                c.plan.offsets_deg = v;
            }
            if let Some(v) = repeats {
                c.plan.repeats = v;
            }
            if let Some(v) = run_length_s {
                c.plan.run_length_s = v;
            }
            if overridden {
                // The attached config must be the one the rig really ran.
                loaded.text =
                    toml::to_string(&loaded.config).context("re-serialising the config")?;
                chainrig::config::RigConfig::from_toml_str(&loaded.text, &loaded.source)?;
            }
            let rate = loaded.config.can.transducer_rate_hz;
            let mut truth = match noise {
                NoiseLevel::Realistic => Truth::realistic(seed, rate),
                NoiseLevel::None => Truth::noise_free(seed, rate),
            };
            if let Some(f) = fault_run {
                let (a, b) = f
                    .split_once(':')
                    .context("--fault-run: expected COND:REPEAT, e.g. 3:2")?;
                truth.fault_run = Some((
                    a.parse().context("--fault-run: condition index")?,
                    b.parse().context("--fault-run: repeat index")?,
                ));
            }
            if let Some(p) = write_bearings {
                let speeds: Vec<f64> = (0..10).map(|i| 50.0 + i as f64 * (230.0 / 9.0)).collect();
                let cal = simulated_calibration(&truth, &loaded.config.rig.name, &speeds, 0.0008);
                std::fs::write(&p, cal.to_toml_string())
                    .with_context(|| format!("writing {}", p.display()))?;
                eprintln!("wrote {}", p.display());
            }
            let opts = WriterOptions {
                compression: match compression {
                    Codec::Zstd => Compression::Zstd { level: zstd_level },
                    Codec::Lz4 => Compression::Lz4,
                    Codec::None => Compression::None,
                },
                ..WriterOptions::default()
            };
            let command_line: Vec<String> = std::env::args().skip(1).collect();
            let schedule = match calibration_sweep {
                Some(speeds_rpm) => {
                    chainrig::simulate::Schedule::CalibrationSweep { speeds_rpm, hold_s }
                }
                None => chainrig::simulate::Schedule::Plan,
            };
            let (report, _) = chainrig::simulate::record_to_mcap(
                &loaded,
                truth,
                &schedule,
                &out,
                opts,
                &command_line.join(" "),
            )?;
            eprintln!(
                "wrote {}: {} runs in {} conditions",
                out.display(),
                report.runs.len(),
                report.conditions.len()
            );
            Ok(())
        }
    }
}

fn daemon(opts: chainrig::daemon::DaemonOptions) -> Result<()> {
    chainrig::daemon::run(opts)?;
    Ok(())
}

fn replay(
    file: &Path,
    config: Option<PathBuf>,
    bearings: Option<PathBuf>,
    out: Option<PathBuf>,
    segment: Segment,
    threads: usize,
    quiet: bool,
) -> Result<()> {
    if !file.exists() {
        bail!("{}: no such recording", file.display());
    }
    let config = config.map(|p| LoadedConfig::load(&p)).transpose()?;
    let bearings = bearings
        .map(|p| load_calibration_file(&p, "--bearings"))
        .transpose()?;
    let size = std::fs::metadata(file)?.len();
    let bar = if quiet || size < (64 << 20) {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new_spinner();
        b.set_message(format!("replaying {}", file.display()));
        b
    };
    let mut first: Option<u64> = None;
    let report = replay_file(
        file,
        ReplayOptions {
            config,
            bearings,
            mode: match segment {
                Segment::Auto => SegmentMode::Auto,
                Segment::Events => SegmentMode::Events,
                Segment::SteadyState => SegmentMode::SteadyState,
            },
            threads,
        },
        &mut |t_ns| {
            let t0 = *first.get_or_insert(t_ns);
            bar.set_message(format!(
                "replaying {}: {:.0} s of recording",
                file.display(),
                (t_ns - t0) as f64 * 1e-9
            ));
            bar.tick();
        },
    )?;
    bar.finish_and_clear();
    if !quiet {
        print!("{}", report.table());
        let c = &report.completeness;
        if c.truncated {
            let s = &report.summary;
            let missing = s
                .planned_runs
                .map(|p| {
                    format!(
                        "; {} of {p} planned runs are missing",
                        p.saturating_sub(report.runs.len() as u32)
                    )
                })
                .unwrap_or_default();
            eprintln!(
                "warning: the recording is truncated: data ends at t = {:.3} s{missing} ({})",
                s.last_frame_s.unwrap_or(0.0),
                c.message.as_deref().unwrap_or("")
            );
        }
        for s in &c.chunks_skipped {
            eprintln!("warning: skipped chunk at {s}");
        }
        let f = &report.summary.frames;
        let lost: u64 = f.by_id.values().map(|s| s.lost).sum();
        eprintln!(
            "{} frames, {} lost by counter, {} runs ({} valid), {} conditions, segmentation: {}",
            f.frames,
            lost,
            report.runs.len(),
            report.runs.iter().filter(|r| r.valid).count(),
            report.conditions.len(),
            report
                .summary
                .segmentation
                .map_or("none".into(), |s| format!("{s:?}").to_lowercase())
        );
    }
    if let Some(dir) = out {
        report.write_dir(&dir)?;
        if !quiet {
            eprintln!(
                "wrote {}/{{results.json,runs.csv,conditions.csv,series.csv}}",
                dir.display()
            );
        }
    }
    Ok(())
}

fn model_cmd(
    config: &Path,
    reading: &Reading,
    [speeds, torques, offsets, damping]: [Option<String>; 4],
    (mu1, mu2): (Option<f64>, Option<f64>),
    map: Option<&Path>,
    out: Option<&Path>,
    quiet: bool,
) -> Result<()> {
    let loaded = LoadedConfig::load(config)?;
    let mut options = loaded.config.model;
    reading.apply(&mut options)?;
    let mut geometry = loaded.config.chain.clone();
    if let Some(m) = mu1 {
        geometry.mu1 = m;
    }
    if let Some(m) = mu2 {
        geometry.mu2 = m;
    }
    let paper = GridSpec::paper();
    let axis = |spec: Option<String>, option: &str, default: Vec<f64>| -> Result<Vec<f64>> {
        match spec {
            Some(s) => Ok(parse_axis(&s, option)?),
            None => Ok(default),
        }
    };
    let spec = GridSpec {
        speeds_rpm: axis(speeds, "--speeds", paper.speeds_rpm)?,
        torques_nm: axis(torques, "--torques", paper.torques_nm)?,
        offsets_deg: axis(offsets, "--offsets", paper.offsets_deg)?,
        dampings_ns_per_m: axis(damping, "--damping", paper.dampings_ns_per_m)?,
        torque_is_input: options.tension_from == chainrig::model::TensionFrom::Input,
    };
    let model: Box<dyn EfficiencyModel> = match map {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("{}: cannot read", p.display()))?;
            let name = chainrig::config::file_name(p);
            Box::new(EfficiencyMap::from_csv_str(&text, &name)?)
        }
        None => Box::new(
            ZhangTak::new(geometry, options).with_context(|| format!("{}", config.display()))?,
        ),
    };
    let rows = chainrig::grid::evaluate(model.as_ref(), &spec)?;
    if !quiet {
        println!(
            "model {}{} over {} points",
            model.name(),
            if map.is_none() {
                format!(", preset {}", options.preset)
            } else {
                String::new()
            },
            rows.len()
        );
        print!("{}", chainrig::grid::to_table(&rows));
    }
    if let Some(p) = out {
        let text = match p.extension().and_then(|e| e.to_str()) {
            Some("csv") => chainrig::grid::to_csv(&rows),
            Some("json") => chainrig::grid::to_json(&spec, &rows),
            _ => bail!(
                "--out {}: expected a file ending in .csv or .json",
                p.display()
            ),
        };
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

fn parse_free(free: &[String]) -> Result<Vec<FitParameter>> {
    free.iter()
        .map(|s| s.trim().parse::<FitParameter>().context("--free"))
        .collect()
}

/// Default campaign labels: the file stem, or for `…/NAME/results.json` the
/// directory name; repeats get a suffix.
fn default_labels(inputs: &[PathBuf]) -> Vec<String> {
    let mut labels: Vec<String> = Vec::new();
    for p in inputs {
        let stem = p
            .file_stem()
            .map_or_else(|| "campaign".into(), |s| s.to_string_lossy().into_owned());
        let base = if stem == "results" {
            p.canonicalize()
                .ok()
                .and_then(|c| {
                    c.parent()
                        .and_then(|d| d.file_name())
                        .map(|n| n.to_string_lossy().into_owned())
                })
                .unwrap_or(stem)
        } else {
            stem
        };
        let mut label = base.clone();
        let mut k = 2;
        while labels.contains(&label) {
            label = format!("{base}#{k}");
            k += 1;
        }
        labels.push(label);
    }
    labels
}

fn load_all(
    inputs: &[PathBuf],
    config: Option<&Path>,
    threads: usize,
) -> Result<(Vec<LoadedCampaign>, Option<LoadedConfig>)> {
    let config = config.map(LoadedConfig::load).transpose()?;
    let mut out = Vec::new();
    for p in inputs {
        if !p.exists() {
            bail!("{}: no such file", p.display());
        }
        out.push(load_campaign(p, config.as_ref(), threads)?);
    }
    Ok((out, config))
}

fn model_of(c: &LoadedCampaign, preset: Option<&str>) -> Result<ZhangTak> {
    let Some(cfg) = &c.config else {
        bail!(
            "{}: a results.json carries no chain geometry; pass --config rig.toml",
            c.source
        );
    };
    let mut options = cfg.model;
    if let Some(p) = preset {
        options.preset = p.parse::<Preset>().context("--preset")?;
    }
    ZhangTak::new(cfg.chain.clone(), options).with_context(|| {
        format!(
            "{}: [chain] / [model]",
            c.config_name.as_deref().unwrap_or(&c.source)
        )
    })
}

#[allow(clippy::too_many_arguments)]
fn report_cmd(
    inputs: &[PathBuf],
    out: &Path,
    config: Option<&Path>,
    labels: Option<Vec<String>>,
    preset: Option<&str>,
    fit: Option<Vec<String>>,
    offset_deg: Option<f64>,
    threads: usize,
) -> Result<()> {
    let labels = match labels {
        Some(l) if l.len() != inputs.len() => bail!(
            "--labels: {} labels for {} inputs, expected one per input",
            l.len(),
            inputs.len()
        ),
        Some(l) => l,
        None => default_labels(inputs),
    };
    let free = fit.as_deref().map(parse_free).transpose()?;
    let (loaded, _) = load_all(inputs, config, threads)?;
    let mut campaigns = Vec::new();
    for (c, label) in loaded.into_iter().zip(labels) {
        let model = model_of(&c, preset)?;
        let mut fit_error = None;
        let fit = match &free {
            Some(params) => match fit_reports(
                &model,
                &[&c.results],
                &FitOptions {
                    parameters: params.clone(),
                    assume_offset_deg: offset_deg,
                    ..FitOptions::default()
                },
            ) {
                Ok(f) => Some(f),
                Err(e) => {
                    eprintln!("warning: {label}: no fit drawn: {e}");
                    fit_error = Some(e.to_string());
                    None
                }
            },
            None => None,
        };
        campaigns.push(CampaignInput {
            label,
            source: c.source,
            config_name: c.config_name,
            transducers: c.config.as_ref().map(|x| x.transducers.clone()),
            results: c.results,
            model,
            calibration: c.calibration,
            fit,
            fit_error,
        });
    }
    let report = chainrig::report::build(
        &campaigns,
        &ReportOptions {
            assume_offset_deg: offset_deg,
        },
    )?;
    report.write_dir(out)?;
    eprintln!(
        "wrote {}/{{report.html,report.md,comparison.csv}}: {} campaign(s), {} plots",
        out.display(),
        campaigns.len(),
        report.plot_ids.len()
    );
    Ok(())
}

fn fit_cmd(
    inputs: &[PathBuf],
    config: Option<&Path>,
    preset: Option<&str>,
    free: &[String],
    out: Option<&Path>,
    offset_deg: Option<f64>,
    threads: usize,
) -> Result<()> {
    let params = parse_free(free)?;
    let (loaded, _) = load_all(inputs, config, threads)?;
    let base = model_of(&loaded[0], preset)?;
    for c in &loaded[1..] {
        if model_of(c, preset)? != base {
            bail!(
                "{}: its chain geometry or model reading differs from {}'s; a pooled fit needs one chain, fit them one at a time",
                c.source,
                loaded[0].source
            );
        }
    }
    let reports: Vec<_> = loaded.iter().map(|c| &c.results).collect();
    let opts = FitOptions {
        parameters: params,
        assume_offset_deg: offset_deg,
        ..FitOptions::default()
    };
    let fit = fit_reports(&base, &reports, &opts)?;
    print_fit(&fit, &base, &reports, offset_deg);
    if let Some(p) = out {
        std::fs::write(p, fit.to_json()).with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

fn print_fit(
    fit: &FitResult,
    base: &ZhangTak,
    reports: &[&chainrig::results::CampaignReport],
    offset_deg: Option<f64>,
) {
    println!(
        "fit of {} (preset {}) to {} conditions{}, weighting: {}",
        fit.model,
        fit.preset,
        fit.points,
        if fit.skipped.is_empty() {
            String::new()
        } else {
            format!(" ({} skipped)", fit.skipped.len())
        },
        match fit.weighting {
            chainrig::fit::Weighting::CombinedUncertainty => "1/u_combined²",
            chainrig::fit::Weighting::Unweighted => "none (some condition has no uncertainty)",
        }
    );
    println!(
        "{:<18} {:>12} {:>12} {:>14}",
        "parameter", "initial", "fitted", "standard error"
    );
    for p in &fit.parameters {
        let name = if p.unit.is_empty() {
            p.name.to_string()
        } else {
            format!("{} [{}]", p.name, p.unit)
        };
        println!(
            "{:<18} {:>12} {:>12} {:>14}{}",
            name,
            fmt_sig(p.initial),
            fmt_sig(p.value),
            fmt_sig(p.standard_error),
            if p.at_bound { "  (at bound 0)" } else { "" }
        );
    }
    for i in 0..fit.parameters.len() {
        for j in i + 1..fit.parameters.len() {
            println!(
                "correlation {}–{}: {:.3}",
                fit.parameters[i].name, fit.parameters[j].name, fit.correlation[i][j]
            );
        }
    }
    println!(
        "χ²/dof {:.3} ({} dof), residual RMS {:.4} → {:.4} points, {} iterations{}",
        fit.chi2_per_dof,
        fit.degrees_of_freedom,
        fit.residual_rms_points_before,
        fit.residual_rms_points_after,
        fit.iterations,
        if fit.converged {
            ""
        } else {
            " (NOT converged)"
        }
    );
    let range = |r: &Option<chainrig::compare::ErrorRange>| {
        r.as_ref().map_or("–".into(), |r| {
            format!(
                "{:.2}–{:.2} % ({:.3}–{:.3} points, {} of {} significant)",
                r.abs_delta_relative_percent_min,
                r.abs_delta_relative_percent_max,
                r.abs_delta_points_min,
                r.abs_delta_points_max,
                r.significant,
                r.conditions
            )
        })
    };
    println!("error range before: {}", range(&fit.error_range_before));
    println!("error range after:  {}", range(&fit.error_range_after));
    let fitted = ZhangTak {
        geometry: fit.geometry.clone(),
        options: base.options,
    };
    for r in reports {
        let opts = |m: &ZhangTak| CompareOptions {
            damping_ns_per_m: m.geometry.damping_ns_per_m,
            assume_offset_deg: offset_deg,
        };
        let before = compare(r, base, &opts(base));
        let after = compare(r, &fitted, &opts(&fitted));
        for s in &before.sweeps {
            let a = after.sweeps.iter().find(|t| {
                t.kind == s.kind
                    && t.offset_deg == s.offset_deg
                    && t.fixed_speed_rpm == s.fixed_speed_rpm
                    && t.fixed_torque_nm == s.fixed_torque_nm
            });
            println!(
                "  {} {} sweep, {}: {:.3}–{:.3} → {} points",
                r.recording.as_deref().unwrap_or("campaign"),
                s.kind.as_str(),
                s.label(),
                s.range.abs_delta_points_min,
                s.range.abs_delta_points_max,
                a.map_or("–".into(), |a| format!(
                    "{:.3}–{:.3}",
                    a.range.abs_delta_points_min, a.range.abs_delta_points_max
                ))
            );
        }
    }
    for s in &fit.skipped {
        println!("skipped: {s}");
    }
}
