//! `chainrig report`: campaigns compared with the model.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use chainrig::config::{ModelKind, file_name};
use chainrig::model::EfficiencyMap;
use chainrig::model::fit::fit_reports;
use chainrig::report::{self, CampaignInput, ReportOptions, SecondModel};

use super::campaigns::Campaigns;

#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    campaigns: Campaigns,
    #[arg(long)]
    out: PathBuf,
    /// Campaign names in plots and tables, one per input.
    #[arg(long, value_delimiter = ',')]
    labels: Option<Vec<String>>,
    /// Also fit the model (--free) to each campaign and draw the fitted model.
    #[arg(long)]
    fit: bool,
    /// Predictions of the second model named by `[model] kind` (map or
    /// multibody) as a speed × torque CSV: an efficiency map, or the --out
    /// of `chainrig multibody --preset reference-rig`. Drawn beside Zhang–Tak.
    #[arg(long)]
    model_table: Option<PathBuf>,
    /// The second model's kind when the config does not say.
    #[arg(long, value_enum)]
    model_kind: Option<super::common::KindArg>,
}

pub fn run(args: Args) -> Result<()> {
    let inputs = &args.campaigns.inputs;
    let labels = match args.labels {
        Some(l) if l.len() != inputs.len() => bail!(
            "--labels: {} labels for {} inputs, expected one per input",
            l.len(),
            inputs.len()
        ),
        Some(l) => l,
        None => default_labels(inputs),
    };
    let fit_options = args.fit.then(|| args.campaigns.fit_options()).transpose()?;
    let kind_override: Option<ModelKind> = args.model_kind.map(ModelKind::from);
    let mut campaigns = Vec::new();
    for (c, label) in args.campaigns.load()?.into_iter().zip(labels) {
        let model = args.campaigns.model_of(&c)?;
        let kind = kind_override.unwrap_or(model.options.kind);
        let second_model = match (kind, &args.model_table) {
            (ModelKind::Analytical, None) => None,
            (ModelKind::Analytical, Some(p)) => bail!(
                "--model-table {}: [model] kind is analytical; say --model-kind map or multibody",
                p.display()
            ),
            (k, None) => bail!(
                "{label}: [model] kind = \"{}\" needs its predictions: --model-table FILE \
                 (for multibody, the --out CSV of `chainrig multibody --preset reference-rig \
                 --speeds … --torques …`)",
                k.as_str()
            ),
            (k, Some(p)) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("{}: cannot read", p.display()))?;
                let name = file_name(p);
                Some(SecondModel {
                    kind: k,
                    map: EfficiencyMap::from_csv_str(&text, &name)?,
                    source: name,
                })
            }
        };
        let mut fit_error = None;
        let fit = match &fit_options {
            Some(opts) => match fit_reports(&model, &[&c.results], opts) {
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
            second_model,
        });
    }
    let report = report::build(
        &campaigns,
        &ReportOptions {
            assume_offset_deg: args.campaigns.offset_deg,
        },
    )?;
    let out = &args.out;
    report.write_dir(out)?;
    eprintln!(
        "wrote {}/{{report.html,report.md,comparison.csv}}: {} campaign(s), {} plots",
        out.display(),
        campaigns.len(),
        report.plot_ids.len()
    );
    Ok(())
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
