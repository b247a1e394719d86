//! Grids of multibody operating points (speeds × torques × parameter
//! values), their split into shards, and the CSV/JSON rows. Pure: the
//! parallel runner and the files live in the CLI. A point's result depends
//! only on its parameters, so a grid gives the same bits however it is
//! split over threads or shards.

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::error::MultibodyError;
use super::{MultibodyParams, PointResult};

/// A parameter a grid may vary besides speed and torque.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SweepParam {
    CRz,
    CTx,
    CC,
    Mu,
    VS,
    CentreDistanceMm,
    Links,
    Alpha1Deg,
    /// The IMPACT damping ramp depth d, in mm (not in the seed).
    DMm,
}

impl SweepParam {
    pub const ALL: [(&'static str, SweepParam); 9] = [
        ("c_rz", SweepParam::CRz),
        ("c_tx", SweepParam::CTx),
        ("c_c", SweepParam::CC),
        ("mu", SweepParam::Mu),
        ("v_s", SweepParam::VS),
        ("centre_mm", SweepParam::CentreDistanceMm),
        ("links", SweepParam::Links),
        ("alpha1_deg", SweepParam::Alpha1Deg),
        ("d_mm", SweepParam::DMm),
    ];

    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(_, p)| *p == self)
            .map_or("?", |(n, _)| n)
    }

    pub fn parse(s: &str) -> Option<SweepParam> {
        Self::ALL.iter().find(|(n, _)| *n == s).map(|(_, p)| *p)
    }

    pub fn apply(self, p: &mut MultibodyParams, v: f64) -> Result<(), MultibodyError> {
        match self {
            SweepParam::CRz => p.c_rz_nms_per_rad = v,
            SweepParam::CTx => p.c_tx_ns_per_m = v,
            SweepParam::CC => p.c_c_ns_per_m = v,
            SweepParam::Mu => p.mu = v,
            SweepParam::VS => p.v_s_m_s = v,
            SweepParam::CentreDistanceMm => p.centre_distance_m = v * 1e-3,
            SweepParam::Links => {
                if v.fract() != 0.0 || !(20.0..=100_000.0).contains(&v) {
                    return Err(MultibodyError::Parameter {
                        name: "links",
                        value: v,
                        expected: "a whole, even number of links >= 20".into(),
                    });
                }
                p.links = v as u32;
            }
            SweepParam::Alpha1Deg => p.alpha_deg[0] = v,
            SweepParam::DMm => p.d_m = v * 1e-3,
        }
        Ok(())
    }
}

/// One grid point, in the grid's fixed order.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GridPoint {
    pub index: usize,
    pub speed_rpm: f64,
    pub torque_nm: f64,
    /// (parameter, value) per varied parameter.
    pub values: Vec<(SweepParam, f64)>,
}

/// speeds × torques × each parameter's values; the last axis varies fastest.
pub fn grid(speeds: &[f64], torques: &[f64], params: &[(SweepParam, Vec<f64>)]) -> Vec<GridPoint> {
    let mut combos: Vec<Vec<(SweepParam, f64)>> = vec![Vec::new()];
    for (p, vals) in params {
        let mut next = Vec::with_capacity(combos.len() * vals.len());
        for c in &combos {
            for &v in vals {
                let mut c2 = c.clone();
                c2.push((*p, v));
                next.push(c2);
            }
        }
        combos = next;
    }
    let mut out = Vec::new();
    for &s in speeds {
        for &t in torques {
            for c in &combos {
                out.push(GridPoint {
                    index: out.len(),
                    speed_rpm: s,
                    torque_nm: t,
                    values: c.clone(),
                });
            }
        }
    }
    out
}

/// Shard K of N (1-based): every point whose index ≡ K−1 (mod N), so the
/// shards' costs stay even when cost grows along an axis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub k: usize,
    pub n: usize,
}

impl Shard {
    pub fn parse(s: &str) -> Result<Shard, String> {
        let (a, b) = s
            .split_once('/')
            .ok_or_else(|| format!("--shard '{s}': expected K/N, e.g. 2/8"))?;
        let k: usize = a
            .trim()
            .parse()
            .map_err(|_| format!("--shard '{s}': K '{a}' is not a whole number"))?;
        let n: usize = b
            .trim()
            .parse()
            .map_err(|_| format!("--shard '{s}': N '{b}' is not a whole number"))?;
        if n == 0 || k == 0 || k > n {
            return Err(format!("--shard '{s}': expected 1 <= K <= N"));
        }
        Ok(Shard { k, n })
    }

    pub fn select(self, points: Vec<GridPoint>) -> Vec<GridPoint> {
        points
            .into_iter()
            .filter(|p| p.index % self.n == self.k - 1)
            .collect()
    }
}

/// One result row: the point and what the model made of it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Row {
    pub point: GridPoint,
    pub result: PointResult,
}

/// CSV columns after the varied parameters.
const RESULT_COLUMNS: [&str; 20] = [
    // The name an efficiency map reads: a speeds × torques CSV of this
    // model is also an `EfficiencyMap`.
    "efficiency_percent",
    "power_in_w",
    "power_out_w",
    "loss_rotation_w",
    "loss_longitudinal_w",
    "loss_contact_damping_w",
    "loss_friction_w",
    "loss_pin_friction_w",
    "loss_bush_friction_w",
    "ledger_residual",
    "tight_tension_n",
    "slack_tension_n",
    "speed_in_rpm_mean",
    "speed_out_rpm_mean",
    "torque_in_nm_mean",
    "torque_out_nm_mean",
    "dt_s",
    "settle_s",
    "link_model",
    "integrator",
];

/// The CSV header for a grid varying `params`.
pub fn csv_header(params: &[SweepParam]) -> String {
    let mut h = String::from("index,speed_rpm,torque_nm");
    for p in params {
        h.push(',');
        h.push_str(p.name());
    }
    for c in RESULT_COLUMNS {
        h.push(',');
        h.push_str(c);
    }
    h.push('\n');
    h
}

/// One CSV line. Floats in Rust's shortest round-trip form, so the text
/// is a function of the bits.
pub fn csv_line(r: &Row) -> String {
    let mut s = format!(
        "{},{},{}",
        r.point.index, r.point.speed_rpm, r.point.torque_nm
    );
    for (_, v) in &r.point.values {
        let _ = write!(s, ",{v}");
    }
    let x = &r.result;
    let l = &x.losses;
    for v in [
        x.efficiency * 100.0,
        x.power_in_w,
        x.power_out_w,
        l.rotation_w,
        l.longitudinal_w,
        l.contact_damping_w,
        l.friction_w,
        l.pin_friction_w,
        l.bush_friction_w,
        x.ledger_residual,
        x.mean_tight_tension_n,
        x.mean_slack_tension_n,
        x.mean_speed_in_rpm,
        x.mean_speed_out_rpm,
        x.mean_torque_in_nm,
        x.mean_torque_out_nm,
        x.dt_s,
        x.settle_s,
    ] {
        let _ = write!(s, ",{v}");
    }
    let _ = write!(s, ",{},{}", x.link_model.as_str(), x.integrator.as_str());
    s.push('\n');
    s
}

/// A whole CSV (header + rows in index order).
pub fn to_csv(params: &[SweepParam], rows: &[Row]) -> String {
    let mut s = csv_header(params);
    for r in rows {
        s.push_str(&csv_line(r));
    }
    s
}

/// JSON: one object per row, in index order.
pub fn to_json(rows: &[Row]) -> String {
    let v: Vec<serde_json::Value> = rows
        .iter()
        .map(|r| {
            let mut o = serde_json::json!({
                "index": r.point.index,
                "speed_rpm": r.point.speed_rpm,
                "torque_nm": r.point.torque_nm,
            });
            for (p, v) in &r.point.values {
                o[p.name()] = serde_json::json!(v);
            }
            o["result"] = serde_json::to_value(&r.result).unwrap_or(serde_json::Value::Null);
            o
        })
        .collect();
    let mut s = serde_json::to_string_pretty(&v).unwrap_or_default();
    s.push('\n');
    s
}

/// Why shard files cannot be merged.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MergeError {
    #[error("{file}: {message}")]
    Bad { file: String, message: String },
    #[error("shards disagree: {0}")]
    Mismatch(String),
}

/// Merges shard CSVs (each a header plus rows) into the unsharded CSV:
/// one header, rows by index, every index from 0 exactly once.
pub fn merge_csv(files: &[(String, String)]) -> Result<String, MergeError> {
    let mut header: Option<&str> = None;
    let mut rows: Vec<(usize, &str)> = Vec::new();
    for (name, text) in files {
        let mut lines = text.lines();
        let h = lines.next().ok_or_else(|| MergeError::Bad {
            file: name.clone(),
            message: "empty file, expected a multibody CSV header".into(),
        })?;
        if !h.starts_with("index,speed_rpm,torque_nm") {
            return Err(MergeError::Bad {
                file: name.clone(),
                message: format!("line 1: '{h}' is not a multibody CSV header"),
            });
        }
        match header {
            None => header = Some(h),
            Some(first) if first != h => {
                return Err(MergeError::Mismatch(format!(
                    "{name} has header '{h}', expected '{first}'"
                )));
            }
            _ => {}
        }
        for (i, line) in lines.enumerate() {
            if line.is_empty() {
                continue;
            }
            let idx = line
                .split(',')
                .next()
                .and_then(|f| f.parse::<usize>().ok())
                .ok_or_else(|| MergeError::Bad {
                    file: name.clone(),
                    message: format!("line {}: expected an index in the first column", i + 2),
                })?;
            rows.push((idx, line));
        }
    }
    rows.sort_by_key(|r| r.0);
    for (want, (got, _)) in rows.iter().enumerate() {
        if *got != want {
            return Err(MergeError::Mismatch(if *got < want {
                format!("point {got} appears twice")
            } else {
                format!("point {want} is missing")
            }));
        }
    }
    let mut out = String::new();
    out.push_str(header.unwrap_or(""));
    out.push('\n');
    for (_, l) in rows {
        out.push_str(l);
        out.push('\n');
    }
    Ok(out)
}
