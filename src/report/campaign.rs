//! A campaign as the report takes it in (its results, model, calibration,
//! fit and second predictor), and as its parts read it: with the
//! comparison against the model, and against the fitted one.

use crate::config::{BearingCalibration, Transducers};
use crate::core::campaign::CampaignReport;
use crate::model::compare::Comparison;
use crate::model::fit::FitResult;
use crate::model::{EfficiencyMap, ZhangTak};

/// One campaign as the report sees it.
#[derive(Debug, Clone)]
pub struct CampaignInput {
    /// Short name in plots and tables ("A", "chain-2", …).
    pub label: String,
    /// File the campaign came from (name only).
    pub source: String,
    /// The config's file name, when known.
    pub config_name: Option<String>,
    /// The campaign: runs, conditions, what the core saw.
    pub results: CampaignReport,
    /// The model with this campaign's geometry and reading.
    pub model: ZhangTak,
    /// Calibration in force, with its file name.
    pub calibration: Option<(String, BearingCalibration)>,
    /// The transducers' data sheets, for the uncertainty notes, when the config is known.
    pub transducers: Option<Transducers>,
    /// A fit to this campaign, drawn beside the configured model.
    pub fit: Option<FitResult>,
    /// Why a requested fit could not be made (stated in the notes).
    pub fit_error: Option<String>,
    /// A second predictor drawn beside Zhang–Tak: its kind (`[model] kind`)
    /// and its predictions as a speed × torque map (for the multibody model
    /// the CSV of `chainrig multibody --preset reference-rig`).
    pub second_model: Option<SecondModel>,
}

/// A predictor other than Zhang–Tak, as a table of its predictions.
#[derive(Debug, Clone)]
pub struct SecondModel {
    /// What kind of predictor it is (map or multibody).
    pub kind: crate::config::ModelKind,
    /// The file it came from (name only).
    pub source: String,
    /// Its predictions, interpolated in speed × torque.
    pub map: EfficiencyMap,
}

/// A campaign with its comparisons, as every part of the report reads it.
pub(crate) struct Campaign<'a> {
    pub(crate) input: &'a CampaignInput,
    pub(crate) cmp: Comparison,
    pub(crate) fitted: Option<(ZhangTak, Comparison)>,
}
