//! `chainrig multibody`: the multibody chain-drive model (docs/multibody.md) at
//! one operating point or over a grid, in parallel on every core (rayon),
//! optionally one shard of the grid; `chainrig multibody merge` joins the
//! shards' CSVs into the unsharded file. The model is pure; threads, the
//! progress bar and the files live here.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use rayon::prelude::*;

use chainrig::io::mcap::schemas::json_schema_text;
use chainrig::io::mcap::{RecordingWriter, WriterOptions};
use chainrig::model::grid::parse_axis;
use chainrig::model::multibody::sweep::{self, GridPoint, Row, Shard, SweepParam};
use chainrig::model::multibody::{
    Integrator, KcReading, LinkModel, MultibodyParams, PointResult, SAMPLE_SCHEMA_NAME,
    SAMPLE_SCHEMA_TITLE, Series, SeriesOptions, SeriesSample, run,
};

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    action: Option<Action>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(clap::Subcommand)]
enum Action {
    /// Join shard CSVs (from --shard K/N runs) into the unsharded CSV.
    Merge(MergeArgs),
}

#[derive(clap::Args)]
struct MergeArgs {
    /// The merged CSV.
    #[arg(long)]
    out: PathBuf,
    /// The shards' CSVs, in any order.
    #[arg(required = true)]
    shards: Vec<PathBuf>,
}

/// The two readings of the seed's contact stiffness, as docs/multibody.md §4
/// names them.
#[derive(Clone, Copy, clap::ValueEnum, PartialEq)]
enum KcReadingArg {
    #[value(name = "A")]
    A,
    #[value(name = "B")]
    B,
}

#[derive(Clone, Copy, clap::ValueEnum, PartialEq)]
enum PresetArg {
    /// Seed 001's drive: 16/40, 520 chain, 120 links, c_rz fitted.
    Seed,
    /// The reference rig from [chain], with Coulomb pin and roller friction.
    ReferenceRig,
}

#[derive(Clone, Copy, clap::ValueEnum, PartialEq)]
enum IntegratorArg {
    Imex,
    Explicit,
}

#[derive(clap::Args)]
struct RunArgs {
    #[arg(long, value_enum, default_value = "seed")]
    preset: PresetArg,
    /// Rig config for the reference-rig preset's [chain].
    /// [default: the reference rig, compiled in]
    #[arg(long)]
    config: Option<PathBuf>,
    /// Input speeds in rpm [seed: 6000; reference-rig: 60].
    #[arg(long)]
    speeds: Option<String>,
    /// Torques in N·m: input torque for the seed, output (brake) torque for
    /// the reference rig [seed: 240; reference-rig: 7].
    #[arg(long)]
    torques: Option<String>,
    /// A varied parameter, NAME=values (c_rz, c_tx, c_c, mu, v_s, centre_mm,
    /// links, alpha1_deg, d_mm), e.g. --param mu=0,0.35. Repeatable.
    #[arg(long = "param")]
    params: Vec<String>,
    /// Links as rigid bodies (x, y, φ, bushings at the pins) or as point
    /// masses at the pins (docs/multibody.md §1). The seed preset takes each
    /// model's own fitted c_rz. [default: the config's [model]
    /// multibody_links for the reference rig, else point-mass]
    #[arg(long, value_enum)]
    link_model: Option<super::common::LinkModelArg>,
    /// Contact stiffness reading of the seed's k_c (docs/multibody.md §4).
    #[arg(long, value_enum)]
    kc_reading: Option<KcReadingArg>,
    #[arg(long, value_enum, default_value = "imex")]
    integrator: IntegratorArg,
    /// Fixed step in seconds (default: derived from the parameters).
    #[arg(long)]
    dt_s: Option<f64>,
    /// Averaging time after steady state, in s.
    #[arg(long)]
    average_s: Option<f64>,
    /// Results: .csv or .json.
    #[arg(long)]
    out: Option<PathBuf>,
    /// The time series of every point (span tensions, contact forces,
    /// sprocket speeds, η and its 10 Hz Butterworth) as MCAP for Foxglove.
    #[arg(long)]
    mcap: Option<PathBuf>,
    /// Sample rate of the --mcap series in Hz (each sample is the mean over
    /// its interval).
    #[arg(long, default_value_t = 2000.0)]
    series_hz: f64,
    /// Run only shard K of N of the grid (points with index ≡ K−1 mod N).
    #[arg(long)]
    shard: Option<String>,
    /// Worker threads (default: every core).
    #[arg(long)]
    threads: Option<usize>,
    /// No table on stdout, no progress bar.
    #[arg(long)]
    quiet: bool,
}

pub fn run(args: Args) -> Result<()> {
    match args.action {
        Some(Action::Merge(m)) => merge(m),
        None => run_grid(args.run),
    }
}

fn merge(m: MergeArgs) -> Result<()> {
    let mut files = Vec::new();
    for p in &m.shards {
        let text =
            std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
        files.push((p.display().to_string(), text));
    }
    let merged = sweep::merge_csv(&files)?;
    std::fs::write(&m.out, merged).with_context(|| format!("writing {}", m.out.display()))?;
    eprintln!("merged {} shards into {}", files.len(), m.out.display());
    Ok(())
}

/// The base parameters of a preset.
fn base(args: &RunArgs) -> Result<MultibodyParams> {
    let flag = args.link_model.map(LinkModel::from);
    let mut p = match args.preset {
        PresetArg::Seed => MultibodyParams::seed_with(flag.unwrap_or_default()),
        PresetArg::ReferenceRig => {
            let loaded = super::common::config_or_reference(args.config.as_deref())?;
            let mut p = MultibodyParams::reference_rig(&loaded.config.chain, 60.0, 7.0);
            p.link_model = flag.unwrap_or(loaded.config.model.multibody_links);
            p
        }
    };
    if let Some(r) = args.kc_reading {
        let reading = match r {
            KcReadingArg::A => KcReading::A,
            KcReadingArg::B => KcReading::B,
        };
        p.k_c_si = reading.si(p.h);
    }
    p.dt_s = args.dt_s;
    if let Some(a) = args.average_s {
        p.steady.average_s = a;
    }
    Ok(p)
}

fn point_params(args: &RunArgs, base: &MultibodyParams, pt: &GridPoint) -> Result<MultibodyParams> {
    let mut p = match args.preset {
        PresetArg::Seed => base.clone().at_seed_point(pt.speed_rpm, pt.torque_nm),
        PresetArg::ReferenceRig => base.clone().at_rig_point(pt.speed_rpm, pt.torque_nm),
    };
    for (param, v) in &pt.values {
        param.apply(&mut p, *v)?;
    }
    Ok(p)
}

fn parse_params(specs: &[String]) -> Result<Vec<(SweepParam, Vec<f64>)>> {
    let mut out = Vec::new();
    for s in specs {
        let (name, values) = s.split_once('=').ok_or_else(|| {
            anyhow::anyhow!("--param '{s}': expected NAME=values, e.g. mu=0,0.35")
        })?;
        let param = SweepParam::parse(name.trim()).ok_or_else(|| {
            let names: Vec<&str> = SweepParam::ALL.iter().map(|(n, _)| *n).collect();
            anyhow::anyhow!(
                "--param '{s}': unknown parameter '{name}', expected one of {}",
                names.join(", ")
            )
        })?;
        if out.iter().any(|(p, _)| *p == param) {
            bail!("--param '{s}': {name} is given twice");
        }
        out.push((param, parse_axis(values, &format!("--param {name}"))?));
    }
    Ok(out)
}

fn run_grid(args: RunArgs) -> Result<()> {
    let base = base(&args)?;
    let (speed_default, torque_default) = match args.preset {
        PresetArg::Seed => ("6000", "240"),
        PresetArg::ReferenceRig => ("60", "7"),
    };
    let speeds = parse_axis(args.speeds.as_deref().unwrap_or(speed_default), "--speeds")?;
    let torques = parse_axis(
        args.torques.as_deref().unwrap_or(torque_default),
        "--torques",
    )?;
    let varied = parse_params(&args.params)?;
    let mut points = sweep::grid(&speeds, &torques, &varied);
    if let Some(s) = &args.shard {
        let shard = Shard::parse(s).map_err(anyhow::Error::msg)?;
        points = shard.select(points);
    }
    if let Some(p) = &args.out {
        match p.extension().and_then(|e| e.to_str()) {
            Some("csv") | Some("json") => {}
            _ => bail!(
                "--out {}: expected a file ending in .csv or .json",
                p.display()
            ),
        }
    }
    // Refuse bad parameters before any thread starts.
    let params: Vec<MultibodyParams> = points
        .iter()
        .map(|pt| point_params(&args, &base, pt))
        .collect::<Result<_>>()?;
    let integrator = match args.integrator {
        IntegratorArg::Imex => Integrator::Imex,
        IntegratorArg::Explicit => Integrator::Explicit,
    };
    let series = args.mcap.as_ref().map(|_| SeriesOptions {
        sample_hz: args.series_hz,
    });
    if series.is_some() && !(args.series_hz.is_finite() && args.series_hz > 0.0) {
        bail!(
            "--series-hz {}: expected a positive rate in Hz",
            args.series_hz
        );
    }
    let bar = if args.quiet {
        indicatif::ProgressBar::hidden()
    } else {
        let b = indicatif::ProgressBar::new(points.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{bar:40} {pos}/{len} points, {elapsed} elapsed, ~{eta} left",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b
    };
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("starting the worker threads")?;
    // Each point depends only on its own parameters; collect keeps index
    // order, so the output is the same bits for any thread count.
    let results: Vec<Result<PointResult, String>> = pool.install(|| {
        params
            .par_iter()
            .map(|p| {
                let r = run::run(p, integrator, series).map_err(|e| e.to_string());
                bar.inc(1);
                r
            })
            .collect()
    });
    bar.finish_and_clear();
    let mut rows = Vec::with_capacity(points.len());
    for (pt, r) in points.into_iter().zip(results) {
        let result = r.map_err(|e| {
            anyhow::anyhow!(
                "point {} ({} rpm, {} N·m): {e}",
                pt.index,
                pt.speed_rpm,
                pt.torque_nm
            )
        })?;
        rows.push(Row { point: pt, result });
    }
    let names: Vec<SweepParam> = varied.iter().map(|(p, _)| *p).collect();
    if !args.quiet {
        print_table(&names, &rows);
    }
    if let Some(p) = &args.out {
        let text = if p.extension().and_then(|e| e.to_str()) == Some("csv") {
            sweep::to_csv(&names, &rows)
        } else {
            sweep::to_json(&rows)
        };
        std::fs::write(p, text).with_context(|| format!("writing {}", p.display()))?;
        eprintln!("wrote {}", p.display());
    }
    if let Some(p) = &args.mcap {
        write_mcap(p, &rows)?;
        eprintln!("wrote {}", p.display());
    }
    Ok(())
}

fn print_table(names: &[SweepParam], rows: &[Row]) {
    let mut h = format!("{:>5} {:>8} {:>8}", "point", "rpm", "N·m");
    for n in names {
        h.push_str(&format!(" {:>10}", n.name()));
    }
    h.push_str(&format!(
        " {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "η %", "loss W", "rot W", "long W", "contact W", "fric W", "pin W", "bush W", "ledger"
    ));
    println!("{h}");
    for r in rows {
        let x = &r.result;
        let l = &x.losses;
        let mut s = format!(
            "{:>5} {:>8} {:>8}",
            r.point.index, r.point.speed_rpm, r.point.torque_nm
        );
        for (_, v) in &r.point.values {
            s.push_str(&format!(" {v:>10}"));
        }
        s.push_str(&format!(
            " {:>8.3} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.3} {:>9.3} {:>9.1e}",
            x.efficiency * 100.0,
            l.total_w(),
            l.rotation_w,
            l.longitudinal_w,
            l.contact_damping_w,
            l.friction_w,
            l.pin_friction_w,
            l.bush_friction_w,
            x.ledger_residual
        ));
        println!("{s}");
    }
}

/// One topic per point, `/multibody/point_<index>`, log time = simulated
/// time. deploy/foxglove-multibody.json plots these fields (tests/multibody_cli.rs
/// checks its paths against this schema).
fn write_mcap(path: &Path, rows: &[Row]) -> Result<()> {
    let mut w = RecordingWriter::create(path, WriterOptions::default())?;
    let schema = json_schema_text::<SeriesSample>(SAMPLE_SCHEMA_TITLE);
    for r in rows {
        let topic = format!("/multibody/point_{}", r.point.index);
        w.register_json_topic(&topic, SAMPLE_SCHEMA_NAME, &schema)?;
        let Some(s) = &r.result.series else { continue };
        write_series(&mut w, &topic, r.point.index, s)?;
    }
    w.finish()?;
    Ok(())
}

fn write_series<W: std::io::Write + std::io::Seek>(
    w: &mut RecordingWriter<W>,
    topic: &str,
    point: usize,
    s: &Series,
) -> Result<()> {
    for i in 0..s.t_s.len() {
        let doc = serde_json::to_vec(&s.sample(point, i))?;
        let ns = (s.t_s[i] * 1e9).round() as u64;
        w.write_json(topic, ns, &doc)?;
    }
    Ok(())
}
