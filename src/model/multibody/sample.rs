//! One sample of a point's time series as `chainrig multibody --mcap`
//! records it: a JSON message on `/multibody/point_<index>`, whose JSON
//! Schema is generated from this type.

use schemars::JsonSchema;
use serde::Serialize;

use crate::model::multibody::Series;

/// Schema name of the `/multibody/point_<index>` channels.
pub const SAMPLE_SCHEMA_NAME: &str = "chainrig.MultibodySample";
/// The schema's title.
pub const SAMPLE_SCHEMA_TITLE: &str = "chainrig multibody sample";

/// One sample of one operating point's series, flat for Foxglove's Plot panel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, JsonSchema)]
pub struct SeriesSample {
    /// The operating point's index in the sweep.
    pub point: usize,
    /// Time at the sample's end, s from the start (the message's log time).
    pub t_s: f64,
    /// Mean link tension in the middle half of the tight (upper) span, N.
    pub tight_tension_n: f64,
    /// Mean link tension in the middle half of the slack (lower) span, N.
    pub slack_tension_n: f64,
    /// Sum of normal contact forces on the driving sprocket, N.
    pub contact_force_in_n: f64,
    /// Sum of normal contact forces on the driven sprocket, N.
    pub contact_force_out_n: f64,
    /// Driving sprocket speed at the sample, rpm.
    pub speed_in_rpm: f64,
    /// Driven sprocket speed at the sample, rpm.
    pub speed_out_rpm: f64,
    /// Drive torque on the driving sprocket at the sample, N·m.
    pub torque_in_nm: f64,
    /// Mean input power over the sample's interval, W.
    pub power_in_w: f64,
    /// Mean output (load) power over the sample's interval, W.
    pub power_out_w: f64,
    /// P_out/P_in over the sample's interval, %.
    pub efficiency_pct: f64,
    /// `efficiency_pct` through the causal 10 Hz 3rd-order Butterworth, %.
    pub efficiency_filtered_pct: f64,
}

impl Series {
    /// Sample `i` of the series of point `point`.
    pub fn sample(&self, point: usize, i: usize) -> SeriesSample {
        SeriesSample {
            point,
            t_s: self.t_s[i],
            tight_tension_n: self.tight_tension_n[i],
            slack_tension_n: self.slack_tension_n[i],
            contact_force_in_n: self.contact_force_n[0][i],
            contact_force_out_n: self.contact_force_n[1][i],
            speed_in_rpm: self.speed_rpm[0][i],
            speed_out_rpm: self.speed_rpm[1][i],
            torque_in_nm: self.torque_in_nm[i],
            power_in_w: self.power_in_w[i],
            power_out_w: self.power_out_w[i],
            efficiency_pct: self.efficiency[i] * 100.0,
            efficiency_filtered_pct: self.efficiency_filtered[i] * 100.0,
        }
    }
}
