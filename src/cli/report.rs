//! `chainrig report`: campaigns compared with the model.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use chainrig::config::{LoadedConfig, Preset};
use chainrig::model::ZhangTak;
use chainrig::model::fit::{FitOptions, FitParameter, fit_reports};
use chainrig::report::inputs::{LoadedCampaign, load_campaign};
use chainrig::report::{self, CampaignInput, ReportOptions};

use super::threads;

#[derive(clap::Args)]
pub struct Args {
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
}

pub fn run(args: Args) -> Result<()> {
    let Args {
        inputs,
        out,
        config,
        labels,
        preset,
        fit,
        free,
        offset_deg,
        threads: t,
    } = args;
    report_cmd(
        &inputs,
        &out,
        config.as_deref(),
        labels,
        preset.as_deref(),
        fit.then_some(free),
        offset_deg,
        threads(t),
    )
}

pub(super) fn parse_free(free: &[String]) -> Result<Vec<FitParameter>> {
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

pub(super) fn load_all(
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

pub(super) fn model_of(c: &LoadedCampaign, preset: Option<&str>) -> Result<ZhangTak> {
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
    let report = report::build(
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
