//! The report built from its campaigns (pure: inputs in, three strings
//! out), and written into a directory.

use std::path::Path;

use crate::model::ZhangTak;
use crate::model::compare::{CompareOptions, compare};
use crate::report::campaign::{Campaign, CampaignInput};
use crate::report::error::ReportError;
use crate::report::{comparison, html, markdown, notes, plots};

/// What the caller may set: the offset to assume where a campaign's
/// events do not say it.
#[derive(Debug, Clone, Default)]
pub struct ReportOptions {
    /// Lateral offset to assume, degrees, for conditions whose recording does not know theirs.
    pub assume_offset_deg: Option<f64>,
}

/// The three report files.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// report.html: one self-contained page, plots as inline SVG.
    pub html: String,
    /// report.md: the same tables and notes in Markdown.
    pub markdown: String,
    /// comparison.csv: measured against predicted, one row per campaign and condition.
    pub csv: String,
    /// Plot ids in page order, for callers and tests.
    pub plot_ids: Vec<String>,
}

impl Report {
    /// Write report.html, report.md and comparison.csv into `dir`.
    pub fn write_dir(&self, dir: &Path) -> Result<(), ReportError> {
        let io = |p: &Path| {
            let file = p.display().to_string();
            move |source| ReportError::Io { file, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        for (name, text) in [
            ("report.html", &self.html),
            ("report.md", &self.markdown),
            ("comparison.csv", &self.csv),
        ] {
            let p = dir.join(name);
            std::fs::write(&p, text).map_err(io(&p))?;
        }
        Ok(())
    }
}

/// The report of `inputs`: the comparisons, plots and notes, as HTML,
/// Markdown and comparison.csv.
pub fn build(inputs: &[CampaignInput], opts: &ReportOptions) -> Result<Report, ReportError> {
    if inputs.is_empty() {
        return Err(ReportError::NoInputs);
    }
    let compare_with = |input: &CampaignInput, model: &ZhangTak| {
        compare(
            &input.results,
            model,
            &CompareOptions {
                damping_ns_per_m: model.geometry.damping_ns_per_m,
                assume_offset_deg: opts.assume_offset_deg,
            },
        )
    };
    let campaigns: Vec<Campaign> = inputs
        .iter()
        .map(|input| Campaign {
            cmp: compare_with(input, &input.model),
            fitted: input.fit.as_ref().map(|f| {
                let m = ZhangTak {
                    geometry: f.geometry.clone(),
                    options: input.model.options,
                };
                let c = compare_with(input, &m);
                (m, c)
            }),
            input,
        })
        .collect();

    let plots = plots::plots(&campaigns)?;
    let notes = notes::notes(&campaigns);
    Ok(Report {
        html: html::html(&campaigns, &plots, &notes),
        markdown: markdown::markdown(&campaigns, &plots, &notes),
        csv: comparison::comparison_csv(&campaigns),
        plot_ids: plots.iter().map(|p| p.id.clone()).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ChainGeometry, ModelOptions};
    use crate::core::campaign::CampaignReport;

    #[test]
    fn comparison_csv_quotes_labels_with_commas_quotes_and_carriage_returns() {
        let mut results = CampaignReport::default();
        results.conditions.push(
            serde_json::from_str(
                r#"{"condition":{"index":0,"speed_rpm":60.0,"torque_nm":5.0,"offset_deg":0.0},
                "runs_total":2,"runs_valid":2,"efficiency_mean":0.91,"efficiency_sd":0.001,
                "ci95_low":0.90,"ci95_high":0.92,"u_repeatability":0.0007,"u_transducer":0.002,
                "u_bearing":0.0003,"u_combined":0.0021,"expanded_uncertainty":0.0042,
                "speed_in_rpm":60.0,"torque_in_nm":5.5,"torque_out_nm":5.0,"flags":[]}"#,
            )
            .unwrap(),
        );
        let label = "rig A, \"new\" chain\r\nrun 2";
        let input = CampaignInput {
            label: label.into(),
            source: "a.json".into(),
            config_name: None,
            results,
            model: ZhangTak::new(ChainGeometry::table1(), ModelOptions::default()).unwrap(),
            calibration: None,
            transducers: None,
            fit: None,
            fit_error: None,
            second_model: None,
        };
        let report = build(&[input], &ReportOptions::default()).unwrap();
        let mut rows = csv::Reader::from_reader(report.csv.as_bytes());
        let row = rows.records().next().unwrap().unwrap();
        assert_eq!(&row[0], label);
        assert_eq!(&row[2], "0");
        assert!(report.csv.contains("\"rig A, \"\"new\"\" chain\r\nrun 2\""));
    }
}
