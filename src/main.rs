//! The `chainrig` command line: the front doors to one measurement core.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};

use chainrig::config::{LoadedConfig, load_calibration_file};
use chainrig::pipeline::SegmentMode;
use chainrig::record::{Compression, WriterOptions};
use chainrig::replay::{ReplayOptions, replay_file};
use chainrig::sim::Truth;
use chainrig::simulate::{simulate_to_mcap, simulated_calibration};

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
    },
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
        } => {
            let mut loaded = LoadedConfig::load(&config)?;
            if let Some(r) = rate_hz {
                loaded.config.can.transducer_rate_hz = r;
            }
            let rate = loaded.config.can.transducer_rate_hz;
            let truth = match noise {
                NoiseLevel::Realistic => Truth::realistic(seed, rate),
                NoiseLevel::None => Truth::noise_free(seed, rate),
            };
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
            let (report, _) =
                simulate_to_mcap(&loaded, truth, &out, opts, &command_line.join(" "))?;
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
            eprintln!(
                "warning: the recording is truncated{}: {}",
                c.lost_after_s
                    .map_or(String::new(), |t| format!(" after t = {t:.3} s")),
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
