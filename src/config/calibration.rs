//! The bearing-calibration file (`chainrig-bearings/1`): one dated fit per
//! shaft, with where its data came from. Loading checks every field and
//! names the one that is wrong.

use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, parse_toml};
use crate::math::bearing_fit::{BearingFit, FitForm};
use crate::math::dates::days_from_iso_date;

/// The format tag a bearing-calibration file carries in its `format` key.
pub const FORMAT: &str = "chainrig-bearings/1";

/// A bearing-calibration file: the fitted support-bearing drag T_b(ω) of
/// the input and the output shaft, with the rig, date and data it came from.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct BearingCalibration {
    /// The file's format tag; must equal [`FORMAT`].
    pub format: String,
    /// Name of the rig the sweep was run on; must match the config's `[rig] name`.
    pub rig: String,
    /// Date of the sweep, `YYYY-MM-DD` (UTC date of the recording's first frame).
    pub date: String,
    /// Where the data came from: a recording's file name, or a CSV.
    pub source: String,
    /// SHA-256 of the sweep recording, hex; empty when the points came from CSV.
    #[serde(default)]
    pub source_sha256: String,
    /// Bearing-drag fit of the input (drive) shaft.
    pub input: BearingFit,
    /// Bearing-drag fit of the output (brake) shaft.
    pub output: BearingFit,
}

impl BearingCalibration {
    /// Parses and checks a calibration file's text; an error names `file` and the key.
    pub fn from_toml_str(text: &str, file: &str) -> Result<BearingCalibration, ConfigError> {
        let cal: BearingCalibration = parse_toml(text, file)?;
        let bad = |key: &str, message: String| ConfigError::Invalid {
            file: file.into(),
            key: key.into(),
            message,
        };
        if days_from_iso_date(&cal.date).is_none() {
            return Err(bad(
                "date",
                format!("expected a date YYYY-MM-DD, found \"{}\"", cal.date),
            ));
        }
        if cal.format != FORMAT {
            return Err(bad(
                "format",
                format!("expected \"{FORMAT}\", found \"{}\"", cal.format),
            ));
        }
        for (side, fit) in [("input", &cal.input), ("output", &cal.output)] {
            let want = match fit.form {
                FitForm::Polynomial => 2..=3,
                FitForm::CoulombViscous => 2..=2,
            };
            if !want.contains(&fit.coefficients.len()) {
                return Err(bad(
                    &format!("{side}.coefficients"),
                    format!(
                        "expected {} coefficients for form {:?}, found {}",
                        if fit.form == FitForm::Polynomial {
                            "2 or 3"
                        } else {
                            "2"
                        },
                        fit.form,
                        fit.coefficients.len()
                    ),
                ));
            }
            let n = fit.coefficients.len();
            if fit.covariance.len() != n || fit.covariance.iter().any(|r| r.len() != n) {
                return Err(bad(
                    &format!("{side}.covariance"),
                    format!("expected a {n}×{n} matrix to match {side}.coefficients"),
                ));
            }
            if fit
                .coefficients
                .iter()
                .chain(fit.covariance.iter().flatten())
                .any(|v| !v.is_finite())
            {
                return Err(bad(
                    &format!("{side}.coefficients"),
                    "expected finite numbers".into(),
                ));
            }
            if !(fit.speed_min_rpm >= 0.0 && fit.speed_max_rpm > fit.speed_min_rpm) {
                return Err(bad(
                    &format!("{side}.speed_max_rpm"),
                    format!(
                        "expected 0 <= speed_min_rpm < speed_max_rpm, found {}..{}",
                        fit.speed_min_rpm, fit.speed_max_rpm
                    ),
                ));
            }
        }
        Ok(cal)
    }

    /// The calibration as TOML text, as `chainrig calibrate` writes it.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a calibration always serialises")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn calibration_files_are_checked_field_by_field() {
        let good = include_str!("../../rig-configs/reference-rig-bearings.toml");
        BearingCalibration::from_toml_str(good, "cal.toml").unwrap();
        let cases = [
            (
                good.replace("chainrig-bearings/1", "other/2"),
                "key `format`: expected \"chainrig-bearings/1\"",
            ),
            (
                good.replacen("coefficients = [", "coefficients = [1.0, ", 1),
                "key `input.covariance`: expected a 3×3 matrix",
            ),
            (
                good.replacen("coefficients = [", "coefficients = [1.0, 2.0, ", 1),
                "key `input.coefficients`: expected 2 or 3 coefficients",
            ),
            (
                good.replacen("speed_max_rpm = 280.0", "speed_max_rpm = 10.0", 1),
                "key `input.speed_max_rpm`",
            ),
            (
                good.replacen("r_squared", "r_squard", 1),
                "unknown field `r_squard`",
            ),
        ];
        for (text, want) in cases {
            let e = BearingCalibration::from_toml_str(&text, "cal.toml")
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("cal.toml"), "{e}");
            assert!(e.contains(want), "{e} lacks {want}");
        }
    }
}
