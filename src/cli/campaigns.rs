//! What `report` and `fit` share: campaigns to load (results.json files
//! or recordings), the rig config and model reading to compare them with,
//! and the parameters to fit.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use chainrig::model::ZhangTak;
use chainrig::model::fit::{FitOptions, FitParameter};
use chainrig::report::inputs::{LoadedCampaign, load_campaign};

use super::common::threads;

#[derive(clap::Args)]
pub struct Campaigns {
    /// results.json files (from `replay --out`) or .mcap recordings.
    #[arg(required = true)]
    pub inputs: Vec<PathBuf>,
    /// Rig config: geometry and model reading for results.json inputs; for
    /// recordings it replaces the attached one, as in `replay --config`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Model preset instead of the config's.
    #[arg(long, value_enum)]
    preset: Option<super::common::PresetArg>,
    /// Parameters to fit: mu (μ1 = μ2), mu1, mu2, damping.
    #[arg(long, value_delimiter = ',', default_value = "mu,damping")]
    free: Vec<String>,
    /// Offset to assume for conditions whose recording does not know it.
    #[arg(long)]
    pub offset_deg: Option<f64>,
    #[arg(long)]
    threads: Option<usize>,
}

impl Campaigns {
    pub fn load(&self) -> Result<Vec<LoadedCampaign>> {
        let config = self
            .config
            .as_deref()
            .map(chainrig::io::config_files::load_config)
            .transpose()?;
        let mut out = Vec::new();
        for p in &self.inputs {
            if !p.exists() {
                bail!("{}: no such file", p.display());
            }
            out.push(load_campaign(p, config.as_ref(), threads(self.threads))?);
        }
        Ok(out)
    }

    /// Zhang–Tak with the campaign's chain and reading (`--preset` applied).
    pub fn model_of(&self, c: &LoadedCampaign) -> Result<ZhangTak> {
        let Some(cfg) = &c.config else {
            bail!(
                "{}: a results.json carries no chain geometry; pass --config rig.toml",
                c.source
            );
        };
        let mut options = cfg.model;
        if let Some(p) = self.preset {
            options.preset = p.into();
        }
        ZhangTak::new(cfg.chain.clone(), options).with_context(|| {
            format!(
                "{}: [chain] / [model]",
                c.config_name.as_deref().unwrap_or(&c.source)
            )
        })
    }

    pub fn fit_options(&self) -> Result<FitOptions> {
        let parameters = self
            .free
            .iter()
            .map(|s| s.trim().parse::<FitParameter>().context("--free"))
            .collect::<Result<_>>()?;
        Ok(FitOptions {
            parameters,
            assume_offset_deg: self.offset_deg,
            ..FitOptions::default()
        })
    }
}
