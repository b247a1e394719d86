//! The comparison report: report.html (one self-contained file, SVG plots
//! inline), report.md and comparison.csv, for one or more campaigns side by
//! side. Building is pure (inputs in, strings out); only [`Report::write_dir`]
//! touches the file system. Nothing depends on the machine or the moment,
//! so the same inputs give the same bytes.

mod build;
mod campaign;
mod charts;
mod comparison;
mod error;
mod html;
pub mod inputs;
mod markdown;
mod notes;
mod plots;
pub mod results;
mod tables;

pub use build::{Report, ReportOptions, build};
pub use campaign::{CampaignInput, SecondModel};
pub use error::ReportError;
pub use tables::fmt_sig;
