//! What several subcommands share: the virtual rig's arguments, the
//! enums of options that more than one command takes, the config or the
//! compiled-in reference rig, and the default thread count.

use std::path::PathBuf;

use anyhow::Result;
use clap::ValueEnum;

use chainrig::config::{
    ContactFactor, LinkModel, LoadedConfig, ModelKind, Preset, TensionFrom, ThetaFrom,
};
use chainrig::sim::rig::Truth;

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum Segment {
    Auto,
    Events,
    SteadyState,
}

#[derive(Clone, Copy, ValueEnum, PartialEq)]
pub(crate) enum NoiseLevel {
    Realistic,
    None,
}

/// The virtual rig that `simulate` and `rig-sim` run: its config, seed,
/// noise and transducer rate.
#[derive(clap::Args)]
pub(crate) struct VirtualRigArgs {
    /// Rig config [default: the reference rig, compiled in].
    #[arg(long)]
    config: Option<PathBuf>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long, value_enum, default_value = "realistic")]
    noise: NoiseLevel,
    /// Transducer frame rate (overrides can.transducer_rate_hz).
    #[arg(long)]
    pub(crate) rate_hz: Option<f64>,
}

impl VirtualRigArgs {
    /// The config with the rate applied, and the rig's truth at that rate.
    pub(crate) fn load(&self) -> Result<(LoadedConfig, Truth)> {
        let mut loaded = config_or_reference(self.config.as_deref())?;
        if let Some(r) = self.rate_hz {
            loaded.config.can.transducer_rate_hz = r;
        }
        let rate = loaded.config.can.transducer_rate_hz;
        let truth = match self.noise {
            NoiseLevel::Realistic => Truth::realistic(self.seed, rate),
            NoiseLevel::None => Truth::noise_free(self.seed, rate),
        };
        Ok((loaded, truth))
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum Codec {
    Zstd,
    Lz4,
    None,
}

/// The command line's spellings of the config's enums. Each maps onto its
/// config type by an exhaustive match, so a variant added there does not
/// compile until it is spelled here, and clap lists the choices itself.
#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum KindArg {
    Analytical,
    Map,
    Multibody,
}

impl From<KindArg> for ModelKind {
    fn from(k: KindArg) -> ModelKind {
        match k {
            KindArg::Analytical => ModelKind::Analytical,
            KindArg::Map => ModelKind::Map,
            KindArg::Multibody => ModelKind::Multibody,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum PresetArg {
    #[value(name = "zhang-tak-2020")]
    ZhangTak2020,
    LiteralSi,
    PerRevolution,
}

impl From<PresetArg> for Preset {
    fn from(p: PresetArg) -> Preset {
        match p {
            PresetArg::ZhangTak2020 => Preset::ZhangTak2020,
            PresetArg::LiteralSi => Preset::LiteralSi,
            PresetArg::PerRevolution => Preset::PerRevolution,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum ContactFactorArg {
    Sqrt,
    Square,
}

impl From<ContactFactorArg> for ContactFactor {
    fn from(c: ContactFactorArg) -> ContactFactor {
        match c {
            ContactFactorArg::Sqrt => ContactFactor::Sqrt,
            ContactFactorArg::Square => ContactFactor::Square,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum ThetaFromArg {
    #[value(name = "alpha_m")]
    AlphaM,
    #[value(name = "two_pi_over_n")]
    TwoPiOverN,
}

impl From<ThetaFromArg> for ThetaFrom {
    fn from(t: ThetaFromArg) -> ThetaFrom {
        match t {
            ThetaFromArg::AlphaM => ThetaFrom::AlphaM,
            ThetaFromArg::TwoPiOverN => ThetaFrom::TwoPiOverN,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum TensionFromArg {
    Output,
    Input,
}

impl From<TensionFromArg> for TensionFrom {
    fn from(t: TensionFromArg) -> TensionFrom {
        match t {
            TensionFromArg::Output => TensionFrom::Output,
            TensionFromArg::Input => TensionFrom::Input,
        }
    }
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum LinkModelArg {
    PointMass,
    Rigid,
}

impl From<LinkModelArg> for LinkModel {
    fn from(l: LinkModelArg) -> LinkModel {
        match l {
            LinkModelArg::PointMass => LinkModel::PointMass,
            LinkModelArg::Rigid => LinkModel::Rigid,
        }
    }
}

/// `--config` when given, else the compiled-in reference rig: the commands
/// that default to it work from any folder.
pub(crate) fn config_or_reference(path: Option<&std::path::Path>) -> Result<LoadedConfig> {
    Ok(match path {
        Some(p) => chainrig::io::config_files::load_config(p)?,
        None => LoadedConfig::reference(),
    })
}

pub(crate) fn threads(n: Option<usize>) -> usize {
    n.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map_or(1, |n| n.get())
            .min(4)
    })
}
